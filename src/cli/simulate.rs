//! `mmcsim simulate`: one model, inputs from CSV, outputs to CSV and jitter to JSON.

use crate::model::truncation::truncate;
use std::io::Write;
use std::path::PathBuf;

use crate::discretize::Hold;
use crate::error::{Error, Result};
use crate::io::atomic::{write_atomic, AtomicFile};
use crate::io::inputs_csv::InputTable;
use crate::io::model_files::load_model;
use crate::jitter::{JitterMeter, DEFAULT_WINDOWS_S};
use crate::simulate::{check_dt, check_outputs, OpenLoop};
use crate::ARCSEC_PER_RAD;

/// Arguments of `mmcsim simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Model manifest (model.toml) or the directory holding it.
    #[arg(long)]
    pub model: PathBuf,
    /// CSV with a column `t` (s) and one column per input DOF, piecewise linear between rows.
    #[arg(long)]
    pub inputs: PathBuf,
    /// Integration step, s.
    #[arg(long, allow_negative_numbers = true)]
    pub dt: f64,
    /// Output directory (created; outputs.csv and jitter.json are written there).
    #[arg(long)]
    pub out: PathBuf,
    /// Jitter windows, s, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true, default_values_t = DEFAULT_WINDOWS_S.to_vec())]
    pub windows: Vec<f64>,
    /// Input interpolation between samples: first-order hold (linear) or zero-order hold.
    #[arg(long, value_enum, default_value = "foh")]
    pub hold: HoldArg,
    /// APPROXIMATION, off by default: integrate only the modes at or below this frequency
    /// (Hz) and add the static (residual-flexibility) response of the others to the
    /// displacement outputs. Check its error against a full run first (docs/models.md).
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub truncate_above: Option<f64>,
    /// Backend options.
    #[command(flatten)]
    pub backend: crate::cli::run::BackendArgs,
}

/// `--hold` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum HoldArg {
    /// Linear between samples (exact for piecewise-linear inputs).
    Foh,
    /// Constant over each step.
    Zoh,
}

