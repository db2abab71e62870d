//! The long calls: open-loop simulation, jitter, scenarios, studies; and the GPU listing.

use std::path::{Path, PathBuf};

use mmcsim::backend::select::{select_backend, BackendKind};
use mmcsim::backend::{Backend, Precision};
use mmcsim::discretize::Hold;
use mmcsim::io::inputs_csv::InputTable;
use mmcsim::jitter::JitterMeter;
use mmcsim::mmc::pipeline::{
    from_scenario, jitter_json, jitter_table, predictor_backend_for, run_cases, CaseOutcome,
    HistoryCollector, HistorySink, StageBackends,
};
use mmcsim::progress::Progress;
use mmcsim::scenario::Scenario;
use mmcsim::simulate::{OpenLoop, PerCaseModes};
use mmcsim::study::runner::read_csv;
use mmcsim::study::{run_study, Plan, RunOptions};
use mmcsim::Error;
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{real, real_nd, to_numpy, Real};
use crate::errors::{arg_error, to_py};
use crate::model::Model;
use crate::watch::{reporter, Stop, Watch};

/// A lowercase option value (`"cpu"`, `"f64"`) as the enum the CLI's option parses to.
fn option<T: serde::de::DeserializeOwned>(arg: &str, value: &str, allowed: &str) -> PyResult<T> {
    serde_json::from_value(serde_json::Value::String(value.to_string()))
        .map_err(|_| arg_error(arg, format!("`{value}` is not one of {allowed}")))
}

/// The backend of `backend`/`precision`/`threads`, as `--backend`/`--precision`/`--threads`.
fn open_backend(
    backend: &str,
    precision: &str,
    threads: Option<usize>,
) -> PyResult<Box<dyn Backend>> {
    let kind: BackendKind = option("backend", backend, "cpu, reference, gpu, auto")?;
    let precision: Precision = option("precision", precision, "f32, f64")?;
    select_backend(kind, precision, threads)
        .map(|(b, _)| b)
        .map_err(to_py)
}

/// Per-case `omega`/`zeta` (`[modes]` or `[cases, modes]`): the values `[cases][modes]` and
/// the number of cases they fix (None: any).
fn per_case(
    py: Python<'_>,
    arg: &str,
    obj: Option<&Bound<'_, PyAny>>,
    model_values: &[f64],
) -> PyResult<(Option<usize>, Option<Real>)> {
    let Some(obj) = obj else { return Ok((None, None)) };
    let n = model_values.len();
    let r = real_nd(py, arg, obj, &[1, 2], "an array [modes] or [cases, modes]")?;
    if r.shape[r.shape.len() - 1] != n {
        return Err(arg_error(
            arg,
            format!("has shape {:?}, the model has {n} modes", r.shape),
        ));
    }
    let cases = (r.shape.len() == 2).then(|| r.shape[0]);
    Ok((cases, Some(r)))
}

/// `values [modes]` or `[cases, modes]` (or the model's) repeated to `[cases][modes]`.
fn expand(r: Option<Real>, model_values: &[f64], cases: usize) -> Vec<f64> {
    match r {
        Some(r) if r.shape.len() == 2 => r.values,
        Some(r) => r.values.repeat(cases),
        None => model_values.repeat(cases),
    }
}

