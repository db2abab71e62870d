//! Comparing two backends on the same MMC study cases: the library side of `mmcsim validate`
//! (the CPU reference against another backend; the command's options and report are in the
//! CLI).
//!
//! ## What is compared
//! Both backends run [`Study::run`] on the same cases with histories every step. Per case:
//! * every history channel (LOS, base, gimbal angle and, where present, applied torque,
//!   predicted acceleration and commanded torque): `max_k |h_other(k) - h_cpu(k)|` divided by
//!   the CPU signal's range `max h_cpu - min h_cpu` (by `max |h_cpu|` where the range is zero,
//!   by 1 where the signal is identically zero). The headline `max_rel_diff_history` is the
//!   largest of these over the **LOS** channels of all cases; the other channels are reported
//!   alongside;
//! * every jitter value (peak-to-peak and RMS, each axis and window):
//!   `|j_other - j_cpu| / |j_cpu|` (0 where both are zero). `max_rel_diff_jitter` is the
//!   largest over all cases.
//!
//! ## The cases
//! Case 0 is the scenario's own case. Case `i >= 1` scales four per-case parameters by
//! `s_i = 1 + 0.01 i` ([`validation_cases`]), so that every case of the batch has its own
//! numbers and a case-indexing mistake in a backend shows as a difference:
//! * the predictor frequency factor of each flexible (omega > 0) predictor mode;
//! * the truth damping ratio (the scenario's `truth_damping`, else the mean damping of the
//!   model's flexible modes), applied to every truth mode;
//! * the lag rate (where the scenario has a lag; no lag stays no lag);
//! * the true and the assumed mirror inertia factors (so the gimbal mode shapes, and with
//!   them the batch's shapes, differ per case).
//!
//! ## Tolerances
//! [`Tolerances::for_precision`] gives the tolerances the test suite enforces: 1e-9 for both
//! in f64; 1e-4 of each signal's range and 1e-3 (0.1 %) of each jitter value in f32.

use std::path::Path;
use std::time::Instant;

use crate::backend::ReferenceBackend;
use crate::backend::{Backend, Precision};
use crate::error::{Error, Result};
use crate::mmc::pipeline::{predictor_backend_for, CaseOutcome, CaseSpec, StageBackends, Study};
use crate::scenario::Scenario;

/// Step between consecutive cases' parameter scale factors: case `i` scales by `1 + 0.01 i`.
pub const CASE_SCALE_STEP: f64 = 0.01;

/// Largest allowed differences.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tolerances {
    /// LOS history difference over the signal's range.
    pub history: f64,
    /// Jitter difference over the jitter value.
    pub jitter: f64,
}

impl Tolerances {
    /// The tolerances the tests enforce for `precision`.
    ///
    /// f64: both backends take the same exact per-mode step computed in f64; they differ in
    /// summation order and fused multiply-adds only, i.e. rounding at 1e-16 that grows slowly
    /// over the record: 1e-9 leaves six orders of margin. f32: coefficients, inputs and states
    /// round to 6e-8; the increment form keeps the slow modes' damping, and the sums over
    /// hundreds of modes and thousands of steps stay near 1e-5 of a signal's range: 1e-4 of
    /// the range, and 0.1 % of each jitter value, are the issue's tolerances. They hold over
    /// whole records because `--precision f32` keeps the long-memory modes (the free ones, whose
    /// state grows without bound, and the lightly damped slow ones) in f64 (`backend::mixed`;
    /// measured figures in docs/gpu.md).
    pub fn for_precision(precision: Precision) -> Self {
        match precision {
            Precision::F64 => Tolerances {
                history: 1e-9,
                jitter: 1e-9,
            },
            Precision::F32 => Tolerances {
                history: 1e-4,
                jitter: 1e-3,
            },
        }
    }
}

/// Shortens a scenario for a quick validation: `duration` (and `dt`) replace the scenario's,
/// and windows longer than the new duration are clamped to it (duplicates removed).
/// The changed scenario is checked again; errors name `path`.
pub fn shorten(
    sc: &mut Scenario,
    path: &Path,
    duration: Option<f64>,
    dt: Option<f64>,
) -> Result<()> {
    if let Some(dt) = dt {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::input(
                "--dt",
                format!("must be a positive number of seconds, got {dt}"),
            ));
        }
        sc.dt = dt;
    }
    if let Some(d) = duration {
        if !(d.is_finite() && d > sc.dt) {
            return Err(Error::input(
                "--duration",
                format!("must be longer than the step ({} s), got {d}", sc.dt),
            ));
        }
        sc.duration = d;
        // A brief validation keeps a settling run no longer than the record it shortens.
        sc.settle = sc.settle.min(d);
        let mut windows: Vec<f64> = Vec::with_capacity(sc.windows.len());
        for w in sc.windows.iter().map(|&w| w.min(d)) {
            if !windows.contains(&w) {
                windows.push(w);
            }
        }
        sc.windows = windows;
    }
    sc.validate(path)
}

