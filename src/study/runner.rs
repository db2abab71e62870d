//! Running a study: cases in memory-sized batches, each batch's rows written atomically as a
//! chunk file, resumable, shardable; the chunks assembled into `cases.csv` at the end.
//!
//! Output directory:
//!
//! * `study.json`: the definition hash, the shard, the backend, the CSV header and what the
//!   summary needs (so `merge` works without the study file);
//! * `chunks/cases-<first>-<last>.csv`: finished cases, each file complete or absent
//!   (written under a temporary name and renamed);
//! * `cases.csv`, `summary.json`, `summary.txt`, `*.svg`: written when every case of the
//!   shard is done.
//!
//! An interrupted run (Ctrl-C, a killed job) leaves finished chunks and at most a
//! `*.partial` temporary, which `--resume` deletes before computing the missing cases.

use std::collections::{BTreeMap, HashMap};
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::mmc::pipeline::{CaseSpec, HistorySink, StageBackends, Study};
use crate::model::ModalModel;
use crate::scenario::Compensation;

use super::definition::{
    build_group_study, fmt_num, identification_noise_seed, CaseInstance, Kind, Plan, PredictorKind,
};
use super::sha256::Sha256;
use super::summary::{write_outputs, Requirement, SummarySpec, Table};

/// Format tag of `study.json`.
pub const FORMAT: &str = "mmcsim-study-1";

/// `--shard k/K`: the `k`-th (1-based) of `K` contiguous, near-equal blocks of cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `1..=of`.
    pub k: u64,
    /// Number of shards.
    pub of: u64,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { k: 1, of: 1 }
    }
}

impl Shard {
    /// Parses `k/K`.
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || {
            Error::input(
                "--shard",
                format!("`{s}` must be k/K with 1 <= k <= K (e.g. 3/10)"),
            )
        };
        let (a, b) = s.split_once('/').ok_or_else(bad)?;
        let k: u64 = a.trim().parse().map_err(|_| bad())?;
        let of: u64 = b.trim().parse().map_err(|_| bad())?;
        if of == 0 || k == 0 || k > of {
            return Err(bad());
        }
        Ok(Shard { k, of })
    }

    /// The cases of this shard among `n`: `[floor((k-1) n / K), floor(k n / K))`.
    pub fn range(&self, n: u64) -> Range<u64> {
        let at = |i: u64| ((i as u128 * n as u128) / self.of as u128) as u64;
        at(self.k - 1)..at(self.k)
    }
}

/// `study.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyMeta {
    /// [`FORMAT`].
    pub format: String,
    /// Study name.
    pub name: String,
    /// The study file as given.
    pub study_file: String,
    /// SHA-256 of the canonical definition (and the model's numbers).
    pub definition_sha256: String,
    /// Cases of the whole study.
    pub n_cases: u64,
    /// This directory's shard.
    pub shard: Shard,
    /// This shard's cases `[first, end)`.
    pub cases: [u64; 2],
    /// The backend that computed the cases (`cpu`, `gpu`).
    pub backend: String,
    /// Its precision.
    pub precision: String,
    /// What the summary needs (header, metrics, statistics settings).
    pub summary: SummarySpec,
    /// The canonical definition.
    pub definition: serde_json::Value,
}

impl StudyMeta {
    /// Reads `dir/study.json`.
    pub fn read(dir: &Path) -> Result<StudyMeta> {
        let p = dir.join("study.json");
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        let m: StudyMeta = serde_json::from_str(&text).map_err(|e| {
            Error::input(p.display().to_string(), format!("not a study record: {e}"))
        })?;
        if m.format != FORMAT {
            return Err(Error::input(
                p.display().to_string(),
                format!("format `{}`, expected `{FORMAT}`", m.format),
            ));
        }
        Ok(m)
    }
}

/// Options of a run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Shard.
    pub shard: Shard,
    /// Continue an interrupted run in `out`.
    pub resume: bool,
    /// Largest number of cases per batch (and chunk file); `None`: sized to memory.
    pub batch: Option<usize>,
    /// Memory the batches may use, bytes; `None`: half the available memory.
    pub memory_bytes: Option<u64>,
    /// Requirements whose probability the summary gives.
    pub requirements: Vec<Requirement>,
    /// Reports progress in cases (the default reports nothing; the CLI draws a bar on stderr).
    pub progress: crate::progress::Reporter,
}

impl RunOptions {
    /// Options from `mmcsim study`'s arguments (the Python module's `study` takes the same):
    /// the output directory, `k/K` shard, resume, the largest batch (>= 1), the memory in GiB
    /// (> 0) and the requirement texts. Progress reports nothing until set.
    pub fn from_args(
        out: &Path,
        shard: Option<&str>,
        resume: bool,
        batch: Option<usize>,
        memory_gb: Option<f64>,
        require: &[String],
    ) -> Result<RunOptions> {
        if batch == Some(0) {
            return Err(Error::input("--batch", "must be at least 1"));
        }
        let memory_bytes = match memory_gb {
            Some(g) if !(g.is_finite() && g > 0.0) => {
                return Err(Error::input("--memory-gb", format!("must be > 0, got {g}")))
            }
            Some(g) => Some((g * (1u64 << 30) as f64) as u64),
            None => None,
        };
        let shard = match shard {
            Some(s) => Shard::parse(s)?,
            None => Shard::default(),
        };
        Ok(RunOptions {
            out: out.to_path_buf(),
            shard,
            resume,
            batch,
            memory_bytes,
            requirements: Requirement::parse_all(require)?,
            progress: crate::progress::Reporter::none(),
        })
    }

