//! Study files: a base scenario plus `[study]` with sweep axes or a Monte Carlo definition,
//! resolved against the model into a [`Plan`] that gives every case's [`CaseSpec`] from its
//! index alone.
//!
//! ```toml
//! name = "MODIS-T: predictor frequency error of mode 22"
//! scenario = "../modis_t.toml"   # base scenario, relative to this file (or an inline [scenario] table)
//! # dt = 0.005                   # optional overrides of the base scenario's record
//! # duration = 30.0
//! # windows = [1.0, 9.0]
//! # metrics = ["rpe_rms"]     # ECSS indices per case in cases.csv (docs/studies.md)
//!
//! [[study.sweep]]                # one axis: 1-D; two: 2-D grid (the last axis varies fastest)
//! parameter = "predictor_frequency_factor"
//! modes = "22"
//! start = 0.9
//! stop = 1.1
//! count = 21
//! ```
//!
//! Monte Carlo:
//!
//! ```toml
//! [study.monte_carlo]
//! n = 256
//! seed = 1
//! sampling = "sobol"            # random | lhs | sobol
//! perturb = "truth"             # default model of frequency_factor/damping: truth | predictor | both
//! sensitivity = "rank"          # none | rank | sobol (Saltelli: n (k + 2) runs)
//! # predictors = ["model", "identified", "perfect"]  # every truth sample with each predictor
//!
//! [[study.monte_carlo.parameter]]
//! parameter = "frequency_factor"
//! modes = "flexible"
//! per_mode = true
//! distribution = "normal"
//! mean = 1.0
//! sigma = 0.05
//! ```
//!
//! The parameter names and their meaning: docs/studies.md.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::model_files::toml_error;
use crate::mmc::pipeline::{from_scenario, from_scenario_deferred, CaseSpec, Study};
use crate::model::{ModalModel, ModeSelection};
use crate::scenario::{Compensation, Scenario};

use super::sampling::{Design, Distribution, Sampling};
use super::sha256::Sha256;

/// A study file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Name shown in reports (default: the base scenario's).
    #[serde(default)]
    pub name: String,
    /// The base scenario: a path relative to the study file, or an inline scenario table
    /// (its `model` relative to the study file).
    pub scenario: toml::Value,
    /// Overrides the base scenario's step, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// Overrides the base scenario's duration, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Overrides the base scenario's jitter windows, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub windows: Option<Vec<f64>>,
    /// Overrides the base scenario's ECSS `metrics` (src/ecss.rs): each case's indices go
    /// to `cases.csv` as `{axis}_{metric}_{window}s` columns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<Vec<String>>,
    /// The study.
    pub study: StudySection,
}

/// The `[study]` table.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySection {
    /// Sweep axes (a grid over all of them).
    #[serde(default)]
    pub sweep: Vec<SweepAxis>,
    /// A Monte Carlo study.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monte_carlo: Option<MonteCarloDef>,
    /// Bootstrap resamples for the confidence intervals of the statistics.
    #[serde(default = "default_bootstrap")]
    pub bootstrap: usize,
    /// Confidence level of every interval.
    #[serde(default = "default_confidence")]
    pub confidence: f64,
}

fn default_bootstrap() -> usize {
    1000
}

fn default_confidence() -> f64 {
    0.95
}

/// Which model a frequency or damping parameter changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Which {
    /// The truth only: the predictor keeps the nominal value (a knowledge error).
    Truth,
    /// The predictor only (the report's frequency and damping errors).
    Predictor,
    /// Both: the structure differs from nominal and the predictor knows it.
    Both,
}

/// Point spacing of a `start`/`stop`/`count` axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Spacing {
    /// Equal steps.
    #[default]
    Linear,
    /// Equal ratios (start and stop > 0).
    Log,
}

/// Fields shared by sweep axes and Monte Carlo parameters: what is changed.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetDef {
    /// Parameter name (docs/studies.md lists them).
    pub parameter: String,
    /// Mode selection (`22`, `22,42,150,153,155`, `flexible`, `all`...).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modes: Option<String>,
    /// Keep only the selected modes in this band, Hz (inclusive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band_hz: Option<[f64; 2]>,
    /// Which model (`frequency_factor`, `damping`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<Which>,
    /// Which disturbance (0-based index in the scenario) for `disturbance_delay_s` (default all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<usize>,
    /// Which wheel (0-based index in the scenario's `[[wheels]]`) for `wheel_speed_rpm` (default all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel: Option<usize>,
}

/// One sweep axis.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepAxis {
    /// What is swept.
    #[serde(flatten)]
    pub target: TargetDef,
    /// The points (numbers, or strings for `predictor_modes` and `compensation`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<toml::Value>>,
    /// First point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
    /// Last point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<f64>,
    /// Number of points from `start` to `stop`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
    /// Spacing of `start`..`stop`.
    #[serde(default)]
    pub spacing: Spacing,
}

/// Sensitivity analysis of a Monte Carlo study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensitivityKind {
    /// None.
    #[default]
    None,
    /// Spearman rank correlations of every parameter column with every output (the cheap option).
    Rank,
    /// Sobol' first and total indices from Saltelli sampling: `n (k + 2)` runs for `k` parameters.
    Sobol,
}

/// `[study.monte_carlo]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloDef {
    /// Number of samples (base samples for Saltelli sensitivity).
    pub n: u64,
    /// Seed of every random stream.
    pub seed: u64,
    /// How samples are placed.
    #[serde(default = "default_sampling")]
    pub sampling: Sampling,
    /// Default `model` of `frequency_factor` and `damping` parameters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturb: Option<Which>,
    /// Sensitivity analysis.
    #[serde(default)]
    pub sensitivity: SensitivityKind,
    /// The uncertain parameters.
    #[serde(default)]
    pub parameter: Vec<McParameter>,
    /// Predictors each truth sample runs with (empty: the base scenario's own, as without
    /// this field). Every frequency and damping parameter then perturbs the truth.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub predictors: Vec<PredictorKind>,
}

/// A predictor of `[study.monte_carlo] predictors`: what the MMC predictor of a truth sample
/// knows of its modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PredictorKind {
    /// The nominal finite-element predictor (`predictor_modes` of the base scenario at their
    /// nominal frequency and damping): the sample's draws are a knowledge error.
    Model,
    /// The predictor identified from the base scenario's `[mmc.identification]` experiment
    /// run on the sample's own truth, with its own sensor noise
    /// ([`identification_noise_seed`]).
    Identified,
    /// Perfect knowledge: the predictor modes at the sample's true frequency and damping
    /// (exactly the cases of `perturb = "both"`).
    Perfect,
}

impl PredictorKind {
    /// The name in study files and in `cases.csv`'s `predictor` column.
    pub fn name(self) -> &'static str {
        match self {
            PredictorKind::Model => "model",
            PredictorKind::Identified => "identified",
            PredictorKind::Perfect => "perfect",
        }
    }
}

