//! Building a [`Study`] and its scenario case from a scenario file, in named steps: the
//! model, the rows, the mirror inertias, the gimbal and locked modes, the record, the
//! disturbances, the ACS and the case.

use std::collections::BTreeMap;
use std::path::Path;

use crate::acs::AcsDesign;
use crate::error::{Error, Result};
use crate::io::model_files::LoadedModel;
use crate::model::ModalModel;
use crate::scenario::{Compensation, Scenario};

use super::rows::{Needs, Rows};
use super::{predictor_modes, CaseOutcome, CaseSpec, Study, StudyWheel};
use crate::jitter::WindowJitter;

/// Streaming chunk without an ACS, s: long enough to amortise the per-chunk work, short
/// enough to keep the chunk buffers small.
const CHUNK_WITHOUT_ACS_S: f64 = 0.1;

/// Builds the study and the scenario's own case from a scenario file. With
/// `[mmc] predictor = "identified"` the identification experiment runs on the scenario's own
/// truth and the case carries the identified predictor.
pub fn from_scenario(sc: &Scenario, path: &Path) -> Result<(Study, CaseSpec)> {
    let (study, mut case) = from_scenario_deferred(sc, path)?;
    if study.identification.is_some() {
        // The experiment on the scenario's own truth, on the fast CPU backend in f64.
        let backend = crate::backend::CpuBackend::new(crate::backend::Precision::F64, None);
        let (model, _) = study.identified_predictor(&case, &backend)?;
        case.identified = Some(std::sync::Arc::new(model));
    }
    Ok((study, case))
}

/// [`from_scenario`] without running the identification experiment: the study keeps its
/// identification plan and the case its finite-element predictor (`identified` is `None`).
/// For studies that run the experiment on each case's own truth
/// (`[study.monte_carlo] predictors`), where the scenario's nominal truth is never used.
pub fn from_scenario_deferred(sc: &Scenario, path: &Path) -> Result<(Study, CaseSpec)> {
    let place = path.display().to_string();
    let loaded = crate::io::model_files::load_model(&sc.model_path(path))?;
    let needs = Needs {
        acs: sc.acs.enabled,
        compensation: sc.mmc.compensation,
    };
    let truth = &loaded.model;
    let rows = Rows::resolve(truth, &sc.bindings, needs, &place)?;
    let compensated = needs.compensation != Compensation::None;
    // Needed by a compensated scenario; otherwise taken where the model has them (the
    // export and the histories describe them), else left empty.
    let optional = |r: Result<Vec<f64>>| {
        if compensated {
            r
        } else {
            Ok(r.unwrap_or_default())
        }
    };
    let mirror_inertia = optional(mirror_inertias(&loaded, sc, &place))?;
    let gimbal_mode = if compensated || rows.gimbal_angle.len() == rows.n_axes() {
        match gimbal_modes(truth, &rows, sc, &place) {
            Ok(g) => g,
            Err(e) if compensated => return Err(e),
            Err(_) => Vec::new(),
        }
    } else {
        Vec::new()
    };
    let locked = locked_modes(&loaded, &rows, &gimbal_mode);
    let settle_steps = ((sc.settle / sc.dt) * (1.0 + 1e-12)).floor() as usize;
    let steps = ((sc.duration / sc.dt) * (1.0 + 1e-12)).floor() as usize + settle_steps;
    let sampled = sampled_disturbances(truth, sc, path, steps, &place)?;
    let (acs, control_steps) = if sc.acs.enabled {
        let acs = acs_design(truth, sc, &place)?;
        (Some(acs), sc.acs.steps_per_sample(sc.dt, &place)?)
    } else {
        (
            None,
            ((CHUNK_WITHOUT_ACS_S / sc.dt).round() as usize).max(1),
        )
    };
    let disturbance_rows: Vec<usize> = sampled.all.iter().map(|(r, _)| *r).collect();
    let identification =
        super::identified::plan(sc, path, truth, &rows, &disturbance_rows, &place)?;
    let case = scenario_case(truth, sc, &place)?;
    let name = if sc.name.is_empty() {
        place.clone()
    } else {
        sc.name.clone()
    };
    let study = Study {
        name,
        truth: loaded.model,
        dt: sc.dt,
        steps,
        settle_steps,
        windows: sc.windows.clone(),
        disturbances: sampled.all,
        wheel_free_disturbances: sampled.wheel_free,
        wheels: sampled.wheels,
        acs,
        control_steps,
        rows,
        mirror_inertia,
        gimbal_mode,
        locked,
        identification,
    };
    Ok((study, case))
}