    /// Checks that every requirement names columns `plan` has.
    pub fn check_requirements(&self, plan: &Plan) -> Result<()> {
        let spec = summary_spec(plan);
        for r in &self.requirements {
            r.columns(&spec)?;
        }
        Ok(())
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Cases of this shard.
    pub cases: Range<u64>,
    /// Cases computed by this call (the rest came from earlier chunks).
    pub computed: u64,
    /// Cases per batch used.
    pub batch: usize,
    /// Wall time of the computation, s.
    pub seconds: f64,
}

/// The `cases.csv` header of a plan.
pub fn header(plan: &Plan) -> Vec<String> {
    let mut h = vec!["case".to_string()];
    if !plan.predictors.is_empty() {
        h.push("predictor".into());
    }
    if plan.saltelli_k().is_some() {
        h.push("matrix".into());
    }
    h.extend(plan.columns());
    for axis in &plan.base.rows.axis_names {
        for w in &plan.base.windows {
            let w = fmt_num(*w);
            h.push(format!("{axis}_uncompensated_{w}s"));
            h.push(format!("{axis}_compensated_{w}s"));
            h.push(format!("{axis}_reduction_{w}s"));
        }
    }
    let req = plan.ecss_request();
    for axis in &plan.base.rows.axis_names {
        for m in &req.metrics {
            for w in &plan.base.windows {
                h.push(format!("{axis}_{}_{}s", m.name(), fmt_num(*w)));
            }
        }
    }
    h
}

/// Every run's LOS samples (arcsec, every step of the record) for the ECSS indices:
/// `[run][axis][sample]`, the record of `mmcsim run`'s indices.
struct LosSink {
    axes: usize,
    /// Samples of the record (see [`los_samples`]): each axis is reserved to exactly this,
    /// so the memory is what [`batch_size`] counted (growth by push could double it).
    samples: usize,
    los: Vec<Vec<Vec<f64>>>,
}

/// Rows of the recorded LOS history of one run: steps `settle_steps ..= steps`.
fn los_samples(study: &Study) -> usize {
    (study.steps + 1).saturating_sub(study.settle_steps)
}

/// Bytes one run's [`LosSink`] record takes (`f64` per axis per sample).
fn los_bytes(study: &Study) -> u64 {
    8 * los_samples(study) as u64 * study.n_axes() as u64
}

impl HistorySink for LosSink {
    fn begin(&mut self, channels: &[Vec<(String, String)>]) -> Result<()> {
        // The LOS channels come first in every run's channel list.
        debug_assert!(channels
            .iter()
            .all(|c| c.iter().take(self.axes).all(|(n, _)| n.starts_with("los_"))));
        self.los = (0..channels.len())
            .map(|_| {
                (0..self.axes)
                    .map(|_| Vec::with_capacity(self.samples))
                    .collect()
            })
            .collect();
        Ok(())
    }

    fn record(&mut self, _t: f64, values: &[Vec<f64>]) -> Result<()> {
        for (run, v) in self.los.iter_mut().zip(values) {
            for (a, x) in run.iter_mut().enumerate() {
                x.push(v[a]);
            }
        }
        Ok(())
    }
}

/// The ECSS indices of one run's LOS record, `[axis][metric][window]` flattened (arcsec),
/// from the same functions as `mmcsim run`'s (src/ecss.rs).
fn ecss_values(plan: &Plan, study: &Study, los: &[Vec<f64>]) -> Result<Vec<f64>> {
    let req = plan.ecss_request();
    let place = format!("{}: metrics", plan.path.display());
    let mut out = Vec::new();
    for x in los {
        for &m in &req.metrics {
            for &w in &study.windows {
                out.push(req.value(x, study.dt, w, m, &place)?);
            }
        }
    }
    Ok(out)
}

/// Half of `MemAvailable` (Linux), else 4 GiB.
fn default_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
        })
        .map(|kb| kb * 1024 / 2)
        .unwrap_or(4 << 30)
}

/// Default cap on cases per batch: enough to fill any backend (16,384 cases of a 655-mode
/// model fill an H100 many times over), small enough that a chunk file and a resume step stay
/// a reasonable amount of work.
pub const DEFAULT_BATCH_CAP: usize = 16_384;