pub fn run(a: &SimulateArgs) -> Result<()> {
    check_dt(a.dt, "--dt")?;
    let loaded = load_model(&a.model)?;
    let truncated = match a.truncate_above {
        Some(hz) => Some(truncate(&loaded.model, hz, "--truncate-above")?),
        None => None,
    };
    // The model the integrator advances: the kept modes when truncating.
    let model = truncated.as_ref().map_or(&loaded.model, |t| &t.model);
    let model_place = loaded.path.display().to_string();
    check_outputs(model, &model_place)?;
    let table = InputTable::read(&a.inputs, model)?;
    let t0 = table.t[0];
    let hold = match a.hold {
        HoldArg::Foh => Hold::FirstOrder,
        HoldArg::Zoh => Hold::Zero,
    };
    let run = OpenLoop::new(model, vec![table], a.dt, hold, None, (&model_place, "--dt"))?;
    let (m, p) = (model.inputs.len(), model.outputs.len());
    let mut meters = Vec::with_capacity(p);
    for _ in 0..p {
        meters.push(
            JitterMeter::new(a.dt, &a.windows)
                .map_err(|e| Error::input("--windows", e.to_string()))?,
        );
    }
    let backend = a.backend.open()?;
    let mut batch = backend.create_batch(&run.spec)?;
    for note in batch.notes() {
        eprintln!("mmcsim: {note}");
    }
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let csv_path = a.out.join("outputs.csv");
    let mut csv = AtomicFile::create(&csv_path)?;
    let io = |e| Error::io(&csv_path, e);
    write!(csv, "t").map_err(io)?;
    for d in &model.outputs {
        write!(csv, ",{}", d.name).map_err(io)?;
    }
    writeln!(csv).map_err(io)?;
    // The initial state is zero: the first sample of every output is 0.
    write!(csv, "{t0}").map_err(io)?;
    for meter in meters.iter_mut() {
        meter.push(0.0);
        write!(csv, ",0").map_err(io)?;
    }
    writeln!(csv).map_err(io)?;
    let dt = a.dt;
    let steps = run.steps;
    if let Some(t) = &truncated {
        println!(
            "APPROXIMATION: {} of {} modes integrated (<= {} Hz), the other {} as a static correction",
            t.kept.len(),
            loaded.model.n_modes(),
            t.cutoff_hz,
            loaded.model.n_modes() - t.kept.len()
        );
    }
    // The input the step ends on: the end sample (FOH) or the held start sample (ZOH).
    let end_row = match a.hold {
        HoldArg::Foh => 1,
        HoldArg::Zoh => 0,
    };
    let progress = crate::cli::progress::Bar::new(steps as u64, "steps");
    let mut corrected = vec![0.0; p];
    run.run(batch.as_mut(), &progress, &mut |step0: usize,
                                             k: usize,
                                             u: &[f64],
                                             out: &[f64]|
     -> Result<()> {
        for s in 0..k {
            let mut row = &out[s * p..(s + 1) * p];
            if let Some(t) = &truncated {
                corrected.copy_from_slice(row);
                t.correct(&u[(s + end_row) * m..(s + end_row + 1) * m], &mut corrected);
                row = &corrected;
            }
            write!(csv, "{}", run.time(step0 + s + 1)).map_err(io)?;
            for (c, &y) in row.iter().enumerate() {
                meters[c].push(y);
                write!(csv, ",{y:e}").map_err(io)?;
            }
            writeln!(csv).map_err(io)?;
        }
        Ok(())
    })?;
    csv.commit()?;
    let mut per_output = serde_json::Map::new();
    for (d, meter) in model.outputs.iter().zip(&meters) {
        let (unit, scale) = if d.unit == "rad" {
            ("arcsec", ARCSEC_PER_RAD)
        } else {
            (d.unit.as_str(), 1.0)
        };
        let windows: Vec<_> = meter
            .finish()
            .into_iter()
            .map(|w| {
                let w = w.scaled(scale);
                serde_json::json!({
                    "window_s": w.window_s,
                    "peak_to_peak": w.peak_to_peak,
                    "peak_to_peak_bounds": w.peak_to_peak_bounds,
                    "rms": w.rms,
                    "rms_bounds": w.rms_bounds,
                    "clamped_to_record": w.clamped,
                })
            })
            .collect();
        per_output.insert(
            d.name.clone(),
            serde_json::json!({ "unit": unit, "windows": windows }),
        );
    }
    let json = serde_json::json!({
        "model": model.name,
        "dt_s": dt,
        "steps": steps,
        "duration_s": steps as f64 * dt,
        "truncation": truncated.as_ref().map(|t| serde_json::json!({
            "approximation": "modes above the cut-off replaced by their static response (displacement outputs only)",
            "cutoff_hz": t.cutoff_hz,
            "modes_integrated": t.kept.len(),
            "modes_of_the_model": loaded.model.n_modes(),
        })),
        "outputs": per_output,
    });
    let jpath = a.out.join("jitter.json");
    write_atomic(
        &jpath,
        serde_json::to_string_pretty(&json)
            .expect("json")
            .as_bytes(),
    )?;
    print_table(model, &meters);
    println!("wrote {} and {}", csv_path.display(), jpath.display());
    Ok(())
}

fn print_table(model: &crate::model::ModalModel, meters: &[JitterMeter]) {
    let Some(first) = meters.first() else { return };
    let ws: Vec<f64> = first.finish().iter().map(|w| w.window_s).collect();
    print!("{:<28} {:>7}", "output (peak-to-peak)", "unit");
    for w in &ws {
        print!(" {:>12}", format!("{w} s"));
    }
    println!();
    for (d, meter) in model.outputs.iter().zip(meters) {
        let (unit, scale) = if d.unit == "rad" {
            ("arcsec", ARCSEC_PER_RAD)
        } else {
            (d.unit.as_str(), 1.0)
        };
        print!("{:<28} {:>7}", d.name, unit);
        for w in meter.finish() {
            let mark = if w.clamped { "*" } else { " " };
            print!(" {:>11.6e}{mark}", w.peak_to_peak * scale);
        }
        println!();
    }
    if first.finish().iter().any(|w| w.clamped) {
        println!("* window longer than the record: the whole record is the only window");
    }
}