/// Baseline mirror inertias from the model metadata, kg m^2 per axis.
fn mirror_inertias(loaded: &LoadedModel, sc: &Scenario, place: &str) -> Result<Vec<f64>> {
    let field = || format!("{place}: bindings.mirror_inertia_keys");
    if sc.bindings.mirror_inertia_keys.len() != sc.bindings.los.len() {
        return Err(Error::input(
            field(),
            format!(
                "has {} keys for {} line-of-sight axes",
                sc.bindings.mirror_inertia_keys.len(),
                sc.bindings.los.len()
            ),
        ));
    }
    sc.bindings
        .mirror_inertia_keys
        .iter()
        .map(|key| {
            let v = loaded
                .metadata
                .get(key)
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                .ok_or_else(|| {
                    Error::input(
                        field(),
                        format!("the model's metadata has no number `{key}` (the baseline mirror inertia, kg m^2)"),
                    )
                })?;
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::input(field(), format!("`{key}` = {v} must be > 0")));
            }
            Ok(v)
        })
        .collect()
}

/// The gimbal mode of each axis: the omega = 0 mode that turns its gimbal angle most.
fn gimbal_modes(truth: &ModalModel, rows: &Rows, sc: &Scenario, place: &str) -> Result<Vec<usize>> {
    (0..rows.n_axes())
        .map(|a| {
            let r = rows.gimbal_angle[a];
            (0..truth.n_modes())
                .filter(|&i| truth.omega[i] == 0.0 && truth.phi_out[(r, i)] != 0.0)
                .max_by(|&x, &y| {
                    truth.phi_out[(r, x)]
                        .abs()
                        .total_cmp(&truth.phi_out[(r, y)].abs())
                })
                .ok_or_else(|| {
                    Error::input(
                        format!("{place}: bindings.gimbal_angle"),
                        format!(
                            "no omega = 0 mode moves `{}`: the model has no gimbal mode for it",
                            sc.bindings.gimbal_angle[a]
                        ),
                    )
                })
        })
        .collect()
}

/// The modes locked in the predictor: gimbal modes, i.e. omega = 0 modes that do not move the
/// spacecraft (zero at every gyro) nor anything the pipeline reads, the metadata's
/// `gimbal_modes` list (1-based) where the model gives one, and each axis's gimbal mode.
fn locked_modes(loaded: &LoadedModel, rows: &Rows, gimbal_mode: &[usize]) -> Vec<usize> {
    let truth = &loaded.model;
    let gyro: &[usize] = rows.gyro.as_ref().map_or(&[], |g| g.as_slice());
    let mut locked: Vec<usize> = (0..truth.n_modes())
        .filter(|&i| truth.omega[i] == 0.0 && gyro.iter().all(|&g| truth.phi_out[(g, i)] == 0.0))
        .filter(|&i| {
            // keep rigid translations (zero at rotational gyros too) only if they move nothing we use
            gimbal_mode.contains(&i) || rows.base.iter().all(|&b| truth.phi_out[(b, i)] == 0.0)
        })
        .collect();
    if let Some(list) = loaded
        .metadata
        .get("gimbal_modes")
        .and_then(|v| v.as_array())
    {
        for i in list.iter().filter_map(|v| v.as_integer()) {
            if i >= 1 && (i as usize) <= truth.n_modes() && !locked.contains(&(i as usize - 1)) {
                locked.push(i as usize - 1);
            }
        }
    }
    for g in gimbal_mode {
        if !locked.contains(g) {
            locked.push(*g);
        }
    }
    locked.sort_unstable();
    locked
}