/// The batch size for a plan: the user's, or as many cases as fit the memory (twins
/// included) up to [`DEFAULT_BATCH_CAP`]. A requested batch that does not fit is an input
/// error naming the largest that does.
pub fn batch_size(plan: &Plan, opts: &RunOptions) -> Result<usize> {
    // With ECSS metrics every run also keeps its LOS record (LosSink).
    let ecss = if plan.ecss_request().metrics.is_empty() {
        0
    } else {
        los_bytes(&plan.base)
    };
    // Each case may bring an uncompensated twin: two runs per case, one per predictor and
    // the twin with `predictors`.
    let runs = 1 + plan.predictors.len().max(1) as u64;
    let per = runs * (plan.base.bytes_per_case() + ecss).max(1) / 2;
    let mem = opts.memory_bytes.unwrap_or_else(default_memory);
    let fit = (mem / (2 * per)) as usize;
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    if fit == 0 {
        return Err(Error::input(
            "--memory-gb",
            format!(
                "one case needs {:.3} GiB (with its uncompensated twin), more than the {:.3} GiB the batches may use",
                gib(2 * per),
                gib(mem)
            ),
        ));
    }
    match opts.batch {
        Some(b) if b > fit => Err(Error::input(
            "--batch",
            format!(
                "{b} cases need {:.2} GiB, more than the {:.2} GiB the batches may use (--memory-gb, default half the available memory): at most {fit} cases fit",
                gib(2 * per * b as u64),
                gib(mem)
            ),
        )),
        Some(b) => Ok(b.max(1)),
        // Identification experiments dominate (a minute or more each): a batch of one per
        // worker thread runs them in parallel and keeps each chunk, so a resume loses little.
        None if plan.predictors.contains(&PredictorKind::Identified) => {
            Ok(fit.min(rayon::current_num_threads().max(1)))
        }
        None => Ok(fit.min(DEFAULT_BATCH_CAP)),
    }
}

/// The uncompensated twin of a case: its truth model, no compensation.
fn twin(c: &CaseSpec) -> CaseSpec {
    CaseSpec {
        compensation: Compensation::None,
        truth_frequency_factor: c.truth_frequency_factor.clone(),
        truth_damping: c.truth_damping,
        truth_mode_damping: c.truth_mode_damping.clone(),
        inertia_factor: c.inertia_factor,
        wheel_speed_rpm: c.wheel_speed_rpm.clone(),
        ..CaseSpec::uncompensated()
    }
}

/// Peak-to-peak jitter `[axis][window]`, arcsec.
type Jitter = Vec<Vec<f64>>;

/// Studies and uncompensated results shared across the batches of one process.
struct Cache {
    studies: HashMap<Vec<u64>, Study>,
    twins: HashMap<String, Jitter>,
    /// The twins' ECSS indices (empty lists unless asked).
    twin_ecss: HashMap<String, Vec<f64>>,
}

fn p2p(o: &[Vec<crate::jitter::WindowJitter>]) -> Jitter {
    o.iter()
        .map(|ws| ws.iter().map(|w| w.peak_to_peak).collect())
        .collect()
}

/// The cache key of an uncompensated run: the SHA-256 of its group and spec as `Debug`
/// prints them, streamed into the hash. (The printed spec itself was the key before: with a
/// per-mode frequency map it runs to 13 kB on the EOS model, kept twice a case while a batch
/// runs and up to 100,000 times in the cache.)
fn twin_key(group: &[u64], t: &CaseSpec) -> String {
    use std::fmt::Write;
    let mut h = Sha256::new();
    write!(h, "{group:?}|{t:?}").expect("hashing into memory cannot fail");
    h.hex()
}

/// The runs of one group: the uncompensated twins not yet cached (their cache keys, also
/// recorded per case in `twin_keys`), then the compensated cases (their indices).
fn group_specs(
    cases: &[CaseInstance],
    members: &[usize],
    group: &[u64],
    cached: &HashMap<String, Jitter>,
    twin_keys: &mut [String],
) -> (Vec<CaseSpec>, Vec<String>, Vec<usize>) {
    let mut specs: Vec<CaseSpec> = Vec::new();
    let mut new_twins: Vec<String> = Vec::new();
    for &i in members {
        let t = twin(&cases[i].spec);
        let key = twin_key(group, &t);
        if !cached.contains_key(&key) && !new_twins.contains(&key) {
            new_twins.push(key.clone());
            specs.push(t);
        }
        twin_keys[i] = key;
    }
    let mut comp_of: Vec<usize> = Vec::new();
    for &i in members {
        if cases[i].spec.compensation != Compensation::None {
            comp_of.push(i);
            specs.push(cases[i].spec.clone());
        }
    }
    (specs, new_twins, comp_of)
}

/// A case's `cases.csv` row: index, (matrix), parameter values, per axis and window the
/// uncompensated, compensated and reduction columns, then the ECSS indices `own`.
fn case_row(c: &CaseInstance, unc: &Jitter, cmp: &Jitter, own: &[f64]) -> Vec<String> {
    let mut row = vec![c.index.to_string()];
    if let Some(p) = c.predictor {
        row.push(p.name().to_string());
    }
    if let Some(m) = &c.matrix {
        row.push(m.clone());
    }
    row.extend(c.values.iter().map(|v| v.text()));
    for (ua, ca) in unc.iter().zip(cmp) {
        for (&u, &v) in ua.iter().zip(ca) {
            row.push(fmt_num(u));
            row.push(fmt_num(v));
            row.push(fmt_num(u / v));
        }
    }
    row.extend(own.iter().map(|v| fmt_num(*v)));
    row
}

