//! `mmcsim reproduce`: every study of the EOS A-1 MMC report on the reference model,
//! each table in the report's layout with our value beside the report's.
//!
//! Each study is one batch: all of its cases (predictor mode sets, inertia factors,
//! lag rates, frequency and damping errors) advance together through one pass over the
//! record. The scenario files in `scenarios/eos-a1/` define the disturbances (their
//! amplitudes calibrated on the report's uncompensated rows only); everything
//! compensated comes out of the mechanism.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::Result;
use crate::mmc::pipeline::{
    from_scenario, predictor_modes, CaseOutcome, CaseSpec, StageBackends, Study,
};
use crate::scenario::{Compensation, Scenario};

/// One number of the reproduction: `reproduce.json` is a list of these.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Record {
    /// Study id (`modis_t`, `amsu`, ...).
    pub study: String,
    /// Row id (`uncompensated`, `rigid`, `2x`, a sweep value, ...).
    pub row: String,
    /// Window, s.
    pub window_s: f64,
    /// Our CERES roll LOS jitter, arcsec.
    pub ours_arcsec: f64,
    /// The report's value, where it gives a number.
    pub report_arcsec: Option<f64>,
}

/// Options of a reproduction run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Coarser step and fewer sweep points (for CI).
    pub quick: bool,
}

const W: [f64; 4] = [1.0, 9.0, 60.0, 1000.0];

fn table(name: &str) -> &'static [(&'static str, [f64; 4])] {
    match name {
        "modis_t" => &[
            ("uncompensated", [0.4698, 1.0047, 1.9449, 2.4977]),
            ("rigid", [0.4159, 0.6960, 0.6984, 0.6984]),
            ("rigid+22", [0.0866, 0.1438, 0.1492, 0.1492]),
            ("all", [0.0842, 0.1421, 0.1458, 0.1458]),
        ],
        "amsu" => &[
            ("uncompensated", [0.1928, 0.2354, 0.2512, 0.2512]),
            ("rigid", [0.1935, 0.2311, 0.2311, 0.2311]),
            ("rigid+22,42,150,153,155", [0.1633, 0.1766, 0.1815, 0.1815]),
            ("all", [0.1600, 0.1767, 0.1811, 0.1811]),
        ],
        "mls" => &[
            ("uncompensated", [1.367, 1.588, 1.731, 1.731]),
            ("rigid", [1.387, 1.663, 1.663, 1.663]),
            ("rigid+22", [0.901, 0.951, 0.951, 0.951]),
            ("all", [0.835, 0.868, 0.925, 0.925]),
            ("all_no_lag", [0.601, 0.619, 0.619, 0.619]),
        ],
        "inertia_amsu" => &[
            ("baseline", [0.1633, 0.1766, 0.1815, 0.1815]),
            ("2x", [0.1973, 0.2202, 0.2355, 0.2371]),
            ("5x", [0.3627, 0.4348, 0.5585, 0.5698]),
            ("10x", [0.6595, 0.8127, 1.115, 1.136]),
            ("20x", [1.241, 1.585, 2.231, 2.269]),
            ("50x", [3.061, 3.937, 5.616, 5.735]),
        ],
        "inertia_modis_t" => &[
            ("baseline", [0.0866, 0.1438, 0.1492, 0.1492]),
            ("2x", [0.4613, 0.9755, 1.911, 2.467]),
            ("5x", [1.809, 3.903, 7.658, 9.865]),
            ("10x", [4.066, 8.796, 17.25, 22.21]),
            ("20x", [8.594, 18.59, 36.44, 46.89]),
            ("50x", [22.17, 47.97, 94.00, f64::NAN]),
        ],
        "feedback" => &[
            ("uncompensated", [0.4698, 1.005, 1.945, 2.498]),
            ("mmc_lag10", [0.0399, 0.0603, 0.0658, 0.0659]),
            ("navbase_feedback", [0.0556, 0.0939, 0.0981, 0.0981]),
        ],
        _ => &[],
    }
}

fn report_value(study: &str, row: &str, w: usize) -> Option<f64> {
    table(study)
        .iter()
        .find(|(r, _)| *r == row)
        .map(|(_, v)| v[w])
        .filter(|v| v.is_finite())
}

struct Planned {
    study: &'static str,
    row: String,
    case: CaseSpec,
}

fn mmc(study: &Study, modes: &str, base: &CaseSpec) -> Result<CaseSpec> {
    let (m, _) = predictor_modes(&study.truth, modes, &[], "reproduce")?;
    Ok(CaseSpec {
        compensation: Compensation::Mmc,
        predictor_modes: m,
        ..base.clone()
    })
}