/// A scenario's sampled disturbances and its wheels.
struct Sampled {
    /// Every disturbance, summed per input row, `[steps + 1]` each.
    all: Vec<(usize, Vec<f64>)>,
    /// The same without the wheels (empty without wheels).
    wheel_free: Vec<(usize, Vec<f64>)>,
    /// The wheels and their row bindings.
    wheels: Vec<StudyWheel>,
}

/// Step-averaged samples of every disturbance, summed per input row, `[steps + 1]` each.
fn sampled_disturbances(
    truth: &ModalModel,
    sc: &Scenario,
    path: &Path,
    steps: usize,
    place: &str,
) -> Result<Sampled> {
    let mut disturbances: Vec<(usize, Vec<f64>)> = Vec::new();
    let base_dir = path.parent().unwrap_or(Path::new("."));
    for (i, d) in sc.disturbances.iter().enumerate() {
        let field = format!("{place}: disturbances[{i}]");
        let row = truth.input_index(&d.input).ok_or_else(|| {
            Error::input(
                format!("{field}.input"),
                format!(
                    "`{}` is not an input DOF of model `{}`",
                    d.input, truth.name
                ),
            )
        })?;
        let dist = d.profile.build(base_dir, &format!("{field}.profile"))?;
        add_samples(&mut disturbances, row, dist.as_ref(), sc.dt, steps);
    }
    // A copy before the wheels: the base of cases with their own wheel speeds.
    let wheel_free = if sc.wheels.is_empty() {
        Vec::new()
    } else {
        disturbances.clone()
    };
    let mut wheels = Vec::with_capacity(sc.wheels.len());
    for (i, w) in sc.wheels.iter().enumerate() {
        let field = format!("{place}: wheels[{i}]");
        let built = std::sync::Arc::new(w.build(base_dir, i, &field)?);
        let mut bindings = Vec::new();
        for (dof, weights, load) in wheel_loads(truth, w, &built, &field)? {
            add_samples(&mut disturbances, dof, &load, sc.dt, steps);
            bindings.push((dof, weights));
        }
        wheels.push(StudyWheel {
            wheel: built,
            bindings,
        });
    }
    Ok(Sampled {
        all: disturbances,
        wheel_free,
        wheels,
    })
}

/// Adds the step-averaged samples of `dist` to the entry of input row `row`.
fn add_samples(
    out: &mut Vec<(usize, Vec<f64>)>,
    row: usize,
    dist: &dyn crate::disturbance::Disturbance,
    dt: f64,
    steps: usize,
) {
    let samples = crate::disturbance::sample_step_average(dist, dt, steps + 1);
    match out.iter_mut().find(|(r, _)| *r == row) {
        Some((_, s)) => s.iter_mut().zip(&samples).for_each(|(a, b)| *a += b),
        None => out.push((row, samples)),
    }
}

/// A wheel's loads at the input rows it is bound to (docs/wheels.md): one scalar
/// disturbance per DOF, with its row and weights. `field` names the wheel in errors.
fn wheel_loads(
    truth: &ModalModel,
    w: &crate::disturbance::WheelSpec,
    built: &std::sync::Arc<crate::disturbance::Wheel>,
    field: &str,
) -> Result<Vec<(usize, [f64; 6], crate::disturbance::WheelLoad)>> {
    w.bindings()
        .into_iter()
        .map(|(dof, weights)| {
            let row = truth.input_index(&dof).ok_or_else(|| {
                let which = if w.force_inputs.as_ref().is_some_and(|f| f.contains(&dof)) {
                    "force_inputs"
                } else {
                    "torque_inputs"
                };
                Error::input(
                    format!("{field}.{which}"),
                    format!("`{dof}` is not an input DOF of model `{}`", truth.name),
                )
            })?;
            let load = crate::disturbance::WheelLoad::new(built.clone(), weights, dof);
            Ok((row, weights, load))
        })
        .collect()
}