/// Studies the cache keeps beyond those one batch needs at once.
const CACHED_STUDIES: usize = 8;

/// Builds (and caches) the [`Study`] of a group of study-level values, unless the group is
/// empty (the plan's base study) or cached; `index` is a case of the group, for errors.
fn ensure_group_study(plan: &Plan, cache: &mut Cache, group: &[u64], index: u64) -> Result<()> {
    ensure_group_studies(plan, cache, &[(group, index)])
}

/// [`ensure_group_study`] for every `(group, case)` of `needed` at once: when they are all
/// built, every one of them is in the cache (the identification experiments of a batch read
/// their groups' studies in parallel). Room is made by dropping cached studies that are not
/// needed, never one that is, so a batch of more groups than [`CACHED_STUDIES`] holds them all
/// until the next call.
fn ensure_group_studies(plan: &Plan, cache: &mut Cache, needed: &[(&[u64], u64)]) -> Result<()> {
    let missing = needed
        .iter()
        .filter(|(g, _)| !g.is_empty() && !cache.studies.contains_key(*g))
        .count();
    if cache.studies.len() + missing > CACHED_STUDIES {
        cache
            .studies
            .retain(|g, _| needed.iter().any(|(n, _)| *n == g.as_slice()));
    }
    for &(group, index) in needed {
        if group.is_empty() || cache.studies.contains_key(group) {
            continue;
        }
        let s = build_group_study(plan, group).map_err(|e| {
            Error::input(
                format!("{}: case {index}", plan.path.display()),
                format!("the study-level parameters give no valid study: {e}"),
            )
        })?;
        cache.studies.insert(group.to_vec(), s);
    }
    Ok(())
}

/// Gives every [`PredictorKind::Identified`] run of `cases` its predictor: the base
/// scenario's `[mmc.identification]` experiment on the run's own truth with the case's own
/// noise seed ([`identification_noise_seed`]), on the CPU backend in f64 (as `mmcsim run`),
/// the runs in parallel. A case whose identified predictor is refused (its own ACS loop
/// unstable, [`crate::mmc::pipeline::is_unstable_predictor`]) flies without MMC: its row's
/// compensated jitter is the uncompensated one (the summary counts them). `progress(k)` after the `k`-th finished experiment (on this thread:
/// reports need not be thread-safe); an error from it stops the experiments not yet started.
fn identify_runs(
    plan: &Plan,
    cases: &mut [CaseInstance],
    cache: &mut Cache,
    progress: &mut dyn FnMut(usize) -> Result<()>,
) -> Result<()> {
    use rayon::prelude::*;
    let jobs: Vec<usize> = (0..cases.len())
        .filter(|&i| cases[i].predictor == Some(PredictorKind::Identified))
        .collect();
    let needed: Vec<(&[u64], u64)> = jobs
        .iter()
        .map(|&i| (cases[i].group.as_slice(), cases[i].index))
        .collect();
    ensure_group_studies(plan, cache, &needed)?;
    let stop = std::sync::atomic::AtomicBool::new(false);
    let (cache, runs) = (&*cache, &*cases);
    let identify = |i: usize| -> Result<Option<ModalModel>> {
        crate::cancel::check()?;
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            // Never seen: the progress report's own error is returned first.
            return Err(Error::input("progress", "stopped"));
        }
        let c = &runs[i];
        let study = match c.group.is_empty() {
            true => &plan.base,
            false => &cache.studies[&c.group],
        };
        let seed = study.identification.as_ref().map_or(0, |p| p.seed);
        let backend = crate::backend::CpuBackend::new(crate::backend::Precision::F64, None);
        match study.identified_predictor_seeded(
            &c.spec,
            &backend,
            identification_noise_seed(seed, c.index),
        ) {
            Ok((model, _)) => Ok(Some(model)),
            // The mission could not fly this predictor: the case flies without MMC.
            Err(e) if crate::mmc::pipeline::is_unstable_predictor(&e) => {
                eprintln!(
                    "{}: case {}: {e}; this case's identified run flies without MMC (compensated = uncompensated)",
                    plan.path.display(),
                    c.index
                );
                Ok(None)
            }
            Err(e) => Err(case_error(plan, c.index, e)),
        }
    };
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let (models, reported) = std::thread::scope(|scope| {
        let worker = scope.spawn(move || {
            jobs.par_iter()
                .map_with(tx, |tx, &i| {
                    let r = identify(i);
                    let _ = tx.send(());
                    (i, r)
                })
                .collect::<Vec<_>>()
        });
        // Every sender is dropped when the experiments are done: the loop then ends.
        let mut reported = Ok(());
        let mut done = 0;
        while rx.recv().is_ok() {
            done += 1;
            if reported.is_ok() {
                reported = progress(done);
                if reported.is_err() {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
        }
        let models = worker
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p));
        (models, reported)
    });
    reported?;
    for (i, m) in models {
        match m? {
            Some(m) => cases[i].spec.identified = Some(std::sync::Arc::new(m)),
            None => cases[i].spec.compensation = Compensation::None,
        }
    }
    Ok(())
}

