//! `mmcsim reproduce [--quick] [--out DIR]`: every table of the EOS A-1 MMC report.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::io::plot::{line_plot, Series};
use crate::mmc::reproduce::{format_tables, reproduce, Options, Record, Reproduction};

use super::run::BackendArgs;

/// Arguments of `mmcsim reproduce`.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// Coarser step (5 ms) and fewer sweep points: the CI configuration.
    #[arg(long)]
    pub quick: bool,
    /// Output directory.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Folder of the EOS A-1 scenario files.
    #[arg(long, default_value = "scenarios/eos-a1")]
    pub scenarios: PathBuf,
    /// Backend options.
    #[command(flatten)]
    pub backend: BackendArgs,
}

/// `mmcsim reproduce`.
pub fn run(a: &ReproduceArgs) -> Result<()> {
    // First: a signal from here on stops the run at its next check (src/cli/signals.rs).
    super::signals::install()?;
    let backends = a.backend.open_stages()?;
    let t0 = std::time::Instant::now();
    let Reproduction { records, batches } =
        reproduce(&a.scenarios, backends.stages(), &Options { quick: a.quick }).inspect_err(
            |e| {
                if matches!(e, Error::Interrupted { .. }) {
                    eprintln!(
                        "reproduce: stopped; nothing was written to {}. Run the command again to start over.",
                        a.out.display()
                    );
                }
            },
        )?;
    for b in &batches {
        eprintln!("  {} cases of `{}` in {:.1} s", b.cases, b.study, b.seconds);
    }
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let text = format_tables(&records);
    write_atomic(&a.out.join("reproduce.txt"), text.as_bytes())?;
    let json = serde_json::to_string_pretty(&records).expect("json");
    write_atomic(&a.out.join("reproduce.json"), json.as_bytes())?;
    figures(&a.out, &records)?;
    print!("{text}");
    eprintln!(
        "{:.1} s; wrote {}",
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// Sweep curves: jitter (1 s) and stability (1000 s) against the swept parameter.
fn figures(dir: &std::path::Path, records: &[Record]) -> Result<()> {
    for (study, xlabel, base) in [
        (
            "freq_modis_t",
            "predicted / true frequency of mode 22",
            "modis_t",
        ),
        (
            "freq_amsu",
            "predicted / true frequency of modes 22, 42, 150, 153, 155",
            "amsu",
        ),
        ("lag_amsu", "lag rate RSLOPE [1/s]", "amsu"),
    ] {
        let mut ys: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
        for w in [1.0, 1000.0] {
            let mut pts: Vec<(f64, f64)> = records
                .iter()
                .filter(|r| r.study == study && r.window_s == w)
                .filter_map(|r| r.row.parse::<f64>().ok().map(|x| (x, r.ours_arcsec)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            // The uncompensated level, as in the report's plots: where a curve is above it,
            // compensation makes things worse.
            let unc = records
                .iter()
                .find(|r| r.study == base && r.row == "uncompensated" && r.window_s == w)
                .map(|r| r.ours_arcsec);
            let xs: Vec<f64> = pts.iter().map(|p| p.0).collect();
            if let (Some(u), Some(&x0), Some(&x1)) = (unc, xs.first(), xs.last()) {
                ys.push((format!("uncompensated, {w} s"), vec![x0, x1], vec![u, u]));
            }
            ys.push((
                format!("{w} s window"),
                xs,
                pts.iter().map(|p| p.1).collect(),
            ));
        }
        let series: Vec<Series> = ys
            .iter()
            .map(|(l, x, y)| Series { label: l, x, y })
            .collect();
        line_plot(
            &dir.join(format!("{study}.svg")),
            &format!("{study}: CERES roll"),
            xlabel,
            "jitter [arcsec]",
            &series,
        )?;
    }
    for study in ["inertia_modis_t", "inertia_amsu"] {
        let mut curves: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
        for (st, label) in [
            (study.to_string(), "report's assumption"),
            (format!("{study}_consistent"), "consistent model"),
        ] {
            let mut pts: Vec<(f64, f64)> = records
                .iter()
                .filter(|r| r.study == st && r.window_s == 1000.0)
                .filter_map(|r| {
                    r.row
                        .trim_end_matches('x')
                        .parse::<f64>()
                        .ok()
                        .map(|x| (x, r.ours_arcsec))
                })
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            curves.push((
                label.to_string(),
                pts.iter().map(|p| p.0).collect(),
                pts.iter().map(|p| p.1).collect(),
            ));
        }
        let series: Vec<Series> = curves
            .iter()
            .map(|(l, x, y)| Series { label: l, x, y })
            .collect();
        line_plot(
            &dir.join(format!("{study}.svg")),
            &format!("{study}: 1000 s window"),
            "mirror inertia factor",
            "jitter [arcsec]",
            &series,
        )?;
    }
    Ok(())
}