/// The ACS design on the model's rigid-body plant, refused if the closed loop with the
/// flexible modes is unstable (also what `mmcsim spectrum` closes its loop with).
pub fn acs_design(truth: &ModalModel, sc: &Scenario, place: &str) -> Result<AcsDesign> {
    let b = &sc.bindings;
    let plant = crate::acs::AcsPlant::from_model(
        truth,
        [&b.gyro[0], &b.gyro[1], &b.gyro[2]],
        [&b.wheel[0], &b.wheel[1], &b.wheel[2]],
        5.0,
        place,
    )?;
    let acs = AcsDesign::new(&sc.acs, Some(plant.inertia), place)?;
    acs.require_stable(&plant.flex, place)?;
    Ok(acs)
}

/// The scenario's own case from its `[mmc]` table.
fn scenario_case(truth: &ModalModel, sc: &Scenario, place: &str) -> Result<CaseSpec> {
    let m = &sc.mmc;
    let (pmodes, factors) = match m.compensation {
        Compensation::Mmc => predictor_modes(
            truth,
            &m.predictor_modes,
            &m.predictor_frequency_errors,
            place,
        )?,
        _ => (Vec::new(), BTreeMap::new()),
    };
    Ok(CaseSpec {
        compensation: m.compensation,
        predictor_modes: pmodes,
        predictor_frequency_factor: factors,
        predictor_damping: m.predictor_damping,
        truth_damping: m.truth_damping,
        lag_rate: if m.lag { Some(m.lag_rate) } else { None },
        inertia_factor: m.inertia_factor,
        assumed_inertia_factor: m.assumed_inertia_factor.unwrap_or(m.inertia_factor),
        feedback_rate_hz: m.feedback_rate_hz,
        truth_frequency_factor: Default::default(),
        truth_mode_damping: BTreeMap::new(),
        predictor_mode_damping: BTreeMap::new(),
        identified: None,
        wheel_speed_rpm: Vec::new(),
    })
}

/// The cases `mmcsim run` (and the Python module's `run_scenario`) runs for a scenario whose
/// own case is `case`: the uncompensated one, then `case` when it compensates.
pub fn run_cases(case: &CaseSpec) -> Vec<CaseSpec> {
    let mut cases = vec![CaseSpec::uncompensated()];
    if case.compensation != Compensation::None {
        cases.push(case.clone());
    }
    cases
}

/// The jitter table in the report's layout (arcsec).
pub fn jitter_table(name: &str, axes: &[String], outcomes: &[CaseOutcome]) -> String {
    let mut s = format!("{name}\nJITTER IN ARC SECONDS (sliding-window peak-to-peak)\n");
    for (i, axis) in axes.iter().enumerate() {
        let ws: Vec<f64> = outcomes[0].jitter[i].iter().map(|w| w.window_s).collect();
        s += &format!("{axis:<24}");
        for w in &ws {
            s += &format!("{:>11}", format!("{w} s"));
        }
        s += "\n";
        let row = |label: &str, j: &[WindowJitter]| {
            let mut r = format!("  {label:<22}");
            for w in j {
                r += &format!("{:>11.4}", w.peak_to_peak);
            }
            r + "\n"
        };
        s += &row("uncompensated", &outcomes[0].jitter[i]);
        if let Some(o) = outcomes.get(1) {
            s += &row("compensated", &o.jitter[i]);
        }
    }
    s
}

/// `jitter.json` of `mmcsim run` (and the Python module's `run_scenario`): the scenario, the
/// record, the backend and every axis's uncompensated and compensated jitter (arcsec).
pub fn jitter_json(
    scenario: &str,
    study: &Study,
    backend: &crate::backend::BackendInfo,
    outcomes: &[CaseOutcome],
) -> serde_json::Value {
    let axes = &study.rows.axis_names;
    serde_json::json!({
        "scenario": scenario,
        "name": study.name,
        "dt_s": study.dt,
        "duration_s": study.steps as f64 * study.dt,
        "backend": backend,
        "unit": "arcsec",
        "axes": axes.iter().enumerate().map(|(i, name)| {
            serde_json::json!({
                "output": name,
                "uncompensated": outcomes[0].jitter[i],
                "compensated": outcomes.get(1).map(|o| o.jitter[i].clone()),
            })
        }).collect::<Vec<_>>(),
    })
}