/// An input error of case `index`'s run, placed in the study file and case.
fn case_error(plan: &Plan, index: u64, e: Error) -> Error {
    match e {
        Error::Input { place, what } => Error::Input {
            place: format!("{}: case {index}: {place}", plan.path.display()),
            what,
        },
        other => other,
    }
}

/// Runs `cases` (one batch) and returns their CSV rows.
fn run_batch(
    plan: &Plan,
    backend: StageBackends<'_>,
    cases: &[CaseInstance],
    cache: &mut Cache,
    progress: &mut dyn FnMut(usize) -> Result<()>,
) -> Result<Vec<Vec<String>>> {
    let mut groups: BTreeMap<Vec<u64>, Vec<usize>> = BTreeMap::new();
    for (i, c) in cases.iter().enumerate() {
        groups.entry(c.group.clone()).or_default().push(i);
    }
    let mut comp: Vec<Option<Jitter>> = vec![None; cases.len()];
    let mut comp_ecss: Vec<Option<Vec<f64>>> = vec![None; cases.len()];
    let ecss = !plan.ecss_request().metrics.is_empty();
    let mut twin_keys: Vec<String> = vec![String::new(); cases.len()];
    for (group, members) in groups {
        ensure_group_study(plan, cache, &group, cases[members[0]].index)?;
        let study = if group.is_empty() {
            &plan.base
        } else {
            &cache.studies[&group]
        };
        let (specs, new_twins, comp_of) =
            group_specs(cases, &members, &group, &cache.twins, &mut twin_keys);
        let n_twins = new_twins.len();
        let mut sink = LosSink {
            axes: study.n_axes(),
            samples: los_samples(study),
            los: Vec::new(),
        };
        let history = ecss.then_some((1, &mut sink as &mut dyn HistorySink));
        let outcomes = study
            .run_streaming(backend, &specs, history, progress)
            .map_err(|e| match e {
                Error::Input { place, what } => Error::Input {
                    place: format!(
                        "{}: cases {}..={}: {place}",
                        plan.path.display(),
                        cases[members[0]].index,
                        cases[*members.last().expect("member")].index
                    ),
                    what,
                },
                other => other,
            })?;
        let run_ecss = |k: usize| -> Result<Vec<f64>> {
            match ecss {
                true => ecss_values(plan, study, &sink.los[k]),
                false => Ok(Vec::new()),
            }
        };
        for (k, key) in new_twins.into_iter().enumerate() {
            cache.twin_ecss.insert(key.clone(), run_ecss(k)?);
            cache.twins.insert(key, p2p(&outcomes[k]));
        }
        for (k, &i) in comp_of.iter().enumerate() {
            comp[i] = Some(p2p(&outcomes[n_twins + k]));
            comp_ecss[i] = Some(run_ecss(n_twins + k)?);
        }
    }
    let rows = cases
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let unc = &cache.twins[&twin_keys[i]];
            // The ECSS indices of the case's own run: compensated where it is.
            let own = comp_ecss[i]
                .as_ref()
                .unwrap_or(&cache.twin_ecss[&twin_keys[i]]);
            case_row(c, unc, comp[i].as_ref().unwrap_or(unc), own)
        })
        .collect();
    if cache.twins.len() > 100_000 {
        cache.twins.clear();
        cache.twin_ecss.clear();
    }
    Ok(rows)
}

/// CSV text of a header and rows.
pub fn csv_text(header: &[String], rows: &[Vec<String>]) -> Result<Vec<u8>> {
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    let err = |e: csv::Error| Error::Numerical(format!("CSV encoding failed: {e}"));
    w.write_record(header).map_err(err)?;
    for r in rows {
        w.write_record(r).map_err(err)?;
    }
    w.into_inner()
        .map_err(|e| Error::Numerical(format!("CSV encoding failed: {e}")))
}

/// Reads a CSV file written by [`csv_text`]: its header and rows.
pub fn read_csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<String>>)> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(|e| Error::input(path.display().to_string(), format!("cannot read: {e}")))?;
    let bad = |e: csv::Error| Error::input(path.display().to_string(), format!("bad CSV: {e}"));
    let header: Vec<String> = r.headers().map_err(bad)?.iter().map(String::from).collect();
    let mut rows = Vec::new();
    for rec in r.records() {
        rows.push(rec.map_err(bad)?.iter().map(String::from).collect());
    }
    Ok((header, rows))
}

fn chunk_name(first: u64, last: u64) -> String {
    format!("cases-{first:010}-{last:010}.csv")
}

fn parse_chunk_name(name: &str) -> Option<(u64, u64)> {
    let s = name.strip_prefix("cases-")?.strip_suffix(".csv")?;
    let (a, b) = s.split_once('-')?;
    Some((a.parse().ok()?, b.parse().ok()?))
}