/// The `n` cases of a validation batch: case 0 is `base`; case `i` scales the predictor
/// frequency factors of the flexible predictor modes, the truth damping, the lag rate and the
/// true and assumed mirror inertia factors by `1 + 0.01 i` (see the module documentation).
pub fn validation_cases(study: &Study, base: &CaseSpec, n: usize) -> Vec<CaseSpec> {
    let m = &study.truth;
    let flexible: Vec<usize> = (0..m.n_modes()).filter(|&i| m.omega[i] > 0.0).collect();
    let base_damping = base.truth_damping.unwrap_or_else(|| {
        if flexible.is_empty() {
            0.0
        } else {
            flexible.iter().map(|&i| m.zeta[i]).sum::<f64>() / flexible.len() as f64
        }
    });
    (0..n)
        .map(|i| {
            if i == 0 {
                return base.clone();
            }
            let s = 1.0 + CASE_SCALE_STEP * i as f64;
            let mut c = base.clone();
            for &mode in &base.predictor_modes {
                if m.omega[mode] > 0.0 && !study.locked.contains(&mode) {
                    let f = base
                        .predictor_frequency_factor
                        .get(&mode)
                        .copied()
                        .unwrap_or(1.0);
                    c.predictor_frequency_factor.insert(mode, f * s);
                }
            }
            c.truth_damping = Some(base_damping * s);
            c.lag_rate = base.lag_rate.map(|r| r * s);
            c.inertia_factor = base.inertia_factor * s;
            c.assumed_inertia_factor = base.assumed_inertia_factor * s;
            c
        })
        .collect()
}

/// The difference of one history channel of one case.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChannelDiff {
    /// Channel name (`los_roll`, `a_pred_yaw`, ...).
    pub channel: String,
    /// Unit of the channel.
    pub unit: String,
    /// `max h_cpu - min h_cpu`.
    pub range: f64,
    /// `max |h_other - h_cpu|`.
    pub max_abs_diff: f64,
    /// `max_abs_diff` over the range (see the module documentation for a zero range).
    pub max_rel_diff: f64,
}

/// The difference of one jitter value of one case.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JitterDiff {
    /// Compensated axis (LOS output name).
    pub axis: String,
    /// Window, s.
    pub window_s: f64,
    /// `peak_to_peak` or `rms`.
    pub metric: &'static str,
    /// The CPU reference's value, arcsec.
    pub cpu: f64,
    /// The other backend's value, arcsec.
    pub other: f64,
    /// `|other - cpu| / |cpu|` (0 where both are 0).
    pub rel_diff: f64,
}

/// Differences of one case.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CaseDiff {
    /// Case index in the batch.
    pub case: usize,
    /// Largest relative difference over the LOS channels.
    pub max_rel_diff_history: f64,
    /// Largest relative difference over every history channel.
    pub max_rel_diff_history_all: f64,
    /// Largest relative jitter difference.
    pub max_rel_diff_jitter: f64,
    /// Every history channel.
    pub channels: Vec<ChannelDiff>,
    /// Every jitter value.
    pub jitter: Vec<JitterDiff>,
}

/// Differences of a whole batch.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Largest LOS history difference over all cases.
    pub max_rel_diff_history: f64,
    /// Largest difference over every history channel of all cases.
    pub max_rel_diff_history_all: f64,
    /// Largest jitter difference over all cases.
    pub max_rel_diff_jitter: f64,
    /// Per case.
    pub cases: Vec<CaseDiff>,
}

/// `|other - cpu| / |cpu|`, 0 where both are 0, infinite where only `cpu` is.
fn rel(cpu: f64, other: f64) -> f64 {
    let d = (other - cpu).abs();
    if d == 0.0 {
        0.0
    } else {
        d / cpu.abs()
    }
}