fn sweep(quick: bool, full: &[f64], brief: &[f64]) -> Vec<f64> {
    if quick {
        brief.to_vec()
    } else {
        full.to_vec()
    }
}

/// Loads a scenario of `scenarios/eos-a1` with the quick-mode step.
fn load(dir: &Path, file: &str, opt: &Options) -> Result<(Study, CaseSpec, Scenario)> {
    let path = dir.join(file);
    let mut sc = Scenario::read(&path)?;
    if opt.quick {
        sc.dt = 0.005;
    }
    let (study, case) = from_scenario(&sc, &path)?;
    Ok((study, case, sc))
}

/// How long one study's batch took (the command line reports these).
#[derive(Debug, Clone, PartialEq)]
pub struct BatchTime {
    /// The study's name (its scenario's `name`).
    pub study: String,
    /// Cases in the batch.
    pub cases: usize,
    /// Wall time, s.
    pub seconds: f64,
}

/// What [`reproduce`] returns: the numbers and how long each batch took.
#[derive(Debug, Clone)]
pub struct Reproduction {
    /// Every number, in the order of `reproduce.json`.
    pub records: Vec<Record>,
    /// One per batch, in the order they ran.
    pub batches: Vec<BatchTime>,
}

/// Runs `plan` as one batch of `study`; appends the outcomes to `out` and returns the time.
fn run_planned(
    study: &Study,
    backend: StageBackends<'_>,
    plan: Vec<Planned>,
    out: &mut Vec<(Planned, CaseOutcome)>,
) -> Result<BatchTime> {
    let cases: Vec<CaseSpec> = plan.iter().map(|p| p.case.clone()).collect();
    let t0 = std::time::Instant::now();
    let res = study.run(backend, &cases, None)?;
    let time = BatchTime {
        study: study.name.clone(),
        cases: cases.len(),
        seconds: t0.elapsed().as_secs_f64(),
    };
    out.extend(plan.into_iter().zip(res));
    Ok(time)
}

/// The swept values of a reproduction (fewer in quick mode).
struct Sweeps {
    /// Mirror inertia factors.
    inertia: &'static [f64],
    /// Predictor / true frequency of the compensated modes.
    freq: Vec<f64>,
    /// Damping ratios of the damping studies.
    damp: Vec<f64>,
    /// Frequency factors of the damping study.
    damp_freq: Vec<f64>,
    /// True damping ratios of the damping-mismatch study.
    truth_damp: Vec<f64>,
    /// Lag rates, 1/s (time constants 2 s .. 67 ms).
    lag: Vec<f64>,
}

impl Sweeps {
    fn new(quick: bool) -> Self {
        Self {
            inertia: if quick {
                &[2.0, 10.0]
            } else {
                &[2.0, 5.0, 10.0, 20.0, 50.0]
            },
            freq: sweep(
                quick,
                &[0.9, 0.95, 0.98, 0.99, 1.0, 1.01, 1.02, 1.05, 1.1],
                &[0.9, 1.0, 1.1],
            ),
            damp: sweep(quick, &[0.0015, 0.005, 0.015, 0.03], &[0.0015, 0.03]),
            damp_freq: sweep(quick, &[0.9, 0.95, 1.0, 1.05, 1.1], &[0.9, 1.0]),
            truth_damp: sweep(quick, &[0.0015, 0.005, 0.015], &[0.0015]),
            lag: sweep(quick, &[0.5, 1.0, 2.0, 5.0, 10.0, 15.0], &[0.5, 15.0]),
        }
    }
}

/// The predictor set of the AMSU studies.
const AMSU_FIVE: &str = "rigid+22,42,150,153,155";

/// A row's label for inertia factor `k`.
fn inertia_label(k: f64) -> String {
    format!("{k}x")
}

/// `study`'s table row `row`.
fn planned(study: &'static str, row: impl Into<String>, case: CaseSpec) -> Planned {
    Planned {
        study,
        row: row.into(),
        case,
    }
}

/// The uncompensated row and the MMC rows of `modes` of predictor table `name`.
fn predictor_table(
    name: &'static str,
    study: &Study,
    base: &CaseSpec,
    modes: &[&str],
) -> Result<Vec<Planned>> {
    let mut plan = vec![planned(name, "uncompensated", CaseSpec::uncompensated())];
    for m in modes {
        plan.push(planned(name, *m, mmc(study, m, base)?));
    }
    Ok(plan)
}