/// The sensor-noise seed of the identification experiment of Monte Carlo case `case`, from
/// the experiment's `seed` (`[mmc.identification] seed`): every truth sample gets its own
/// noise record, the same whatever the shard, batch or threads.
pub fn identification_noise_seed(seed: u64, case: u64) -> u64 {
    super::sampling::key(seed, super::sampling::domain::IDENTIFICATION_NOISE, case)
}

fn default_sampling() -> Sampling {
    Sampling::Random
}

/// Distribution names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistKind {
    /// `mean`, `sigma`.
    Normal,
    /// `mean`, `sigma`, `lower`, `upper`.
    TruncatedNormal,
    /// `lower`, `upper`.
    Uniform,
    /// `median`, `sigma` (of the logarithm).
    Lognormal,
}

/// One uncertain parameter.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct McParameter {
    /// What is perturbed.
    #[serde(flatten)]
    pub target: TargetDef,
    /// One independent draw per selected mode (default: one draw for the whole selection).
    #[serde(default)]
    pub per_mode: bool,
    /// The distribution.
    pub distribution: DistKind,
    /// Mean (normal, truncated normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Standard deviation (normal, truncated normal: of the value; lognormal: of its logarithm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// Lower bound (uniform, truncated normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<f64>,
    /// Upper bound (uniform, truncated normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<f64>,
    /// Median (lognormal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub median: Option<f64>,
}

/// What a parameter changes, resolved.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// Frequency factors of `modes` in `model`.
    Frequency {
        /// Which model.
        model: Which,
        /// 0-based modes.
        modes: Vec<usize>,
    },
    /// Damping ratio of `modes` (every mode when `None`) in `model`.
    Damping {
        /// Which model.
        model: Which,
        /// 0-based modes, or every mode.
        modes: Option<Vec<usize>>,
    },
    /// Lag rate, 1/s.
    LagRate,
    /// True mirror inertia over baseline (the assumed follows unless set).
    InertiaFactor,
    /// Assumed mirror inertia over baseline.
    AssumedInertiaFactor,
    /// NAVBASE feedback rate, Hz.
    FeedbackRateHz,
    /// Predictor mode set (string values).
    PredictorModes,
    /// Compensation scheme (string values).
    Compensation,
    /// ACS closed-loop bandwidth, Hz (a separate study per value).
    AcsBandwidthHz,
    /// Time shift of one disturbance (or all), s (a separate study per value).
    DisturbanceDelayS {
        /// 0-based disturbance, or all.
        which: Option<usize>,
    },
    /// Constant speed of one reaction wheel (or all), rpm, replacing its speed profile: a
    /// per-case value whose loads the batch generates ([`Plan::wheel_speeds_batched`]), or
    /// where a case can be an MMC one a separate study per value.
    WheelSpeedRpm {
        /// 0-based wheel, or all.
        which: Option<usize>,
    },
}

impl Target {
    /// Parameters that change the shared part of a study (controller, record): cases with
    /// different values run as separate [`Study`] builds (`wheel_speed_rpm` only where
    /// [`Plan::wheel_speeds_batched`] is false).
    pub fn is_study_level(&self) -> bool {
        matches!(
            self,
            Target::AcsBandwidthHz
                | Target::DisturbanceDelayS { .. }
                | Target::WheelSpeedRpm { .. }
        )
    }