/// Open-loop simulation (the Python `simulate`): returns `(t_out, y)`.
#[pyfunction]
#[pyo3(signature = (model, t, u, dt, backend = "cpu", precision = "f64", hold = "foh", omega = None, zeta = None, threads = None, progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    model: &Model,
    t: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
    dt: f64,
    backend: &str,
    precision: &str,
    hold: &str,
    omega: Option<&Bound<'py, PyAny>>,
    zeta: Option<&Bound<'py, PyAny>>,
    threads: Option<usize>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<f64>>)> {
    let m = &model.inner;
    let hold = match hold {
        "foh" => Hold::FirstOrder,
        "zoh" => Hold::Zero,
        other => return Err(arg_error("hold", format!("`{other}` is not one of foh, zoh"))),
    };
    let t = real_nd(py, "t", t, &[1], "a 1-D array of sample times [samples]")?.values;
    let u = real_nd(py, "u", u, &[2, 3], "an array [samples, inputs] or [cases, samples, inputs]")?;
    let (samples, n_in) = (u.shape[u.shape.len() - 2], u.shape[u.shape.len() - 1]);
    if samples != t.len() || n_in != m.inputs.len() {
        return Err(arg_error(
            "u",
            format!(
                "has shape {:?}; expected [.., {}, {}] ({} samples of t, {} inputs of model `{}`)",
                u.shape,
                t.len(),
                m.inputs.len(),
                t.len(),
                m.inputs.len(),
                m.name
            ),
        ));
    }
    let u_cases = (u.shape.len() == 3).then(|| u.shape[0]);
    let (w_cases, w) = per_case(py, "omega", omega, &m.omega)?;
    let (z_cases, z) = per_case(py, "zeta", zeta, &m.zeta)?;
    let fixed: Vec<usize> = [u_cases, w_cases, z_cases].into_iter().flatten().collect();
    let cases = fixed.first().copied().unwrap_or(1);
    if fixed.iter().any(|&c| c != cases) {
        return Err(arg_error(
            "u/omega/zeta",
            format!(
                "disagree on the number of cases (u: {u_cases:?}, omega: {w_cases:?}, zeta: {z_cases:?})"
            ),
        ));
    }
    let batched = !fixed.is_empty();
    let modes: Option<PerCaseModes> = (w.is_some() || z.is_some())
        .then(|| (expand(w, &m.omega, cases), expand(z, &m.zeta, cases)));
    // One table per case: `[case][sample][input]` read column by column.
    let per_case_u = samples * n_in;
    let tables = (0..cases)
        .map(|c| {
            let base = if u_cases.is_some() { c * per_case_u } else { 0 };
            let columns = (0..n_in)
                .map(|k| {
                    let col = (0..samples).map(|s| u.values[base + s * n_in + k]).collect();
                    (k, col)
                })
                .collect();
            InputTable::from_columns(t.clone(), columns, "simulate")
        })
        .collect::<mmcsim::Result<Vec<_>>>()
        .map_err(to_py)?;
    let run = OpenLoop::new(m, tables, dt, hold, modes, ("model", "dt")).map_err(to_py)?;
    let p = m.outputs.len();
    let rows = run.steps + 1;
    let stop = Stop::default();
    let y = py
        .detach(|| -> mmcsim::Result<Vec<f64>> {
            let backend = match open_backend(backend, precision, threads) {
                Ok(b) => b,
                Err(e) => return Err(Error::input("backend", e.to_string())),
            };
            let mut batch = backend.create_batch(&run.spec)?;
            let watch = Watch::new(progress, run.steps as u64, "steps", stop.clone());
            let mut y = vec![0.0; cases * rows * p];
            run.run(batch.as_mut(), &watch, &mut |step0, k, _u, out| {
                for c in 0..cases {
                    let src = &out[c * k * p..(c + 1) * k * p];
                    let at = c * rows * p + (step0 + 1) * p;
                    y[at..at + k * p].copy_from_slice(src);
                }
                Ok(())
            })?;
            Ok(y)
        })
        .map_err(|e| stop.error(e))?;
    let t_out: Vec<f64> = (0..rows).map(|k| run.time(k)).collect();
    let shape: Vec<usize> = if batched {
        vec![cases, rows, p]
    } else {
        vec![rows, p]
    };
    Ok((to_numpy(py, t_out, &[rows])?, to_numpy(py, y, &shape)?))
}