/// An inertia study around `baseline`: the report's numbers (the command scales with the
/// inertia, the mirror keeps the baseline) in `name`, a consistent model (mirror and command
/// both `k` times the baseline) in `consistent`.
fn inertia_study(
    name: &'static str,
    consistent: &'static str,
    baseline: &CaseSpec,
    ks: &[f64],
) -> Vec<Planned> {
    let mut plan = vec![planned(name, "baseline", baseline.clone())];
    for &k in ks {
        plan.push(planned(
            name,
            inertia_label(k),
            CaseSpec {
                assumed_inertia_factor: k,
                ..baseline.clone()
            },
        ));
        plan.push(planned(
            consistent,
            inertia_label(k),
            CaseSpec {
                inertia_factor: k,
                assumed_inertia_factor: k,
                ..baseline.clone()
            },
        ));
    }
    plan
}

/// `study` rows, one per factor of `freq`, that scale the predicted frequency of `modes`
/// (0-based) of `baseline`.
fn frequency_study(
    study: &'static str,
    baseline: &CaseSpec,
    modes: &[usize],
    freq: &[f64],
) -> Vec<Planned> {
    freq.iter()
        .map(|&f| {
            let mut c = baseline.clone();
            c.predictor_frequency_factor = modes.iter().map(|&m| (m, f)).collect();
            planned(study, format!("{f}"), c)
        })
        .collect()
}

/// MODIS-T: predictor table, inertia, feedback, frequency, damping.
fn plan_modis_t(study: &Study, base: &CaseSpec, sw: &Sweeps) -> Result<Vec<Planned>> {
    let unc = CaseSpec::uncompensated();
    let mut plan = predictor_table("modis_t", study, base, &["rigid", "rigid+22", "all"])?;
    let b22 = mmc(study, "rigid+22", base)?;
    plan.extend(inertia_study(
        "inertia_modis_t",
        "inertia_modis_t_consistent",
        &b22,
        sw.inertia,
    ));
    plan.push(planned("feedback", "uncompensated", unc.clone()));
    plan.push(planned(
        "feedback",
        "mmc_lag10",
        CaseSpec {
            lag_rate: Some(10.0),
            ..b22.clone()
        },
    ));
    plan.push(planned(
        "feedback",
        "navbase_feedback",
        CaseSpec {
            compensation: Compensation::NavbaseFeedback,
            lag_rate: Some(10.0),
            ..unc
        },
    ));
    // Mode 22 of the report, 0-based.
    let m22 = 21usize;
    plan.extend(frequency_study("freq_modis_t", &b22, &[m22], &sw.freq));
    for &z in &sw.damp {
        for &f in &sw.damp_freq {
            let mut c = CaseSpec {
                truth_damping: Some(z),
                predictor_damping: Some(z),
                ..b22.clone()
            };
            c.predictor_frequency_factor = BTreeMap::from([(m22, f)]);
            plan.push(planned("damping_modis_t", format!("zeta={z},freq={f}"), c));
        }
    }
    for &zt in &sw.truth_damp {
        for &zp in &sw.damp {
            let c = CaseSpec {
                truth_damping: Some(zt),
                predictor_damping: Some(zp),
                ..b22.clone()
            };
            plan.push(planned(
                "damping_mismatch",
                format!("truth={zt},predictor={zp}"),
                c,
            ));
        }
    }
    Ok(plan)
}

/// AMSU: predictor table, inertia, lag, frequency.
fn plan_amsu(study: &Study, base: &CaseSpec, sw: &Sweeps) -> Result<Vec<Planned>> {
    let mut plan = predictor_table("amsu", study, base, &["rigid", AMSU_FIVE, "all"])?;
    let b5 = mmc(study, AMSU_FIVE, base)?;
    plan.extend(inertia_study(
        "inertia_amsu",
        "inertia_amsu_consistent",
        &b5,
        sw.inertia,
    ));
    for &a in &sw.lag {
        plan.push(planned(
            "lag_amsu",
            format!("{a}"),
            CaseSpec {
                lag_rate: Some(a),
                ..b5.clone()
            },
        ));
    }
    // Modes 22, 42, 150, 153, 155 of the report, 0-based.
    plan.extend(frequency_study(
        "freq_amsu",
        &b5,
        &[21, 41, 149, 152, 154],
        &sw.freq,
    ));
    Ok(plan)
}

/// MLS: predictor table and the predictor without lag.
fn plan_mls(study: &Study, base: &CaseSpec) -> Result<Vec<Planned>> {
    let mut plan = predictor_table("mls", study, base, &["rigid", "rigid+22", "all"])?;
    plan.push(planned(
        "mls",
        "all_no_lag",
        CaseSpec {
            lag_rate: None,
            ..mmc(study, "all", base)?
        },
    ));
    Ok(plan)
}