    fn domain(&self) -> Domain {
        match self {
            Target::Damping { .. } => Domain::NonNegative,
            Target::DisturbanceDelayS { .. } | Target::WheelSpeedRpm { .. } => Domain::Finite,
            Target::PredictorModes | Target::Compensation => Domain::Text,
            _ => Domain::Positive,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Domain {
    Positive,
    NonNegative,
    Finite,
    Text,
}

impl Domain {
    fn check(self, v: f64) -> bool {
        match self {
            Domain::Positive => v.is_finite() && v > 0.0,
            Domain::NonNegative => v.is_finite() && v >= 0.0,
            Domain::Finite => v.is_finite(),
            Domain::Text => false,
        }
    }
    fn words(self) -> &'static str {
        match self {
            Domain::Positive => "> 0",
            Domain::NonNegative => ">= 0",
            Domain::Finite => "finite",
            Domain::Text => "a string",
        }
    }
}

/// One value of a parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number.
    Num(f64),
    /// A predictor mode set: its text and resolved 0-based modes.
    Modes(String, Vec<usize>),
    /// A compensation scheme.
    Comp(Compensation),
}

impl Value {
    /// The CSV text of the value (numbers round-trip exactly).
    pub fn text(&self) -> String {
        match self {
            Value::Num(x) => fmt_num(*x),
            Value::Modes(t, _) => t.clone(),
            Value::Comp(c) => match c {
                Compensation::None => "none".into(),
                Compensation::Mmc => "mmc".into(),
                Compensation::NavbaseFeedback => "navbase_feedback".into(),
            },
        }
    }
}

/// A number as CSV text: the shortest text that reads back to the same bits.
pub fn fmt_num(x: f64) -> String {
    if x == 0.0 || (x.abs() >= 1e-4 && x.abs() < 1e7) || !x.is_finite() {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Where a parameter's values come from.
#[derive(Debug, Clone)]
pub enum Source {
    /// Sweep points.
    Sweep(Vec<Value>),
    /// A distribution; `per_mode` gives one column (one draw) per mode.
    Random {
        /// The distribution.
        dist: Distribution,
        /// One draw per mode.
        per_mode: bool,
    },
}

/// A resolved parameter.
#[derive(Debug, Clone)]
pub struct Param {
    /// Column name (per-mode columns append `[m<k>]`).
    pub label: String,
    /// What it changes.
    pub target: Target,
    /// Its values.
    pub source: Source,
    /// Column names.
    pub columns: Vec<String>,
    /// For per-mode draws: the mode of each column.
    pub column_modes: Vec<usize>,
}

/// The kind of study.
#[derive(Debug, Clone)]
pub enum Kind {
    /// A grid over the sweep axes (`Param::source` is `Sweep`), last axis fastest.
    Sweep,
    /// Monte Carlo.
    MonteCarlo {
        /// Base samples.
        n: u64,
        /// Seed.
        seed: u64,
        /// Sampling.
        sampling: Sampling,
        /// Sensitivity.
        sensitivity: SensitivityKind,
    },
}

/// A study resolved against its model: every case from its index.
pub struct Plan {
    /// The study file.
    pub path: PathBuf,
    /// Name.
    pub name: String,
    /// The base scenario (overrides applied) and the path its relative paths resolve against.
    pub scenario: Scenario,
    /// Path the scenario's relative paths are resolved against.
    pub scenario_path: PathBuf,
    /// The base study (its truth model, record, ACS).
    pub base: Study,
    /// The base case (from the scenario's `[mmc]`).
    pub base_case: CaseSpec,
    /// Kind.
    pub kind: Kind,
    /// Parameters (sweep axes or uncertain parameters), in file order.
    pub params: Vec<Param>,
    /// Number of cases.
    pub n_cases: u64,
    /// Bootstrap resamples.
    pub bootstrap: usize,
    /// Confidence level.
    pub confidence: f64,
    /// SHA-256 of the canonical definition and the model's numbers, hex.
    pub hash: String,
    /// The canonical definition (JSON).
    pub canonical: serde_json::Value,
    /// `[study.monte_carlo] predictors` (empty: one run per case, the base scenario's
    /// predictor).
    pub predictors: Vec<PredictorKind>,
    design: Option<Design>,
    base_assumed_set: bool,
}

/// One case, ready to run.
#[derive(Debug, Clone)]
pub struct CaseInstance {
    /// Case index.
    pub index: u64,
    /// Values of the study-level parameters (bit patterns): cases with equal keys share a study.
    pub group: Vec<u64>,
    /// The case.
    pub spec: CaseSpec,
    /// Every parameter column's value.
    pub values: Vec<Value>,
    /// The Saltelli matrix of the row (`A`, `B`, `AB<i>`), for Sobol' sensitivity designs.
    pub matrix: Option<String>,
    /// The predictor of this run, in a study with `predictors` (its `identified` model is
    /// filled in by the runner, which runs the experiment).
    pub predictor: Option<PredictorKind>,
}

fn parse_target(
    t: &TargetDef,
    default_model: Option<Which>,
    r: &Resolve<'_>,
    place: &str,
) -> Result<(String, Target)> {
    let (model, locked, n_disturbances) = (r.model, r.locked, r.n_disturbances);
    let bad = |field: &str, what: String| Error::input(format!("{place}.{field}"), what);
    let modes = |default: &str| -> Result<Vec<usize>> {
        let text = t.modes.as_deref().unwrap_or(default);
        let field = format!("{place}.modes");
        let mut ms = if text.trim().eq_ignore_ascii_case("flexible") {
            (0..model.n_modes())
                .filter(|&i| model.omega[i] > 0.0 && !locked.contains(&i))
                .collect()
        } else {
            ModeSelection::parse(text, &field)?.resolve(model, &field)?
        };
        if let Some([lo, hi]) = t.band_hz {
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi) {
                return Err(bad(
                    "band_hz",
                    format!("[{lo}, {hi}] must be two frequencies in Hz, low <= high"),
                ));
            }
            let two_pi = 2.0 * std::f64::consts::PI;
            ms.retain(|&i| model.omega[i] >= lo * two_pi && model.omega[i] <= hi * two_pi);
        }
        if ms.is_empty() {
            return Err(bad("modes", format!("`{text}` selects no mode")));
        }
        Ok(ms)
    };
    let no_modes = |name: &str| -> Result<()> {
        if t.modes.is_some() || t.band_hz.is_some() {
            return Err(bad(
                "modes",
                format!("`{name}` applies to the whole case: it takes no modes or band"),
            ));
        }
        Ok(())
    };
    let no_model = |name: &str| -> Result<()> {
        if t.model.is_some() {
            return Err(bad(
                "model",
                format!("`{name}` takes no model (only frequency_factor and damping do)"),
            ));
        }
        Ok(())
    };
    let name = t.parameter.as_str();
    if t.disturbance.is_some() && name != "disturbance_delay_s" {
        return Err(bad(
            "disturbance",
            "only disturbance_delay_s takes a disturbance index".into(),
        ));
    }
    if t.wheel.is_some() && name != "wheel_speed_rpm" {
        return Err(bad(
            "wheel",
            "only wheel_speed_rpm takes a wheel index".into(),
        ));
    }
    let generic = |explicit: Option<Which>| -> Result<Which> {
        match (explicit, t.model) {
            (Some(w), None) => Ok(w),
            (Some(w), Some(m)) if w == m => Ok(w),
            (Some(_), Some(_)) => Err(bad(
                "model",
                format!("`{name}` already names its model; leave `model` out"),
            )),
            (None, Some(m)) => Ok(m),
            (None, None) => default_model.ok_or_else(|| {
                bad(
                    "model",
                    format!("`{name}` needs model = \"truth\" | \"predictor\" | \"both\" (or use truth_{name} / predictor_{name})"),
                )
            }),
        }
    };
    let prefix = |w: Which| match w {
        Which::Truth => "truth_",
        Which::Predictor => "predictor_",
        Which::Both => "",
    };
    let sel_suffix = || {
        let mut s = String::new();
        if let Some(m) = &t.modes {
            s += &format!("[{m}]");
        }
        if let Some([lo, hi]) = t.band_hz {
            s += &format!("[{lo}-{hi}Hz]");
        }
        s
    };
    let (label, target) = match name {
        "frequency_factor" | "truth_frequency_factor" | "predictor_frequency_factor" => {
            let w = generic(match name {
                "truth_frequency_factor" => Some(Which::Truth),
                "predictor_frequency_factor" => Some(Which::Predictor),
                _ => None,
            })?;
            (
                format!("{}frequency_factor{}", prefix(w), sel_suffix()),
                Target::Frequency {
                    model: w,
                    modes: modes("flexible")?,
                },
            )
        }
        "damping" | "truth_damping" | "predictor_damping" => {
            let w = generic(match name {
                "truth_damping" => Some(Which::Truth),
                "predictor_damping" => Some(Which::Predictor),
                _ => None,
            })?;
            let ms = if t.modes.is_some() || t.band_hz.is_some() {
                Some(modes("all")?)
            } else {
                None
            };
            (
                format!("{}damping{}", prefix(w), sel_suffix()),
                Target::Damping {
                    model: w,
                    modes: ms,
                },
            )
        }
        "lag_rate" | "inertia_factor" | "assumed_inertia_factor" | "feedback_rate_hz"
        | "predictor_modes" | "compensation" | "acs_bandwidth_hz" => {
            no_modes(name)?;
            no_model(name)?;
            let target = match name {
                "lag_rate" => Target::LagRate,
                "inertia_factor" => Target::InertiaFactor,
                "assumed_inertia_factor" => Target::AssumedInertiaFactor,
                "feedback_rate_hz" => Target::FeedbackRateHz,
                "predictor_modes" => Target::PredictorModes,
                "compensation" => Target::Compensation,
                _ => Target::AcsBandwidthHz,
            };
            (name.to_string(), target)
        }
        "disturbance_delay_s" => {
            no_modes(name)?;
            no_model(name)?;
            if let Some(i) = t.disturbance {
                if i >= n_disturbances {
                    return Err(bad(
                        "disturbance",
                        format!(
                            "the scenario has {n_disturbances} disturbance(s), indices 0..{}",
                            n_disturbances.saturating_sub(1)
                        ),
                    ));
                }
            }
            (
                match t.disturbance {
                    Some(i) => format!("disturbance_delay_s[{i}]"),
                    None => "disturbance_delay_s".into(),
                },
                Target::DisturbanceDelayS {
                    which: t.disturbance,
                },
            )
        }
        "wheel_speed_rpm" => {
            no_modes(name)?;
            no_model(name)?;
            if r.n_wheels == 0 {
                return Err(bad(
                    "parameter",
                    "`wheel_speed_rpm` needs a scenario with [[wheels]]".into(),
                ));
            }
            if let Some(i) = t.wheel {
                if i >= r.n_wheels {
                    return Err(bad(
                        "wheel",
                        format!(
                            "the scenario has {} wheel(s), indices 0..{}",
                            r.n_wheels,
                            r.n_wheels - 1
                        ),
                    ));
                }
            }
            (
                match t.wheel {
                    Some(i) => format!("wheel_speed_rpm[{i}]"),
                    None => "wheel_speed_rpm".into(),
                },
                Target::WheelSpeedRpm { which: t.wheel },
            )
        }
        _ => {
            return Err(bad(
                "parameter",
                format!(
                    "unknown parameter `{name}`; known: frequency_factor, truth_frequency_factor, predictor_frequency_factor, damping, truth_damping, predictor_damping, lag_rate, inertia_factor, assumed_inertia_factor, feedback_rate_hz, predictor_modes, compensation, acs_bandwidth_hz, disturbance_delay_s, wheel_speed_rpm"
                ),
            ))
        }
    };
    Ok((label, target))
}

fn sweep_values(
    axis: &SweepAxis,
    target: &Target,
    model: &ModalModel,
    place: &str,
) -> Result<Vec<Value>> {
    let bad = |field: &str, what: String| Error::input(format!("{place}.{field}"), what);
    let domain = target.domain();
    let range_given = axis.start.is_some() || axis.stop.is_some() || axis.count.is_some();
    let values: Vec<Value> = match (&axis.values, range_given) {
        (Some(_), true) => {
            return Err(bad(
                "values",
                "give either values or start/stop/count, not both".into(),
            ))
        }
        (None, false) => {
            return Err(bad(
                "values",
                "the sweep has no points: give values = [...] or start, stop, count".into(),
            ))
        }
        (Some(vs), false) => {
            let mut out = Vec::with_capacity(vs.len());
            for (i, v) in vs.iter().enumerate() {
                let field = format!("values[{i}]");
                let val = match (domain, v) {
                    (Domain::Text, toml::Value::String(s)) => match target {
                        Target::PredictorModes => {
                            let f = format!("{place}.{field}");
                            let ms = ModeSelection::parse(s, &f)?.resolve(model, &f)?;
                            Value::Modes(s.clone(), ms)
                        }
                        _ => Value::Comp(match s.as_str() {
                            "none" => Compensation::None,
                            "mmc" => Compensation::Mmc,
                            "navbase_feedback" => Compensation::NavbaseFeedback,
                            other => {
                                return Err(bad(
                                    &field,
                                    format!(
                                    "unknown compensation `{other}`: none, mmc or navbase_feedback"
                                ),
                                ))
                            }
                        }),
                    },
                    (Domain::Text, _) => {
                        return Err(bad(&field, format!("must be a string, got {v}")))
                    }
                    (_, toml::Value::Float(x)) => Value::Num(*x),
                    (_, toml::Value::Integer(x)) => Value::Num(*x as f64),
                    (_, _) => return Err(bad(&field, format!("must be a number, got {v}"))),
                };
                if let Value::Num(x) = val {
                    if !domain.check(x) {
                        return Err(bad(
                            &field,
                            format!("{x} is out of range: must be {}", domain.words()),
                        ));
                    }
                }
                out.push(val);
            }
            out
        }
        (None, true) => {
            if domain == Domain::Text {
                return Err(bad(
                    "values",
                    "a string parameter needs values = [\"...\", ...]".into(),
                ));
            }
            let (start, stop, count) = match (axis.start, axis.stop, axis.count) {
                (Some(a), Some(b), Some(n)) => (a, b, n),
                _ => return Err(bad("count", "start, stop and count go together".into())),
            };
            if count == 0 {
                return Err(bad("count", "the sweep has no points (count = 0)".into()));
            }
            for (f, v) in [("start", start), ("stop", stop)] {
                if !domain.check(v) {
                    return Err(bad(
                        f,
                        format!("{v} is out of range: must be {}", domain.words()),
                    ));
                }
            }
            if axis.spacing == Spacing::Log && !(start > 0.0 && stop > 0.0) {
                return Err(bad(
                    "spacing",
                    "log spacing needs start and stop > 0".into(),
                ));
            }
            // Grid points rounded to 15 significant digits, so that 0.9 + 0.05 is written 0.95.
            let round = |x: f64| -> f64 { format!("{x:.14e}").parse().unwrap_or(x) };
            (0..count)
                .map(|i| {
                    let t = if count == 1 {
                        0.0
                    } else {
                        i as f64 / (count - 1) as f64
                    };
                    Value::Num(round(match axis.spacing {
                        Spacing::Linear => {
                            if i + 1 == count {
                                stop
                            } else {
                                start + t * (stop - start)
                            }
                        }
                        Spacing::Log => {
                            if i + 1 == count {
                                stop
                            } else {
                                start * (stop / start).powf(t)
                            }
                        }
                    }))
                })
                .collect()
        }
    };
    if values.is_empty() {
        return Err(bad(
            "values",
            "the sweep has no points (values is empty)".into(),
        ));
    }
    Ok(values)
}

fn distribution(p: &McParameter, place: &str) -> Result<Distribution> {
    let need = |name: &str, v: Option<f64>| {
        v.ok_or_else(|| {
            Error::input(
                format!("{place}.{name}"),
                format!("the {:?} distribution needs `{name}`", p.distribution).to_lowercase(),
            )
        })
    };
    let unused = |names: &[(&str, Option<f64>)]| -> Result<()> {
        for (n, v) in names {
            if v.is_some() {
                return Err(Error::input(
                    format!("{place}.{n}"),
                    format!(
                        "not a parameter of the {} distribution",
                        format!("{:?}", p.distribution).to_lowercase()
                    ),
                ));
            }
        }
        Ok(())
    };
    let d = match p.distribution {
        DistKind::Normal => {
            unused(&[("lower", p.lower), ("upper", p.upper), ("median", p.median)])?;
            Distribution::Normal {
                mean: need("mean", p.mean)?,
                sigma: need("sigma", p.sigma)?,
            }
        }
        DistKind::TruncatedNormal => {
            unused(&[("median", p.median)])?;
            Distribution::TruncatedNormal {
                mean: need("mean", p.mean)?,
                sigma: need("sigma", p.sigma)?,
                lower: need("lower", p.lower)?,
                upper: need("upper", p.upper)?,
            }
        }
        DistKind::Uniform => {
            unused(&[("mean", p.mean), ("sigma", p.sigma), ("median", p.median)])?;
            Distribution::Uniform {
                lower: need("lower", p.lower)?,
                upper: need("upper", p.upper)?,
            }
        }
        DistKind::Lognormal => {
            unused(&[("mean", p.mean), ("lower", p.lower), ("upper", p.upper)])?;
            Distribution::LogNormal {
                median: need("median", p.median)?,
                sigma: need("sigma", p.sigma)?,
            }
        }
    };
    d.validate(place)?;
    Ok(d)
}

/// SHA-256 of a model's numbers and DOF names (a changed model file changes the study hash).
fn model_digest(m: &ModalModel) -> String {
    let mut h = Sha256::new();
    h.update(m.name.as_bytes());
    for v in m.omega.iter().chain(&m.zeta) {
        h.update(&v.to_le_bytes());
    }
    for v in m.phi_in.iter().chain(m.phi_out.iter()) {
        h.update(&v.to_le_bytes());
    }
    for d in m.inputs.iter().chain(&m.outputs) {
        h.update(d.name.as_bytes());
        h.update(&[0]);
    }
    h.hex()
}

/// What parameter targets resolve against: the base study's truth model, its locked modes
/// and the number of disturbances.
struct Resolve<'a> {
    /// The truth model.
    model: &'a ModalModel,
    /// Modes the gimbal lock holds.
    locked: &'a [usize],
    /// Disturbances of the scenario.
    n_disturbances: usize,
    /// Reaction wheels of the scenario.
    n_wheels: usize,
}

/// The base scenario of a study file (a path relative to it or an inline table), with the
/// file's `dt`, `duration` and `windows` applied and checked; and the path its relative
/// paths resolve against.
fn base_scenario(file: &StudyFile, path: &Path, place: &str) -> Result<(Scenario, PathBuf)> {
    let base_dir = path.parent().unwrap_or(Path::new("."));
    let (mut scenario, scenario_path): (Scenario, PathBuf) = match &file.scenario {
        toml::Value::String(p) => {
            let sp = base_dir.join(p);
            (Scenario::read(&sp)?, sp)
        }
        toml::Value::Table(t) => {
            let sc: Scenario = toml::Value::Table(t.clone()).try_into().map_err(|e| {
                Error::input(
                    format!("{place}: scenario"),
                    format!("{e}").trim().to_string(),
                )
            })?;
            (sc, path.to_path_buf())
        }
        _ => {
            return Err(Error::input(
                format!("{place}: scenario"),
                "must be a scenario file path or an inline [scenario] table",
            ))
        }
    };
    if let Some(dt) = file.dt {
        scenario.dt = dt;
    }
    if let Some(d) = file.duration {
        scenario.duration = d;
    }
    if let Some(w) = &file.windows {
        scenario.windows = w.clone();
    }
    if let Some(m) = &file.metrics {
        if let Some(i) = m.iter().position(|n| n == crate::ecss::CURVE) {
            return Err(Error::input(
                format!("{place}: metrics[{i}]"),
                format!(
                    "`{}` is not a per-case value; `mmcsim run` on a scenario draws it",
                    crate::ecss::CURVE
                ),
            ));
        }
        scenario.metrics = m.clone();
    }
    scenario
        .validate(&scenario_path)
        .map_err(|e| overridden_field_error(e, file, &scenario_path, place))?;
    Ok((scenario, scenario_path))
}

/// An error in a field the study file set (`windows`, `metrics`) names the study file's
/// field, where the typo is, not the base scenario's.
fn overridden_field_error(e: Error, file: &StudyFile, scenario: &Path, place: &str) -> Error {
    match e {
        Error::Input { place: p, what } => {
            let prefix = format!("{}: ", scenario.display());
            let field = p.strip_prefix(&prefix).filter(|f| {
                (file.windows.is_some() && f.starts_with("windows"))
                    || (file.metrics.is_some() && f.starts_with("metrics"))
            });
            match field {
                Some(f) => Error::Input {
                    place: format!("{place}: {f}"),
                    what,
                },
                None => Error::Input { place: p, what },
            }
        }
        other => other,
    }
}

/// The confidence level is in (0, 1) and there are at least 10 bootstrap resamples.
fn check_statistics(s: &StudySection, place: &str) -> Result<()> {
    if !(s.confidence > 0.0 && s.confidence < 1.0) {
        return Err(Error::input(
            format!("{place}: study.confidence"),
            format!("must be in (0, 1), got {}", s.confidence),
        ));
    }
    if s.bootstrap < 10 {
        return Err(Error::input(
            format!("{place}: study.bootstrap"),
            format!("needs at least 10 resamples, got {}", s.bootstrap),
        ));
    }
    Ok(())
}

/// The kind of study and its parameters: sweep axes or Monte Carlo parameters (exactly one
/// of them).
fn resolve_params(s: &StudySection, r: &Resolve, place: &str) -> Result<(Kind, Vec<Param>)> {
    match (s.sweep.is_empty(), &s.monte_carlo) {
        (false, Some(_)) => Err(Error::input(
            format!("{place}: study"),
            "has both sweep axes and a monte_carlo table: one study per file",
        )),
        (true, None) => Err(Error::input(
            format!("{place}: study"),
            "defines no study: add [[study.sweep]] axes or a [study.monte_carlo] table",
        )),
        (false, None) => Ok((Kind::Sweep, sweep_params(&s.sweep, r, place)?)),
        (true, Some(mc)) => {
            let params = monte_carlo_params(mc, r, place)?;
            let kind = Kind::MonteCarlo {
                n: mc.n,
                seed: mc.seed,
                sampling: mc.sampling,
                sensitivity: mc.sensitivity,
            };
            Ok((kind, params))
        }
    }
}

/// The parameters of the sweep axes, each with its values.
fn sweep_params(axes: &[SweepAxis], r: &Resolve, place: &str) -> Result<Vec<Param>> {
    let mut params = Vec::new();
    for (i, axis) in axes.iter().enumerate() {
        let p = format!("{place}: study.sweep[{i}]");
        let (label, target) = parse_target(&axis.target, None, r, &p)?;
        let values = sweep_values(axis, &target, r.model, &p)?;
        params.push(Param {
            columns: vec![label.clone()],
            column_modes: Vec::new(),
            label,
            target,
            source: Source::Sweep(values),
        });
    }
    Ok(params)
}

/// The uncertain parameters of `[study.monte_carlo]`.
fn monte_carlo_params(mc: &MonteCarloDef, r: &Resolve, place: &str) -> Result<Vec<Param>> {
    let p0 = format!("{place}: study.monte_carlo");
    if mc.n == 0 {
        return Err(Error::input(format!("{p0}.n"), "must be at least 1"));
    }
    if mc.parameter.is_empty() {
        return Err(Error::input(
            format!("{p0}.parameter"),
            "a Monte Carlo study needs at least one [[study.monte_carlo.parameter]]",
        ));
    }
    mc.parameter
        .iter()
        .enumerate()
        .map(|(i, mp)| monte_carlo_param(mp, mc.perturb, r, &format!("{p0}.parameter[{i}]")))
        .collect()
}

/// One uncertain parameter (`p` names it in errors): its target, its distribution, which must
/// stay in the target's domain over 6 sigma, and its columns (one per mode for `per_mode`).
fn monte_carlo_param(
    mp: &McParameter,
    perturb: Option<Which>,
    r: &Resolve,
    p: &str,
) -> Result<Param> {
    let (label, target) = parse_target(&mp.target, perturb, r, p)?;
    let domain = target.domain();
    if domain == Domain::Text {
        return Err(Error::input(
            format!("{p}.parameter"),
            format!("`{}` takes strings: sweep it instead", mp.target.parameter),
        ));
    }
    let dist = distribution(mp, p)?;
    let (lo, hi) = dist.practical_range();
    if !domain.check(lo) || !domain.check(hi) {
        return Err(Error::input(
            p.to_string(),
            format!(
                "the distribution reaches [{}, {}] (6 sigma), but `{}` must be {}: use truncated_normal, uniform or lognormal",
                fmt_num(lo), fmt_num(hi), mp.target.parameter, domain.words()
            ),
        ));
    }
    let mode_list = match &target {
        Target::Frequency { modes, .. } => Some(modes.clone()),
        Target::Damping { modes, .. } => modes.clone(),
        _ => None,
    };
    let (columns, column_modes) = if mp.per_mode {
        let ms = mode_list.ok_or_else(|| {
            Error::input(
                format!("{p}.per_mode"),
                "per_mode needs a mode selection (modes = ...)",
            )
        })?;
        let base_name = label.split('[').next().unwrap_or(&label).to_string();
        (
            ms.iter()
                .map(|m| format!("{base_name}[m{}]", m + 1))
                .collect(),
            ms,
        )
    } else {
        (vec![label.clone()], Vec::new())
    };
    Ok(Param {
        label,
        target,
        source: Source::Random {
            dist,
            per_mode: mp.per_mode,
        },
        columns,
        column_modes,
    })
}

/// Column names must be unique (two parameters on one column would race).
fn check_unique_columns(params: &[Param], place: &str) -> Result<()> {
    let mut seen = std::collections::BTreeSet::new();
    for p in params {
        for c in &p.columns {
            if !seen.insert(c.clone()) {
                return Err(Error::input(
                    format!("{place}: study"),
                    format!("parameter column `{c}` is defined twice"),
                ));
            }
        }
    }
    Ok(())
}

/// A predictor-only frequency factor must touch a predictor mode (unless the predictor modes
/// are swept, or the base case does not compensate with MMC).
fn check_predictor_frequencies(
    params: &[Param],
    base_case: &CaseSpec,
    scenario: &Scenario,
    place: &str,
) -> Result<()> {
    let swept_modes = params.iter().any(|p| p.target == Target::PredictorModes);
    for p in params {
        if let Target::Frequency {
            model: Which::Predictor,
            modes,
        } = &p.target
        {
            if !swept_modes
                && base_case.compensation == Compensation::Mmc
                && !modes.iter().any(|m| base_case.predictor_modes.contains(m))
            {
                return Err(Error::input(
                    format!("{place}: study"),
                    format!(
                        "`{}` changes no mode of the predictor ({})",
                        p.label, scenario.mmc.predictor_modes
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// `[study.monte_carlo] predictors`: each listed once; an MMC base scenario; `identified`
/// only with the base scenario's `[mmc.identification]`; every frequency and damping
/// parameter on the truth (each predictor then knows the draws as it says).
fn check_predictors(
    predictors: &[PredictorKind],
    params: &[Param],
    base: &Study,
    base_case: &CaseSpec,
    scenario_path: &Path,
    place: &str,
) -> Result<()> {
    let field = |k: &str| format!("{place}: study.monte_carlo.{k}");
    for (i, p) in predictors.iter().enumerate() {
        if predictors[..i].contains(p) {
            return Err(Error::input(
                field(&format!("predictors[{i}]")),
                format!("`{}` is listed twice", p.name()),
            ));
        }
        if *p == PredictorKind::Identified && base.identification.is_none() {
            return Err(Error::input(
                field(&format!("predictors[{i}]")),
                format!(
                    "\"identified\" needs an identification experiment: the base scenario {} has no [mmc.identification] (with mmc.predictor = \"identified\")",
                    scenario_path.display()
                ),
            ));
        }
    }
    if !predictors.is_empty() && base_case.compensation != Compensation::Mmc {
        return Err(Error::input(
            field("predictors"),
            "compare MMC predictors: the base scenario needs mmc.compensation = \"mmc\"",
        ));
    }
    for (i, p) in params.iter().enumerate().filter(|_| !predictors.is_empty()) {
        let on = match &p.target {
            Target::Frequency { model, .. } | Target::Damping { model, .. } => *model,
            _ => continue,
        };
        if on != Which::Truth {
            return Err(Error::input(
                field(&format!("parameter[{i}].model")),
                format!(
                    "`{}`: with predictors, frequency and damping parameters perturb the truth (model = \"truth\" or perturb = \"truth\"); each predictor knows the draws as its name says",
                    p.label
                ),
            ));
        }
    }
    Ok(())
}

/// The number of cases (the grid's size, the Monte Carlo samples, or `n (k + 2)` for a
/// Saltelli design over `k` parameters) and the sampling design of a Monte Carlo study.
fn case_count(kind: &Kind, params: &[Param], place: &str) -> Result<(u64, Option<Design>)> {
    let dims: usize = params.iter().map(|p| p.columns.len()).sum();
    Ok(match kind {
        Kind::Sweep => {
            let mut n: u64 = 1;
            for p in params {
                if let Source::Sweep(v) = &p.source {
                    n = n.checked_mul(v.len() as u64).ok_or_else(|| {
                        Error::input(format!("{place}: study.sweep"), "too many grid points")
                    })?;
                }
            }
            (n, None)
        }
        Kind::MonteCarlo {
            n,
            seed,
            sampling,
            sensitivity,
        } => {
            let (cases, ddims) = if *sensitivity == SensitivityKind::Sobol {
                let k = params.len() as u64;
                (n.checked_mul(k + 2), 2 * dims)
            } else {
                (Some(*n), dims)
            };
            let cases = cases.ok_or_else(|| {
                Error::input(format!("{place}: study.monte_carlo.n"), "too many cases")
            })?;
            (cases, Some(Design::new(*sampling, *n, ddims, *seed)?))
        }
    })
}

/// The canonical definition and its SHA-256: the study section, the resolved base scenario
/// (the record overrides applied), and the model's digest.
fn canonical_definition(
    name: &str,
    scenario: &Scenario,
    study: &StudySection,
    model: &ModalModel,
) -> (serde_json::Value, String) {
    let canonical = serde_json::json!({
        "format": "mmcsim-study-definition-1",
        "name": name,
        "scenario": scenario,
        "study": study,
        "model_sha256": model_digest(model),
    });
    let hash = {
        let mut h = Sha256::new();
        h.update(serde_json::to_string(&canonical).expect("json").as_bytes());
        h.hex()
    };
    (canonical, hash)
}

impl Plan {
    /// Reads and resolves a study file. Every error is an input error naming the file and field.
    ///
    /// The steps: the base scenario (with the file's record overrides); the statistics
    /// options; the base study; the parameters (sweep axes or Monte Carlo parameters) and
    /// their checks; the number of cases and the sampling design; the canonical definition
    /// and its hash.
    pub fn load(path: &Path) -> Result<Plan> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Resolves the text of a study file as if read from `path` (errors name it; the base
    /// scenario and model are found relative to it): [`Plan::load`] after the file is read.
    pub fn parse(text: &str, path: &Path) -> Result<Plan> {
        let file: StudyFile = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
        let place = path.display().to_string();
        let (scenario, scenario_path) = base_scenario(&file, path, &place)?;
        let s = &file.study;
        check_statistics(s, &place)?;
        let predictors = s
            .monte_carlo
            .as_ref()
            .map(|m| m.predictors.clone())
            .unwrap_or_default();
        // With predictors, the experiment runs on each case's truth, never on the nominal one.
        let (base, base_case) = match predictors.is_empty() {
            true => from_scenario(&scenario, &scenario_path)?,
            false => from_scenario_deferred(&scenario, &scenario_path)?,
        };
        let r = Resolve {
            model: &base.truth,
            locked: &base.locked,
            n_disturbances: scenario.disturbances.len(),
            n_wheels: scenario.wheels.len(),
        };
        let (kind, params) = resolve_params(s, &r, &place)?;
        check_unique_columns(&params, &place)?;
        check_predictor_frequencies(&params, &base_case, &scenario, &place)?;
        check_predictors(
            &predictors,
            &params,
            &base,
            &base_case,
            &scenario_path,
            &place,
        )?;
        let (n_cases, design) = case_count(&kind, &params, &place)?;
        let name = if file.name.is_empty() {
            base.name.clone()
        } else {
            file.name.clone()
        };
        let (canonical, hash) = canonical_definition(&name, &scenario, s, &base.truth);
        Ok(Plan {
            path: path.to_path_buf(),
            name,
            base_assumed_set: scenario.mmc.assumed_inertia_factor.is_some(),
            scenario,
            scenario_path,
            base,
            base_case,
            kind,
            params,
            n_cases,
            bootstrap: s.bootstrap,
            confidence: s.confidence,
            hash,
            canonical,
            predictors,
            design,
        })
    }

    /// Every parameter column, in order.
    pub fn columns(&self) -> Vec<String> {
        self.params
            .iter()
            .flat_map(|p| p.columns.iter().cloned())
            .collect()
    }

    /// Number of Saltelli parameter groups `k` (Sobol' sensitivity), if any.
    pub fn saltelli_k(&self) -> Option<usize> {
        match self.kind {
            Kind::MonteCarlo {
                sensitivity: SensitivityKind::Sobol,
                ..
            } => Some(self.params.len()),
            _ => None,
        }
    }

    /// The values of every column of case `index`, and its Saltelli matrix label.
    fn values(&self, index: u64) -> (Vec<Value>, Option<String>) {
        match &self.kind {
            Kind::Sweep => {
                let mut rest = index;
                let mut picks = vec![0usize; self.params.len()];
                for (i, p) in self.params.iter().enumerate().rev() {
                    if let Source::Sweep(v) = &p.source {
                        let n = v.len() as u64;
                        picks[i] = (rest % n) as usize;
                        rest /= n;
                    }
                }
                (
                    self.params
                        .iter()
                        .zip(picks)
                        .map(|(p, k)| match &p.source {
                            Source::Sweep(v) => v[k].clone(),
                            Source::Random { .. } => unreachable!("sweep plans hold sweep values"),
                        })
                        .collect(),
                    None,
                )
            }
            Kind::MonteCarlo { .. } => {
                let design = self.design.as_ref().expect("design");
                let dims: usize = self.params.iter().map(|p| p.columns.len()).sum();
                let (u, matrix) = match self.saltelli_k() {
                    None => (design.point(index), None),
                    Some(k) => {
                        let j = index / (k as u64 + 2);
                        let r = (index % (k as u64 + 2)) as usize;
                        let both = design.point(j);
                        let (a, b) = both.split_at(dims);
                        match r {
                            0 => (a.to_vec(), Some("A".to_string())),
                            1 => (b.to_vec(), Some("B".to_string())),
                            _ => {
                                let g = r - 2;
                                let start: usize =
                                    self.params[..g].iter().map(|p| p.columns.len()).sum();
                                let end = start + self.params[g].columns.len();
                                let mut x = a.to_vec();
                                x[start..end].copy_from_slice(&b[start..end]);
                                (x, Some(format!("AB{}", g + 1)))
                            }
                        }
                    }
                };
                let mut out = Vec::with_capacity(dims);
                let mut d = 0;
                for p in &self.params {
                    if let Source::Random { dist, .. } = &p.source {
                        for _ in &p.columns {
                            out.push(Value::Num(dist.quantile(u[d])));
                            d += 1;
                        }
                    }
                }
                (out, matrix)
            }
        }
    }

    /// The nominal predictor damping of mode `i` for the base case.
    fn nominal_predictor_zeta(&self, i: usize) -> f64 {
        let c = &self.base_case;
        c.predictor_mode_damping
            .get(&i)
            .copied()
            .or(c.predictor_damping)
            .or(c.truth_mode_damping.get(&i).copied())
            .or(c.truth_damping)
            .unwrap_or(self.base.truth.zeta[i])
    }

    /// Case `index` (`index < n_cases`) with the base scenario's predictor.
    pub fn case(&self, index: u64) -> Result<CaseInstance> {
        self.case_with(index, None)
    }

    /// Case `index` with `predictor` (a study with `predictors`): the same truth whatever
    /// the predictor; [`PredictorKind::Perfect`] applies the truth's frequency and damping
    /// draws to the predictor as `perturb = "both"` does, the others leave it nominal (the
    /// runner gives [`PredictorKind::Identified`] its identified model).
    pub fn predictor_case(&self, index: u64, predictor: PredictorKind) -> Result<CaseInstance> {
        self.case_with(index, Some(predictor))
    }

    /// The runs of case `index`: one per predictor of `predictors`, else the one case.
    pub fn case_runs(&self, index: u64) -> Result<Vec<CaseInstance>> {
        match self.predictors.is_empty() {
            true => Ok(vec![self.case(index)?]),
            false => self
                .predictors
                .iter()
                .map(|&p| self.predictor_case(index, p))
                .collect(),
        }
    }

    fn case_with(&self, index: u64, predictor: Option<PredictorKind>) -> Result<CaseInstance> {
        // Perfect knowledge: the truth's draws reach the predictor (as `perturb = "both"`).
        let model_of = |w: Which| match (predictor, w) {
            (Some(PredictorKind::Perfect), Which::Truth) => Which::Both,
            _ => w,
        };
        let (values, matrix) = self.values(index);
        let mut spec = self.base_case.clone();
        let n_modes = self.base.truth.n_modes();
        // A truth-only damping change leaves the predictor at its nominal damping (which
        // otherwise follows the truth's).
        for p in &self.params {
            if let Target::Damping { model, modes } = &p.target {
                if model_of(*model) != Which::Truth {
                    continue;
                }
                match modes {
                    None => {
                        if spec.predictor_damping.is_none() {
                            for i in 0..n_modes {
                                let z = self.nominal_predictor_zeta(i);
                                spec.predictor_mode_damping.entry(i).or_insert(z);
                            }
                        }
                    }
                    Some(ms) => {
                        for &i in ms {
                            let z = self.nominal_predictor_zeta(i);
                            spec.predictor_mode_damping.entry(i).or_insert(z);
                        }
                    }
                }
            }
        }
        let assumed_param = self
            .params
            .iter()
            .any(|p| p.target == Target::AssumedInertiaFactor);
        let mut group = Vec::new();
        let mut col = 0;
        for p in &self.params {
            let vals = &values[col..col + p.columns.len()];
            col += p.columns.len();
            // `per_mode`: value k belongs to column_modes[k]; otherwise one value for all modes.
            let value_of = |k: usize| -> f64 {
                match &vals[if vals.len() == 1 { 0 } else { k }] {
                    Value::Num(x) => *x,
                    _ => f64::NAN,
                }
            };
            // Sampled values are checked against the parameter's domain (sweep values were
            // checked when the file was read).
            let domain = p.target.domain();
            for v in vals {
                if let Value::Num(y) = v {
                    if !domain.check(*y) {
                        return Err(Error::input(
                            format!("{}: case {index}", self.path.display()),
                            format!("`{}` = {y} is out of range ({})", p.label, domain.words()),
                        ));
                    }
                }
            }
            match &p.target {
                Target::Frequency { model, modes } => {
                    let model = &model_of(*model);
                    for (k, &m) in modes.iter().enumerate() {
                        let f = value_of(k);
                        if matches!(model, Which::Truth | Which::Both) {
                            std::sync::Arc::make_mut(&mut spec.truth_frequency_factor).insert(m, f);
                        }
                        match model {
                            Which::Predictor => {
                                spec.predictor_frequency_factor.insert(m, f);
                            }
                            Which::Both => {
                                let base = self
                                    .base_case
                                    .predictor_frequency_factor
                                    .get(&m)
                                    .copied()
                                    .unwrap_or(1.0);
                                spec.predictor_frequency_factor.insert(m, base * f);
                            }
                            Which::Truth => {}
                        }
                    }
                }
                Target::Damping { model, modes } => match (model_of(*model), modes) {
                    (model, None) => {
                        let z = value_of(0);
                        if matches!(model, Which::Truth | Which::Both) {
                            spec.truth_damping = Some(z);
                            spec.truth_mode_damping.clear();
                        }
                        if matches!(model, Which::Predictor | Which::Both) {
                            spec.predictor_damping = Some(z);
                            spec.predictor_mode_damping.clear();
                        }
                    }
                    (model, Some(ms)) => {
                        for (k, &m) in ms.iter().enumerate() {
                            let z = value_of(k);
                            if matches!(model, Which::Truth | Which::Both) {
                                spec.truth_mode_damping.insert(m, z);
                            }
                            if matches!(model, Which::Predictor | Which::Both) {
                                spec.predictor_mode_damping.insert(m, z);
                            }
                        }
                    }
                },
                Target::LagRate => spec.lag_rate = Some(value_of(0)),
                Target::InertiaFactor => {
                    spec.inertia_factor = value_of(0);
                    if !self.base_assumed_set && !assumed_param {
                        spec.assumed_inertia_factor = value_of(0);
                    }
                }
                Target::AssumedInertiaFactor => spec.assumed_inertia_factor = value_of(0),
                Target::FeedbackRateHz => spec.feedback_rate_hz = value_of(0),
                Target::PredictorModes => {
                    if let Value::Modes(_, ms) = &vals[0] {
                        spec.predictor_modes = ms.clone();
                    }
                }
                Target::Compensation => {
                    if let Value::Comp(c) = &vals[0] {
                        spec.compensation = *c;
                    }
                }
                Target::WheelSpeedRpm { which } if self.wheel_speeds_batched() => {
                    spec.wheel_speed_rpm.push((*which, value_of(0)));
                }
                Target::AcsBandwidthHz
                | Target::DisturbanceDelayS { .. }
                | Target::WheelSpeedRpm { .. } => {
                    group.push(value_of(0).to_bits());
                }
            }
        }
        Ok(CaseInstance {
            index,
            group,
            spec,
            values,
            matrix,
            predictor,
        })
    }

    /// The base scenario with the study-level values of `group` applied (ACS bandwidth,
    /// disturbance delays), for a separate [`Study`] build.
    pub fn group_scenario(&self, group: &[u64]) -> Scenario {
        let mut sc = self.scenario.clone();
        let mut g = group.iter();
        for p in &self.params {
            match p.target {
                Target::AcsBandwidthHz => {
                    sc.acs.bandwidth_hz = f64::from_bits(*g.next().expect("group value"));
                }
                Target::DisturbanceDelayS { which } => {
                    let by = f64::from_bits(*g.next().expect("group value"));
                    for (i, d) in sc.disturbances.iter_mut().enumerate() {
                        if which.is_none() || which == Some(i) {
                            d.profile = crate::disturbance::DisturbanceSpec::Delay {
                                by_s: by,
                                of: Box::new(d.profile.clone()),
                            };
                        }
                    }
                }
                Target::WheelSpeedRpm { which } if !self.wheel_speeds_batched() => {
                    let rpm = f64::from_bits(*g.next().expect("group value"));
                    for (i, w) in sc.wheels.iter_mut().enumerate() {
                        if which.is_none() || which == Some(i) {
                            w.speed = crate::disturbance::SpeedSpec::Constant { rpm };
                        }
                    }
                }
                _ => {}
            }
        }
        sc
    }

    /// Whether any parameter is study-level (cases then run in several [`Study`] builds).
    pub fn has_groups(&self) -> bool {
        self.params.iter().any(|p| {
            p.target.is_study_level()
                && !(matches!(p.target, Target::WheelSpeedRpm { .. })
                    && self.wheel_speeds_batched())
        })
    }

    /// The ECSS indices each case reports (the base scenario's `metrics`, or the study
    /// file's): the windowed metrics only (the RMS-vs-window curve is not a per-case value).
    pub fn ecss_request(&self) -> crate::ecss::Request {
        // Checked when the scenario was validated.
        self.scenario
            .ecss_request(&self.scenario_path)
            .unwrap_or_default()
    }

    /// Whether `wheel_speed_rpm` is a per-case value (its loads generated in the batch,
    /// [`CaseSpec::wheel_speed_rpm`]) rather than study-level: unless a case can be an MMC
    /// one, whose predictor runs on the study's shared disturbances.
    pub fn wheel_speeds_batched(&self) -> bool {
        self.base_case.compensation != Compensation::Mmc
            && !self
                .params
                .iter()
                .any(|p| matches!(p.target, Target::Compensation))
    }

    /// Sweep axes: `(label, values as text)`.
    pub fn sweep_axes(&self) -> Vec<(String, Vec<String>)> {
        self.params
            .iter()
            .filter_map(|p| match &p.source {
                Source::Sweep(v) => Some((p.label.clone(), v.iter().map(|x| x.text()).collect())),
                _ => None,
            })
            .collect()
    }

    /// Column index ranges of each parameter.
    pub fn param_columns(&self) -> Vec<(String, std::ops::Range<usize>)> {
        let mut out = Vec::new();
        let mut c = 0;
        for p in &self.params {
            out.push((p.label.clone(), c..c + p.columns.len()));
            c += p.columns.len();
        }
        out
    }
}

/// Builds a [`Study`] for a group of study-level values.
pub fn build_group_study(plan: &Plan, group: &[u64]) -> Result<Study> {
    let sc = plan.group_scenario(group);
    let (study, _) = match plan.predictors.is_empty() {
        true => from_scenario(&sc, &plan.scenario_path)?,
        false => from_scenario_deferred(&sc, &plan.scenario_path)?,
    };
    Ok(study)
}