/// Compares the outcomes of the same cases from the CPU reference (`cpu`) and another backend.
/// `axes` names the compensated axes. Outcomes without histories, or with histories of
/// different shapes, are an [`Error::Numerical`] (they come from the same call of the pipeline).
pub fn compare(axes: &[String], cpu: &[CaseOutcome], other: &[CaseOutcome]) -> Result<Comparison> {
    let mismatch = |what: String| Error::Numerical(format!("validate: {what}"));
    if cpu.len() != other.len() {
        return Err(mismatch(format!(
            "{} reference cases but {} others",
            cpu.len(),
            other.len()
        )));
    }
    let mut cases = Vec::with_capacity(cpu.len());
    for (c, (a, b)) in cpu.iter().zip(other).enumerate() {
        let (Some(ha), Some(hb)) = (a.history.as_ref(), b.history.as_ref()) else {
            return Err(mismatch(format!("case {c} has no history")));
        };
        if ha.channels.len() != hb.channels.len() || ha.t.len() != hb.t.len() {
            return Err(mismatch(format!("case {c}: histories of different shapes")));
        }
        let mut channels = Vec::with_capacity(ha.channels.len());
        for ((name, unit, va), (name_b, _, vb)) in ha.channels.iter().zip(&hb.channels) {
            if name != name_b || va.len() != vb.len() {
                return Err(mismatch(format!("case {c}: channel {name} vs {name_b}")));
            }
            let (lo, hi) = va
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                    (lo.min(x), hi.max(x))
                });
            let range = if va.is_empty() { 0.0 } else { hi - lo };
            // NaN anywhere must not hide behind max(): count it as an infinite difference.
            let max_abs_diff = va.iter().zip(vb).fold(0.0f64, |m, (x, y)| {
                let d = (y - x).abs();
                if d.is_nan() {
                    f64::INFINITY
                } else {
                    m.max(d)
                }
            });
            let scale = if range > 0.0 {
                range
            } else {
                let peak = va.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                if peak > 0.0 {
                    peak
                } else {
                    1.0
                }
            };
            channels.push(ChannelDiff {
                channel: name.clone(),
                unit: unit.clone(),
                range,
                max_abs_diff,
                max_rel_diff: max_abs_diff / scale,
            });
        }
        if a.jitter.len() != axes.len() || b.jitter.len() != axes.len() {
            return Err(mismatch(format!("case {c}: jitter of different axes")));
        }
        let mut jitter = Vec::new();
        for (axis, (ja, jb)) in axes.iter().zip(a.jitter.iter().zip(&b.jitter)) {
            if ja.len() != jb.len() {
                return Err(mismatch(format!("case {c}: jitter of different windows")));
            }
            for (wa, wb) in ja.iter().zip(jb) {
                for (metric, x, y) in [
                    ("peak_to_peak", wa.peak_to_peak, wb.peak_to_peak),
                    ("rms", wa.rms, wb.rms),
                ] {
                    let r = rel(x, y);
                    jitter.push(JitterDiff {
                        axis: axis.clone(),
                        window_s: wa.window_s,
                        metric,
                        cpu: x,
                        other: y,
                        rel_diff: if r.is_nan() { f64::INFINITY } else { r },
                    });
                }
            }
        }
        let max_of = |it: &mut dyn Iterator<Item = f64>| it.fold(0.0f64, f64::max);
        cases.push(CaseDiff {
            case: c,
            max_rel_diff_history: max_of(
                &mut channels
                    .iter()
                    .filter(|d| d.channel.starts_with("los_"))
                    .map(|d| d.max_rel_diff),
            ),
            max_rel_diff_history_all: max_of(&mut channels.iter().map(|d| d.max_rel_diff)),
            max_rel_diff_jitter: max_of(&mut jitter.iter().map(|d| d.rel_diff)),
            channels,
            jitter,
        });
    }
    let max_of = |f: fn(&CaseDiff) -> f64| cases.iter().map(f).fold(0.0f64, f64::max);
    Ok(Comparison {
        max_rel_diff_history: max_of(|c| c.max_rel_diff_history),
        max_rel_diff_history_all: max_of(|c| c.max_rel_diff_history_all),
        max_rel_diff_jitter: max_of(|c| c.max_rel_diff_jitter),
        cases,
    })
}

/// A validation run: both outcomes, their comparison and timings.
#[derive(Debug, Clone)]
pub struct Validation {
    /// The CPU reference's outcomes.
    pub cpu: Vec<CaseOutcome>,
    /// The other backend's outcomes.
    pub other: Vec<CaseOutcome>,
    /// Their differences.
    pub comparison: Comparison,
    /// Wall time of the CPU reference, s.
    pub cpu_s: f64,
    /// Wall time of the other backend, s.
    pub other_s: f64,
}