/// Multiple disturbances: AMSU + MODIS-T together.
fn plan_multiple(study: &Study, base: &CaseSpec) -> Result<Vec<Planned>> {
    Ok(vec![
        planned(
            "multiple",
            "amsu+modis_t_uncompensated",
            CaseSpec::uncompensated(),
        ),
        planned(
            "multiple",
            "amsu+modis_t_compensated",
            mmc(study, AMSU_FIVE, base)?,
        ),
    ])
}

/// The records of the outcomes: one per case and window (CERES roll, the first axis), with
/// the report's value where the window is one of the report's.
fn records_of(done: &[(Planned, CaseOutcome)]) -> Vec<Record> {
    let mut records = Vec::new();
    for (p, o) in done {
        for (w, j) in o.jitter[0].iter().enumerate() {
            records.push(Record {
                study: p.study.to_string(),
                row: p.row.clone(),
                window_s: j.window_s,
                ours_arcsec: j.peak_to_peak,
                report_arcsec: if w < 4 && j.window_s == W[w] {
                    report_value(p.study, &p.row, w)
                } else {
                    None
                },
            });
        }
    }
    records
}

/// The multiple-disturbance bars put the single-disturbance rows beside the combined ones:
/// copies of those rows under study `multiple`, appended.
fn add_multiple_bars(records: &mut Vec<Record>) {
    for (src, row, new_row) in [
        ("amsu", "uncompensated", "amsu_uncompensated"),
        ("modis_t", "uncompensated", "modis_t_uncompensated"),
        ("amsu", AMSU_FIVE, "amsu_compensated"),
        ("modis_t", "rigid+22", "modis_t_compensated"),
    ] {
        let extra: Vec<Record> = records
            .iter()
            .filter(|r| r.study == src && r.row == row)
            .map(|r| Record {
                study: "multiple".into(),
                row: new_row.into(),
                report_arcsec: None,
                ..r.clone()
            })
            .collect();
        records.extend(extra);
    }
}

/// Runs every study (one batch each: MODIS-T, AMSU, MLS, multiple); returns the records and
/// the batches' times.
pub fn reproduce(dir: &Path, backend: StageBackends<'_>, opt: &Options) -> Result<Reproduction> {
    let sw = Sweeps::new(opt.quick);
    let mut done: Vec<(Planned, CaseOutcome)> = Vec::new();
    let mut batches = Vec::new();
    let (study, base, _) = load(dir, "modis_t.toml", opt)?;
    let plan = plan_modis_t(&study, &base, &sw)?;
    batches.push(run_planned(&study, backend, plan, &mut done)?);
    let (study, base, _) = load(dir, "amsu.toml", opt)?;
    let plan = plan_amsu(&study, &base, &sw)?;
    batches.push(run_planned(&study, backend, plan, &mut done)?);
    let (study, base, _) = load(dir, "mls.toml", opt)?;
    let plan = plan_mls(&study, &base)?;
    batches.push(run_planned(&study, backend, plan, &mut done)?);
    let (study, base, _) = load(dir, "multiple.toml", opt)?;
    let plan = plan_multiple(&study, &base)?;
    batches.push(run_planned(&study, backend, plan, &mut done)?);
    let mut records = records_of(&done);
    add_multiple_bars(&mut records);
    Ok(Reproduction { records, batches })
}

/// The tables as text, in the report's layout, ours beside the report's.
pub fn format_tables(records: &[Record]) -> String {
    let mut studies: Vec<&str> = Vec::new();
    for r in records {
        if !studies.contains(&r.study.as_str()) {
            studies.push(&r.study);
        }
    }
    let mut s = String::new();
    for st in studies {
        s += &format!("\n== {st}: CERES roll LOS jitter, arcsec (ours / report)\n");
        s += &format!("{:<34}", "row");
        for w in W {
            s += &format!("{:>20}", format!("{w} s"));
        }
        s += "\n";
        let mut rows: Vec<&str> = Vec::new();
        for r in records.iter().filter(|r| r.study == st) {
            if !rows.contains(&r.row.as_str()) {
                rows.push(&r.row);
            }
        }
        for row in rows {
            s += &format!("{row:<34}");
            for w in W {
                let rec = records
                    .iter()
                    .find(|r| r.study == st && r.row == row && r.window_s == w);
                let cell = match rec {
                    Some(Record {
                        ours_arcsec,
                        report_arcsec: Some(rep),
                        ..
                    }) => format!("{ours_arcsec:.4} / {rep:.4}"),
                    Some(r) => format!("{:.4} / -", r.ours_arcsec),
                    None => "-".into(),
                };
                s += &format!("{cell:>20}");
            }
            s += "\n";
        }
    }
    s
}