/// Sliding-window jitter of `signal [..., samples]` (the Python `jitter`).
#[pyfunction]
#[pyo3(signature = (signal, dt, windows))]
pub fn jitter<'py>(
    py: Python<'py>,
    signal: &Bound<'py, PyAny>,
    dt: f64,
    windows: Vec<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = real(py, "signal", signal)?;
    let Some((&n, lead)) = s.shape.split_last() else {
        return Err(arg_error("signal", "expected an array [..., samples], got a scalar"));
    };
    mmcsim::simulate::check_dt(dt, "dt").map_err(to_py)?;
    // The meter's own error names the window; as an argument error it names `windows`.
    JitterMeter::new(dt, &windows).map_err(|e| arg_error("windows", e.to_string()))?;
    let rows = if n == 0 { 0 } else { s.values.len() / n };
    let nw = windows.len();
    let results = py.detach(|| {
        let mut pp = Vec::with_capacity(rows * nw);
        let mut rms = Vec::with_capacity(rows * nw);
        let mut ppb = Vec::with_capacity(rows * nw * 2);
        let mut rmsb = Vec::with_capacity(rows * nw * 2);
        let mut clamped = Vec::with_capacity(rows * nw);
        for r in 0..rows {
            let mut meter = JitterMeter::new(dt, &windows).expect("checked");
            meter.push_slice(&s.values[r * n..(r + 1) * n]);
            for w in meter.finish() {
                pp.push(w.peak_to_peak);
                rms.push(w.rms);
                let b = w.peak_to_peak_bounds.unwrap_or([w.peak_to_peak; 2]);
                ppb.extend(b);
                let b = w.rms_bounds.unwrap_or([w.rms; 2]);
                rmsb.extend(b);
                clamped.push(w.clamped);
            }
        }
        (pp, rms, ppb, rmsb, clamped)
    });
    let (pp, rms, ppb, rmsb, clamped) = results;
    let mut shape = lead.to_vec();
    shape.push(nw);
    let mut bshape = shape.clone();
    bshape.push(2);
    let d = PyDict::new(py);
    d.set_item("window_s", to_numpy(py, windows.clone(), &[nw])?)?;
    d.set_item("peak_to_peak", to_numpy(py, pp, &shape)?)?;
    d.set_item("rms", to_numpy(py, rms, &shape)?)?;
    d.set_item("peak_to_peak_bounds", to_numpy(py, ppb, &bshape)?)?;
    d.set_item("rms_bounds", to_numpy(py, rmsb, &bshape)?)?;
    let np = py.import("numpy")?;
    let c = np
        .call_method1("array", (clamped,))?
        .call_method1("reshape", (shape.clone(),))?;
    d.set_item("clamped", c)?;
    Ok(d)
}

/// A scenario or study given as a path or as a dictionary (JSON-able, converted to TOML and
/// named `<dict>` in errors, its relative paths resolved against `base_dir`). Returns the TOML
/// text (None for a path: the library reads the file) and the path it is known by.
fn source(
    py: Python<'_>,
    arg: &str,
    obj: &Bound<'_, PyAny>,
    base_dir: Option<PathBuf>,
) -> PyResult<(Option<String>, PathBuf)> {
    if obj.is_instance_of::<PyDict>() {
        let json: String = py
            .import("json")?
            .call_method1("dumps", (obj,))
            .map_err(|e| arg_error(arg, format!("cannot be written as JSON: {e}")))?
            .extract()?;
        let value: toml::Value = serde_json::from_str(&json)
            .map_err(|e| arg_error(arg, format!("cannot be written as TOML: {e}")))?;
        let text = toml::to_string(&value)
            .map_err(|e| arg_error(arg, format!("cannot be written as TOML: {e}")))?;
        let path = base_dir.unwrap_or_default().join("<dict>");
        return Ok((Some(text), path));
    }
    let path: PathBuf = obj
        .extract()
        .map_err(|_| arg_error(arg, "expected a path (str or os.PathLike) or a dict"))?;
    Ok((None, path))
}

/// The backends of the pipeline's stages, opened (the truth's, and an f64 one for the
/// predictors beside an f32 truth).
fn open_stages(
    backend: &str,
    precision: &str,
    threads: Option<usize>,
) -> PyResult<(Box<dyn Backend>, Option<Box<dyn Backend>>)> {
    let truth = open_backend(backend, precision, threads)?;
    let predictor = predictor_backend_for(truth.as_ref(), threads);
    Ok((truth, predictor))
}