/// Runs `cases` of `study` on the CPU reference and on `backend`, histories every step, and
/// compares them.
pub fn validate_study(
    study: &Study,
    cases: &[CaseSpec],
    reference: &ReferenceBackend,
    backend: &dyn Backend,
) -> Result<Validation> {
    let t0 = Instant::now();
    let cpu = study.run(reference, cases, Some(1))?;
    let cpu_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    // The backend under test with the predictors the command line would give it.
    let predictor = predictor_backend_for(backend, None);
    let other = study.run(
        StageBackends::new(backend, predictor.as_deref()),
        cases,
        Some(1),
    )?;
    let other_s = t1.elapsed().as_secs_f64();
    let comparison = compare(&study.rows.axis_names, &cpu, &other)?;
    Ok(Validation {
        cpu,
        other,
        comparison,
        cpu_s,
        other_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jitter::WindowJitter;
    use crate::mmc::pipeline::CaseHistory;

    fn outcome(channels: Vec<(&str, Vec<f64>)>, jitter: Vec<Vec<(f64, f64)>>) -> CaseOutcome {
        let n = channels.first().map_or(0, |c| c.1.len());
        CaseOutcome {
            jitter: jitter
                .into_iter()
                .map(|axis| {
                    axis.into_iter()
                        .map(|(p2p, rms)| WindowJitter {
                            window_s: 1.0,
                            peak_to_peak: p2p,
                            peak_to_peak_bounds: None,
                            rms,
                            rms_bounds: None,
                            clamped: false,
                        })
                        .collect()
                })
                .collect(),
            history: Some(CaseHistory {
                every: 1,
                t: (0..n).map(|k| k as f64).collect(),
                channels: channels
                    .into_iter()
                    .map(|(n, v)| (n.to_string(), "arcsec".to_string(), v))
                    .collect(),
            }),
        }
    }

    #[test]
    fn differences_are_relative_to_the_range_and_to_each_jitter_value() {
        let axes = vec!["ceres_los_roll".to_string()];
        // LOS range 4 (from -1 to 3), largest difference 0.02 at k = 2: 0.005.
        // base: range 0, peak 2, difference 0.1: 0.05 (not a LOS channel).
        let cpu = vec![outcome(
            vec![
                ("los_roll", vec![-1.0, 0.0, 3.0, 1.0]),
                ("base_roll", vec![2.0, 2.0, 2.0, 2.0]),
            ],
            vec![vec![(4.0, 1.0)]],
        )];
        let other = vec![outcome(
            vec![
                ("los_roll", vec![-1.0, 0.01, 3.02, 1.0]),
                ("base_roll", vec![2.0, 2.1, 2.0, 2.0]),
            ],
            vec![vec![(4.004, 0.999)]],
        )];
        let c = compare(&axes, &cpu, &other).unwrap();
        assert!((c.max_rel_diff_history - 0.005).abs() < 1e-12, "{c:?}");
        assert!((c.max_rel_diff_history_all - 0.05).abs() < 1e-12, "{c:?}");
        assert!((c.max_rel_diff_jitter - 1e-3).abs() < 1e-12, "{c:?}");
        assert_eq!(c.cases[0].jitter.len(), 2);
        // Identical outcomes compare as zero.
        let same = compare(&axes, &cpu, &cpu).unwrap();
        assert_eq!(same.max_rel_diff_history, 0.0);
        assert_eq!(same.max_rel_diff_jitter, 0.0);
    }

    #[test]
    fn a_nan_is_an_infinite_difference_not_a_pass() {
        let axes = vec!["los".to_string()];
        let cpu = vec![outcome(
            vec![("los_roll", vec![0.0, 1.0])],
            vec![vec![(1.0, 0.5)]],
        )];
        let other = vec![outcome(
            vec![("los_roll", vec![0.0, f64::NAN])],
            vec![vec![(f64::NAN, 0.5)]],
        )];
        let c = compare(&axes, &cpu, &other).unwrap();
        assert!(c.max_rel_diff_history.is_infinite());
        assert!(c.max_rel_diff_jitter.is_infinite());
    }

    #[test]
    fn mismatched_outcomes_are_errors() {
        let axes = vec!["los".to_string()];
        let a = vec![outcome(
            vec![("los_roll", vec![0.0, 1.0])],
            vec![vec![(1.0, 0.5)]],
        )];
        let b = vec![outcome(
            vec![("los_roll", vec![0.0, 1.0, 2.0])],
            vec![vec![(1.0, 0.5)]],
        )];
        assert!(compare(&axes, &a, &b).is_err());
        assert!(compare(&axes, &a, &[]).is_err());
    }

    #[test]
    fn shorten_clamps_windows_and_checks_the_result() {
        let text = r#"
            model = "m"
            duration = 1100.0
            windows = [1.0, 9.0, 60.0, 1000.0]
        "#;
        let path = Path::new("s.toml");
        let mut sc: Scenario = toml::from_str(text).unwrap();
        shorten(&mut sc, path, Some(12.0), Some(0.002)).unwrap();
        assert_eq!(sc.windows, vec![1.0, 9.0, 12.0]);
        assert_eq!(sc.duration, 12.0);
        assert_eq!(sc.dt, 0.002);
        let e = shorten(&mut sc, path, Some(0.001), None).unwrap_err();
        assert!(e.to_string().starts_with("--duration"), "{e}");
        let e = shorten(&mut sc, path, None, Some(-1.0)).unwrap_err();
        assert!(e.to_string().starts_with("--dt"), "{e}");
    }
}