/// The finished chunks of `dir/chunks`: `(first, last, path)` sorted, after deleting stale
/// temporaries; each is checked against `header` and its case range (`runs` rows per case,
/// consecutive: one per predictor of `[study.monte_carlo] predictors`, else 1).
pub fn finished_chunks(
    dir: &Path,
    header: &[String],
    runs: usize,
) -> Result<Vec<(u64, u64, PathBuf)>> {
    let cdir = dir.join("chunks");
    let mut out = Vec::new();
    let entries = match std::fs::read_dir(&cdir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(Error::io(&cdir, e)),
    };
    for e in entries {
        let e = e.map_err(|e| Error::io(&cdir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        if name.ends_with(".partial") {
            // An interrupted write: never renamed, so never counted.
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
            continue;
        }
        if let Some((a, b)) = parse_chunk_name(&name) {
            out.push((a, b, path));
        }
    }
    out.sort();
    for w in out.windows(2) {
        if w[1].0 <= w[0].1 {
            return Err(Error::input(
                w[1].2.display().to_string(),
                format!("overlaps {}", w[0].2.display()),
            ));
        }
    }
    for (a, b, p) in &out {
        let (h, rows) = read_csv(p)?;
        if h != header {
            return Err(Error::input(
                p.display().to_string(),
                "its columns differ from this study's",
            ));
        }
        let runs = runs.max(1);
        let ok = rows.len() as u64 == (b - a + 1) * runs as u64
            && rows.iter().enumerate().all(|(j, r)| {
                let i = a + (j / runs) as u64;
                r.first().map(|s| s.as_str()) == Some(i.to_string().as_str())
            });
        if !ok {
            return Err(Error::input(
                p.display().to_string(),
                format!("does not hold exactly cases {a}..={b}"),
            ));
        }
    }
    Ok(out)
}

/// What the summary needs, from a plan.
pub fn summary_spec(plan: &Plan) -> SummarySpec {
    let (kind, seed, sensitivity) = match plan.kind {
        Kind::Sweep => ("sweep".to_string(), 0, Default::default()),
        Kind::MonteCarlo {
            seed, sensitivity, ..
        } => ("monte_carlo".to_string(), seed, sensitivity),
    };
    SummarySpec {
        name: plan.name.clone(),
        kind,
        seed,
        bootstrap: plan.bootstrap,
        confidence: plan.confidence,
        header: header(plan),
        axes: plan.base.rows.axis_names.clone(),
        windows: plan.base.windows.clone(),
        param_columns: plan.columns(),
        param_groups: plan
            .param_columns()
            .into_iter()
            .map(|(n, r)| (n, r.start, r.end))
            .collect(),
        sweep_axes: plan.sweep_axes(),
        sensitivity,
        saltelli_k: plan.saltelli_k(),
        n_cases: plan.n_cases,
        predictors: plan
            .predictors
            .iter()
            .map(|p| p.name().to_string())
            .collect(),
    }
}

/// Runs (or resumes) a study into `opts.out`.
pub fn run_study(plan: &Plan, backend: StageBackends<'_>, opts: &RunOptions) -> Result<RunReport> {
    let dir = &opts.out;
    let range = opts.shard.range(plan.n_cases);
    let hdr = header(plan);
    let meta = study_meta(plan, &backend, opts, &range);
    open_run_dir(dir, &meta, plan, opts)?;
    let runs = plan.predictors.len().max(1);
    let pending = pending_cases(dir, &hdr, &range, runs)?;
    let batch = batch_size(plan, opts)?;
    let total = range.end - range.start;
    let todo: u64 = pending.iter().map(|r| r.end - r.start).sum();
    let t0 = std::time::Instant::now();
    run_pending(
        plan,
        backend,
        opts,
        &hdr,
        &pending,
        batch,
        total - todo,
        total,
    )?;
    let seconds = t0.elapsed().as_secs_f64();
    // Assemble from the chunk files (the same path a resume or a merge takes).
    let chunks = finished_chunks(dir, &hdr, runs)?;
    let mut rows = Vec::with_capacity(total as usize * runs);
    for (_, _, p) in &chunks {
        rows.extend(read_csv(p)?.1);
    }
    let table = Table { header: hdr, rows };
    write_outputs(dir, &meta.summary, &table, &opts.requirements)?;
    Ok(RunReport {
        cases: range,
        computed: todo,
        batch,
        seconds,
    })
}

/// `study.json` of this run.
fn study_meta(
    plan: &Plan,
    backend: &StageBackends<'_>,
    opts: &RunOptions,
    range: &Range<u64>,
) -> StudyMeta {
    let info = backend.truth.info();
    StudyMeta {
        format: FORMAT.into(),
        name: plan.name.clone(),
        study_file: plan.path.display().to_string(),
        definition_sha256: plan.hash.clone(),
        n_cases: plan.n_cases,
        shard: opts.shard,
        cases: [range.start, range.end],
        backend: info.backend.clone(),
        precision: format!("{:?}", info.precision).to_lowercase(),
        summary: summary_spec(plan),
        definition: plan.canonical.clone(),
    }
}

/// A fresh run directory (`study.json` first: a directory is either empty or a study), or the
/// directory of an interrupted run of the same definition, shard, backend and precision.
fn open_run_dir(dir: &Path, meta: &StudyMeta, plan: &Plan, opts: &RunOptions) -> Result<()> {
    let exists_nonempty = std::fs::read_dir(dir)
        .map(|mut d| d.next().is_some())
        .unwrap_or(false);
    let resume_place = || format!("--resume {}", dir.display());
    if exists_nonempty {
        if !opts.resume {
            return Err(Error::input(
                "--out",
                format!(
                    "{} exists and is not empty: pass --resume to continue the run there, or choose another directory",
                    dir.display()
                ),
            ));
        }
        let old = StudyMeta::read(dir)?;
        if old.definition_sha256 != plan.hash {
            return Err(Error::input(
                resume_place(),
                format!(
                    "the directory holds a different study definition (sha256 {} there, {} in {}): nothing was changed",
                    &old.definition_sha256[..12.min(old.definition_sha256.len())],
                    &plan.hash[..12],
                    plan.path.display()
                ),
            ));
        }
        if old.shard != opts.shard {
            return Err(Error::input(
                resume_place(),
                format!(
                    "the directory holds shard {}/{}, not {}/{}",
                    old.shard.k, old.shard.of, opts.shard.k, opts.shard.of
                ),
            ));
        }
        if old.backend != meta.backend || old.precision != meta.precision {
            return Err(Error::input(
                resume_place(),
                format!(
                    "the run was started on the {} backend ({}); resume it with the same --backend and --precision",
                    old.backend, old.precision
                ),
            ));
        }
    } else {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        write_atomic(
            &dir.join("study.json"),
            serde_json::to_string_pretty(meta).expect("json").as_bytes(),
        )?;
    }
    std::fs::create_dir_all(dir.join("chunks")).map_err(|e| Error::io(&dir.join("chunks"), e))
}

/// The cases of `range` without a finished chunk, in runs of consecutive indices.
fn pending_cases(
    dir: &Path,
    hdr: &[String],
    range: &Range<u64>,
    runs: usize,
) -> Result<Vec<Range<u64>>> {
    let done = finished_chunks(dir, hdr, runs)?;
    for (a, b, p) in &done {
        if *a < range.start || *b >= range.end {
            return Err(Error::input(
                p.display().to_string(),
                format!(
                    "cases {a}..={b} are outside this shard's {}..{}",
                    range.start, range.end
                ),
            ));
        }
    }
    let mut pending: Vec<Range<u64>> = Vec::new();
    let mut at = range.start;
    for (a, b, _) in &done {
        if *a > at {
            pending.push(at..*a);
        }
        at = b + 1;
    }
    if at < range.end {
        pending.push(at..range.end);
    }
    Ok(pending)
}

/// Computes the pending cases in batches of `batch`, one chunk file per batch, with progress
/// (in cases, advancing within a batch as its record is stepped).
#[allow(clippy::too_many_arguments)]
fn run_pending(
    plan: &Plan,
    backend: StageBackends<'_>,
    opts: &RunOptions,
    hdr: &[String],
    pending: &[Range<u64>],
    batch: usize,
    mut finished: u64,
    total: u64,
) -> Result<()> {
    let progress =
        (opts.progress.is_some() && finished < total).then(|| opts.progress.start(total, "cases"));
    if let Some(p) = &progress {
        p.set(finished);
    }
    let mut cache = Cache {
        studies: HashMap::new(),
        twins: HashMap::new(),
        twin_ecss: HashMap::new(),
    };
    for r in pending {
        let mut s = r.start;
        while s < r.end {
            // Stop between chunks when asked (the pipeline also stops within a batch).
            crate::cancel::check()?;
            let e = (s + batch as u64).min(r.end);
            let mut cases = Vec::with_capacity((e - s) as usize * plan.predictors.len().max(1));
            for i in s..e {
                cases.extend(plan.case_runs(i)?);
            }
            // With identified runs, their experiments (a minute or more each) fill the first
            // half of the batch's share of the bar and the simulation the second.
            let ids = cases
                .iter()
                .filter(|c| c.predictor == Some(PredictorKind::Identified))
                .count();
            let sim_from = if ids > 0 { 0.5 } else { 0.0 };
            let report = |frac: f64| match &progress {
                Some(p) => {
                    p.set(finished + ((e - s) as f64 * frac.clamp(0.0, 1.0)) as u64);
                    p.check()
                }
                None => Ok(()),
            };
            if ids > 0 {
                identify_runs(plan, &mut cases, &mut cache, &mut |k| {
                    report(0.5 * k as f64 / ids as f64)
                })?;
            }
            let steps = plan.base.steps.max(1);
            let mut tick = |done: usize| {
                report(sim_from + (1.0 - sim_from) * done.min(steps) as f64 / steps as f64)
            };
            let rows = run_batch(plan, backend, &cases, &mut cache, &mut tick)?;
            let path = opts.out.join("chunks").join(chunk_name(s, e - 1));
            write_atomic(&path, &csv_text(hdr, &rows)?)?;
            finished += e - s;
            if let Some(p) = &progress {
                p.set(finished);
            }
            s = e;
        }
    }
    if let Some(p) = &progress {
        p.finish();
    }
    Ok(())
}

/// `mmcsim merge`: combines shard directories into `out`, exactly the unsharded result.
pub fn merge(dirs: &[PathBuf], out: &Path, requirements: &[Requirement]) -> Result<StudyMeta> {
    if dirs.is_empty() {
        return Err(Error::input("merge", "give the shard directories to merge"));
    }
    let metas = dirs
        .iter()
        .map(|d| StudyMeta::read(d))
        .collect::<Result<Vec<_>>>()?;
    let first = &metas[0];
    for (d, m) in dirs.iter().zip(&metas) {
        if m.definition_sha256 != first.definition_sha256 {
            return Err(Error::input(
                d.display().to_string(),
                format!(
                    "holds a different study definition than {}",
                    dirs[0].display()
                ),
            ));
        }
        if m.shard.of != first.shard.of {
            return Err(Error::input(
                d.display().to_string(),
                format!(
                    "is shard {}/{}, the others are of {}",
                    m.shard.k, m.shard.of, first.shard.of
                ),
            ));
        }
    }
    let mut order: Vec<usize> = (0..metas.len()).collect();
    order.sort_by_key(|&i| metas[i].cases[0]);
    let mut at = 0;
    for &i in &order {
        let m = &metas[i];
        if m.cases[0] != at {
            return Err(Error::input(
                dirs[i].display().to_string(),
                if m.cases[0] < at {
                    format!(
                        "its cases {}..{} overlap another shard's",
                        m.cases[0], m.cases[1]
                    )
                } else {
                    format!("cases {at}..{} are in no directory given", m.cases[0])
                },
            ));
        }
        at = m.cases[1];
    }
    if at != first.n_cases {
        return Err(Error::input(
            "merge",
            format!(
                "cases {at}..{} are in no directory given (the study has {} cases)",
                first.n_cases, first.n_cases
            ),
        ));
    }
    // Grown as rows are read: `n_cases` is a number from a file (study.json).
    let mut rows = Vec::new();
    for &i in &order {
        let p = dirs[i].join("cases.csv");
        if !p.exists() {
            return Err(Error::input(
                dirs[i].display().to_string(),
                "has no cases.csv: the shard is unfinished (run it again with --resume)",
            ));
        }
        let (h, r) = read_csv(&p)?;
        if h != first.summary.header {
            return Err(Error::input(
                p.display().to_string(),
                "its columns differ from study.json",
            ));
        }
        let runs = first.summary.predictors.len().max(1) as u64;
        if r.len() as u64 != (metas[i].cases[1] - metas[i].cases[0]) * runs {
            return Err(Error::input(
                p.display().to_string(),
                format!(
                    "holds {} rows, the shard has {} cases of {runs} row(s)",
                    r.len(),
                    metas[i].cases[1] - metas[i].cases[0]
                ),
            ));
        }
        rows.extend(r);
    }
    if out.exists()
        && std::fs::read_dir(out)
            .map(|mut d| d.next().is_some())
            .unwrap_or(false)
    {
        return Err(Error::input(
            "--out",
            format!("{} exists and is not empty", out.display()),
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut meta = first.clone();
    meta.shard = Shard::default();
    meta.cases = [0, first.n_cases];
    write_atomic(
        &out.join("study.json"),
        serde_json::to_string_pretty(&meta)
            .expect("json")
            .as_bytes(),
    )?;
    let table = Table {
        header: first.summary.header.clone(),
        rows,
    };
    write_outputs(out, &meta.summary, &table, requirements)?;
    Ok(meta)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sink's record is reserved once to its exact length: after a full record every
    /// axis holds `samples` values in exactly `samples` of capacity (push growth from empty
    /// would leave 8 for 5 samples, memory `batch_size` did not count).
    #[test]
    fn los_sink_reserves_exactly_the_record() {
        for samples in [1, 5, 9, 1000] {
            let mut sink = LosSink {
                axes: 2,
                samples,
                los: Vec::new(),
            };
            let ch = vec![
                vec![("los_x".to_string(), "arcsec".to_string()); 2],
                vec![("los_x".to_string(), "arcsec".to_string()); 2],
                vec![("los_x".to_string(), "arcsec".to_string()); 2],
            ];
            sink.begin(&ch).unwrap();
            for i in 0..samples {
                let row = vec![vec![i as f64, -(i as f64)]; 3];
                sink.record(i as f64, &row).unwrap();
            }
            assert_eq!(sink.los.len(), 3);
            for run in &sink.los {
                assert_eq!(run.len(), 2);
                for x in run {
                    assert_eq!(x.len(), samples);
                    assert_eq!(x.capacity(), samples, "samples = {samples}");
                }
            }
            assert_eq!(sink.los[1][1][samples - 1], -((samples - 1) as f64));
        }
    }
}