/// One scenario case (the Python `run_scenario`): `(jitter_json_text, table, histories)`.
#[pyfunction]
#[pyo3(signature = (scenario, history_every = 10, backend = "cpu", precision = "f64", threads = None, progress = None, base_dir = None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn run_scenario<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    history_every: usize,
    backend: &str,
    precision: &str,
    threads: Option<usize>,
    progress: Option<Py<PyAny>>,
    base_dir: Option<PathBuf>,
) -> PyResult<(String, String, Bound<'py, PyDict>)> {
    if history_every == 0 {
        return Err(arg_error("history_every", "must be at least 1"));
    }
    let (text, path) = source(py, "scenario", scenario, base_dir)?;
    let (truth, predictor) = open_stages(backend, precision, threads)?;
    let stop = Stop::default();
    let (json, table, histories) = py
        .detach(|| -> mmcsim::Result<_> {
            let sc = match &text {
                Some(t) => Scenario::parse(t, &path)?,
                None => Scenario::read(&path)?,
            };
            let (study, case) = from_scenario(&sc, &path)?;
            let cases = run_cases(&case);
            let watch = Watch::new(progress, study.steps as u64, "steps", stop.clone());
            let mut collector = HistoryCollector::new(history_every);
            let stages = StageBackends::new(truth.as_ref(), predictor.as_deref());
            let jitter = study.run_streaming(
                stages,
                &cases,
                Some((history_every, &mut collector as &mut dyn HistorySink)),
                &mut |done| {
                    watch.set(done as u64);
                    watch.check()
                },
            )?;
            let outcomes: Vec<CaseOutcome> = jitter
                .into_iter()
                .map(|jitter| CaseOutcome {
                    jitter,
                    history: None,
                })
                .collect();
            let json = jitter_json(
                &path.display().to_string(),
                &study,
                &truth.info(),
                &outcomes,
            );
            let table = jitter_table(&study.name, &study.rows.axis_names, &outcomes);
            Ok((json.to_string(), table, collector.cases))
        })
        .map_err(|e| stop.error(e))?;
    let h = PyDict::new(py);
    let labels = ["uncompensated", "compensated"];
    for (label, case) in labels.iter().zip(histories) {
        let d = PyDict::new(py);
        let rows = case.t.len();
        d.set_item("t", to_numpy(py, case.t, &[rows])?)?;
        let units = PyDict::new(py);
        for (name, unit, v) in case.channels {
            units.set_item(&name, unit)?;
            d.set_item(&name, to_numpy(py, v, &[rows])?)?;
        }
        d.set_item("units", units)?;
        h.set_item(*label, d)?;
    }
    Ok((json, table, h))
}

/// A study (the Python `study`): runs it into `out` and returns `cases.csv` as
/// `(header, rows)` of text, read back as the command line writes it.
#[pyfunction]
#[pyo3(signature = (study, out, backend = "cpu", precision = "f64", threads = None, shard = None, resume = false, batch = None, memory_gb = None, require = Vec::new(), progress = None, base_dir = None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn study_table(
    py: Python<'_>,
    study: &Bound<'_, PyAny>,
    out: PathBuf,
    backend: &str,
    precision: &str,
    threads: Option<usize>,
    shard: Option<String>,
    resume: bool,
    batch: Option<usize>,
    memory_gb: Option<f64>,
    require: Vec<String>,
    progress: Option<Py<PyAny>>,
    base_dir: Option<PathBuf>,
) -> PyResult<(Vec<String>, Vec<Vec<String>>)> {
    let (text, path) = source(py, "study", study, base_dir)?;
    let mut opts = RunOptions::from_args(
        &out,
        shard.as_deref(),
        resume,
        batch,
        memory_gb,
        &require,
    )
    .map_err(to_py)?;
    let stop = Stop::default();
    opts.progress = reporter(progress, &stop);
    let plan = py
        .detach(|| match &text {
            Some(t) => Plan::parse(t, &path),
            None => Plan::load(&path),
        })
        .map_err(to_py)?;
    opts.check_requirements(&plan).map_err(to_py)?;
    let (truth, predictor) = open_stages(backend, precision, threads)?;
    py.detach(|| -> mmcsim::Result<_> {
        let stages = StageBackends::new(truth.as_ref(), predictor.as_deref());
        run_study(&plan, stages, &opts)?;
        read_csv(&Path::new(&out).join("cases.csv"))
    })
    .map_err(|e| stop.error(e))
}

/// The GPU adapters, as `mmcsim gpu info` prints them.
#[pyfunction]
pub fn gpu_info(py: Python<'_>) -> PyResult<String> {
    py.detach(mmcsim::backend::gpu::gpu_info_text)
        .map_err(to_py)
}
