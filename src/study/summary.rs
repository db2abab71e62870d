//! Statistics of a finished study from its case table: mean, standard deviation and
//! percentiles with bootstrap intervals, the probability of meeting requirements, the
//! sensitivity ranking; written as `summary.json` and `summary.txt`, with `cases.csv` and the
//! figures. Everything here is a function of the case table and [`SummarySpec`] alone, so a
//! merge of shards writes exactly what the unsharded run writes.

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;

use super::definition::{fmt_num, SensitivityKind};
use super::runner::csv_text;
use super::sampling::{domain, normal_quantile, Stream};
use super::sensitivity::{percentile_sorted, sobol_indices, spearman, Estimate};

/// What the summary of a study needs besides its case table (kept in `study.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummarySpec {
    /// Study name.
    pub name: String,
    /// `sweep` or `monte_carlo`.
    pub kind: String,
    /// Seed of the bootstrap streams (the Monte Carlo seed; 0 for sweeps).
    pub seed: u64,
    /// Bootstrap resamples.
    pub bootstrap: usize,
    /// Confidence level.
    pub confidence: f64,
    /// `cases.csv` header.
    pub header: Vec<String>,
    /// Compensated axes' LOS output names.
    pub axes: Vec<String>,
    /// Windows, s.
    pub windows: Vec<f64>,
    /// Parameter columns.
    pub param_columns: Vec<String>,
    /// Parameters: `(label, first column, end column)` within `param_columns`.
    pub param_groups: Vec<(String, usize, usize)>,
    /// Sweep axes: `(label, values as text)`.
    pub sweep_axes: Vec<(String, Vec<String>)>,
    /// Sensitivity analysis asked for.
    pub sensitivity: SensitivityKind,
    /// Saltelli groups `k`, for Sobol' sensitivity designs.
    pub saltelli_k: Option<usize>,
    /// Cases of the whole study.
    pub n_cases: u64,
    /// `[study.monte_carlo] predictors` (empty: one row per case). With predictors,
    /// `cases.csv` holds one row per case and predictor, the predictor in column 1, and the
    /// statistics are computed per predictor ([`PredictorTables`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub predictors: Vec<String>,
}

/// The rows of each predictor of a table with a `predictor` column, as the table and spec of
/// a study without predictors (the column removed): the statistics, requirements,
/// sensitivity and figures of each predictor are exactly those of a study of its runs alone.
pub struct PredictorTables {
    /// `(predictor, spec, table)` in the order of [`SummarySpec::predictors`].
    pub parts: Vec<(String, SummarySpec, Table)>,
}

impl PredictorTables {
    /// Splits `t` by its predictor column (column 1).
    pub fn split(spec: &SummarySpec, t: &Table) -> PredictorTables {
        let drop = |r: &[String]| -> Vec<String> {
            r.iter()
                .enumerate()
                .filter(|(c, _)| *c != 1)
                .map(|(_, v)| v.clone())
                .collect()
        };
        let mut sub = spec.clone();
        sub.predictors.clear();
        sub.header = drop(&spec.header);
        let parts = spec
            .predictors
            .iter()
            .map(|p| {
                let rows = t
                    .rows
                    .iter()
                    .filter(|r| r.get(1) == Some(p))
                    .map(|r| drop(r))
                    .collect();
                let table = Table {
                    header: sub.header.clone(),
                    rows,
                };
                (p.clone(), sub.clone(), table)
            })
            .collect();
        PredictorTables { parts }
    }
}

/// A case table: header and rows of text.
#[derive(Debug, Clone)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// Index of a column.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// A column as numbers (NaN where not a number).
    pub fn numbers(&self, c: usize) -> Vec<f64> {
        self.rows
            .iter()
            .map(|r| r[c].parse::<f64>().unwrap_or(f64::NAN))
            .collect()
    }
}

/// A requirement `[OUTPUT]@WINDOW<LIMIT` on the compensated peak-to-peak jitter (arcsec);
/// without OUTPUT every compensated axis must meet it.
#[derive(Debug, Clone, PartialEq)]
pub struct Requirement {
    /// As written.
    pub text: String,
    /// The LOS output, or every axis.
    pub output: Option<String>,
    /// Window, s.
    pub window_s: f64,
    /// Limit, arcsec.
    pub limit: f64,
}

impl Requirement {
    /// Parses every text of `--require` (or the Python module's `require`), in order.
    pub fn parse_all(texts: &[String]) -> Result<Vec<Requirement>> {
        texts.iter().map(|t| Requirement::parse(t)).collect()
    }

    /// Parses `OUTPUT@WINDOW<LIMIT` (`ceres_los_roll@1<0.1`, `@1s<0.1`).
    pub fn parse(text: &str) -> Result<Requirement> {
        let bad = |what: &str| {
            Error::input(
                "--require",
                format!("`{text}`: {what}; write OUTPUT@WINDOW<LIMIT, e.g. ceres_los_roll@1<0.1 (LOS jitter below 0.1 arcsec in 1 s windows; leave OUTPUT out for every axis)"),
            )
        };
        let (lhs, limit) = text.split_once('<').ok_or_else(|| bad("no `<LIMIT`"))?;
        let limit: f64 = limit
            .trim()
            .parse()
            .map_err(|_| bad("the limit is not a number"))?;
        if !(limit.is_finite() && limit > 0.0) {
            return Err(bad("the limit must be a positive number of arcsec"));
        }
        let (out, w) = lhs
            .split_once('@')
            .ok_or_else(|| bad("no window (`@WINDOW`)"))?;
        let w = w.trim();
        let w = w.strip_suffix('s').unwrap_or(w).trim();
        if w.is_empty() {
            return Err(bad("no window (`@WINDOW`)"));
        }
        let window_s: f64 = w.parse().map_err(|_| bad("the window is not a number"))?;
        if !(window_s.is_finite() && window_s > 0.0) {
            return Err(bad("the window must be a positive number of seconds"));
        }
        let out = out.trim();
        Ok(Requirement {
            text: text.to_string(),
            output: if out.is_empty() || out == "all" {
                None
            } else {
                Some(out.to_string())
            },
            window_s,
            limit,
        })
    }

    /// The compensated columns the requirement reads; errors if the output or window is not
    /// in the study.
    pub fn columns(&self, spec: &SummarySpec) -> Result<Vec<String>> {
        let w = spec
            .windows
            .iter()
            .find(|&&w| (w - self.window_s).abs() <= 1e-9 * w)
            .ok_or_else(|| {
                Error::input(
                    "--require",
                    format!(
                        "`{}`: the study has no {} s window (windows: {})",
                        self.text,
                        self.window_s,
                        spec.windows
                            .iter()
                            .map(|w| format!("{w} s"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })?;
        let axes: Vec<&String> = match &self.output {
            None => spec.axes.iter().collect(),
            Some(o) => {
                let a = spec.axes.iter().find(|a| *a == o).ok_or_else(|| {
                    Error::input(
                        "--require",
                        format!(
                            "`{}`: `{o}` is not a compensated output (outputs: {})",
                            self.text,
                            spec.axes.join(", ")
                        ),
                    )
                })?;
                vec![a]
            }
        };
        Ok(axes
            .iter()
            .map(|a| format!("{a}_compensated_{}s", fmt_num(*w)))
            .collect())
    }
}

/// Statistics of one metric.
#[derive(Debug, Clone, Serialize)]
pub struct MetricStats {
    /// Column.
    pub metric: String,
    /// Finite values used.
    pub n: usize,
    /// Values that were not finite (unstable or zero-jitter cases), left out.
    pub non_finite: usize,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: Estimate,
    /// Standard deviation (n - 1).
    pub std: Estimate,
    /// Median.
    pub p50: Estimate,
    /// 90th percentile.
    pub p90: Estimate,
    /// 95th percentile.
    pub p95: Estimate,
    /// 99th percentile.
    pub p99: Estimate,
}

const PCTS: [f64; 4] = [0.5, 0.9, 0.95, 0.99];

fn point_stats(sorted: &[f64]) -> [f64; 6] {
    let n = sorted.len() as f64;
    let m = sorted.iter().sum::<f64>() / n;
    let var = if sorted.len() > 1 {
        sorted.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    [
        m,
        var.sqrt(),
        percentile_sorted(sorted, PCTS[0]),
        percentile_sorted(sorted, PCTS[1]),
        percentile_sorted(sorted, PCTS[2]),
        percentile_sorted(sorted, PCTS[3]),
    ]
}

/// Statistics of `values` with percentile-bootstrap intervals (`boot` resamples from the
/// stream `(seed, bootstrap, stream)`).
pub fn metric_stats(
    metric: &str,
    values: &[f64],
    boot: usize,
    confidence: f64,
    seed: u64,
    stream: u64,
) -> MetricStats {
    let mut x: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let non_finite = values.len() - x.len();
    x.sort_by(f64::total_cmp);
    let n = x.len();
    let nan = Estimate {
        value: f64::NAN,
        ci: [f64::NAN; 2],
    };
    if n == 0 {
        return MetricStats {
            metric: metric.into(),
            n,
            non_finite,
            min: f64::NAN,
            max: f64::NAN,
            mean: nan,
            std: nan,
            p50: nan,
            p90: nan,
            p95: nan,
            p99: nan,
        };
    }
    let point = point_stats(&x);
    let mut reps: Vec<Vec<f64>> = (0..6).map(|_| Vec::with_capacity(boot)).collect();
    let mut s = Stream::new(seed, domain::BOOTSTRAP, stream);
    let mut r = vec![0.0; n];
    for _ in 0..boot {
        for v in r.iter_mut() {
            *v = x[s.below(n as u64) as usize];
        }
        r.sort_by(f64::total_cmp);
        for (k, v) in point_stats(&r).into_iter().enumerate() {
            reps[k].push(v);
        }
    }
    let est: Vec<Estimate> = reps
        .iter_mut()
        .zip(point)
        .map(|(rv, value)| {
            rv.sort_by(f64::total_cmp);
            Estimate {
                value,
                ci: percentile_interval(rv, confidence),
            }
        })
        .collect();
    MetricStats {
        metric: metric.into(),
        n,
        non_finite,
        min: x[0],
        max: x[n - 1],
        mean: est[0],
        std: est[1],
        p50: est[2],
        p90: est[3],
        p95: est[4],
        p99: est[5],
    }
}

/// Wilson score interval of a proportion `k / n` at `confidence`.
pub fn wilson(k: usize, n: usize, confidence: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = normal_quantile(0.5 + 0.5 * confidence);
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / nf;
    let c = (p + z * z / (2.0 * nf)) / d;
    let h = z / d * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt();
    [(c - h).max(0.0), (c + h).min(1.0)]
}

/// The probability of meeting a requirement.
#[derive(Debug, Clone, Serialize)]
pub struct RequirementResult {
    /// As written.
    pub requirement: String,
    /// Columns read (all must be below the limit).
    pub columns: Vec<String>,
    /// Cases meeting it.
    pub met: usize,
    /// Cases counted.
    pub n: usize,
    /// `met / n`, with the Wilson interval.
    pub probability: Estimate,
}

/// One parameter's sensitivity for one output.
#[derive(Debug, Clone, Serialize)]
pub struct SensitivityEntry {
    /// Parameter (or parameter column for rank correlations).
    pub parameter: String,
    /// Sobol' first-order index.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_order: Option<Estimate>,
    /// Sobol' total index.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub total: Option<Estimate>,
    /// Spearman rank correlation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spearman: Option<Estimate>,
}

/// Sensitivity of one output: parameters ranked (largest total index or |rho| first).
#[derive(Debug, Clone, Serialize)]
pub struct SensitivityResult {
    /// Output column.
    pub output: String,
    /// Method: `sobol` or `rank`.
    pub method: String,
    /// Runs it used.
    pub runs: usize,
    /// Ranked entries.
    pub ranking: Vec<SensitivityEntry>,
}

/// The metric columns (after the parameters): `(column index, name)`.
fn metric_columns(spec: &SummarySpec, t: &Table) -> Vec<(usize, String)> {
    let first = 1 + usize::from(spec.saltelli_k.is_some()) + spec.param_columns.len();
    (first..t.header.len())
        .map(|c| (c, t.header[c].clone()))
        .collect()
}

/// Rows used for the distribution statistics: every row, or the `A` and `B` rows of a
/// Saltelli design (its `AB` rows are not independent samples).
fn stat_rows(spec: &SummarySpec, t: &Table) -> Vec<usize> {
    match spec.saltelli_k {
        Some(_) => (0..t.rows.len())
            .filter(|&i| matches!(t.rows[i][1].as_str(), "A" | "B"))
            .collect(),
        None => (0..t.rows.len()).collect(),
    }
}

/// Stream offset of the paired bootstrap of the P90 ratios (the metric statistics use the
/// column index as their stream: these stay clear of them).
const RATIO_STREAM: u64 = 1 << 40;

/// The P90 ratios of a predictor comparison: per compensated column, identified over
/// perfect and model (nominal) over identified, where both predictors are in the study,
/// each with a **paired** percentile-bootstrap interval (`*_ci`): every resample draws
/// cases, and the P90 of each predictor is taken over the same drawn cases, so the interval
/// is that of the ratio on the same truths (the three predictors' jitters are strongly
/// correlated across truths; separate resamples would widen it). Cases where a predictor's
/// value is not finite are left out of that ratio's resamples.
fn p90_ratios(spec: &SummarySpec, split: &PredictorTables) -> Vec<serde_json::Value> {
    let Some((_, first_spec, first)) = split.parts.first() else {
        return Vec::new();
    };
    let column = |pred: &str, metric: &str| -> Option<Vec<f64>> {
        let (_, _, tab) = split.parts.iter().find(|(p, _, _)| p == pred)?;
        let c = tab.header.iter().position(|h| h == metric)?;
        Some(
            tab.rows
                .iter()
                .map(|r| r[c].parse::<f64>().unwrap_or(f64::NAN))
                .collect(),
        )
    };
    metric_columns(first_spec, first)
        .into_iter()
        .filter(|(_, m)| m.contains("_compensated_"))
        .map(|(c, m)| {
            let ratio = |num: &str, den: &str, stream: u64| match (column(num, &m), column(den, &m))
            {
                (Some(a), Some(b)) => paired_p90_ratio(&a, &b, spec, RATIO_STREAM + stream),
                _ => (serde_json::Value::Null, serde_json::Value::Null),
            };
            let (ip, ip_ci) = ratio("identified", "perfect", 2 * c as u64);
            let (mi, mi_ci) = ratio("model", "identified", 2 * c as u64 + 1);
            serde_json::json!({
                "metric": m,
                "identified_over_perfect": ip,
                "identified_over_perfect_ci": ip_ci,
                "model_over_identified": mi,
                "model_over_identified_ci": mi_ci,
            })
        })
        .collect()
}

/// `P90(num) / P90(den)` over the cases where both are finite, and its paired
/// percentile-bootstrap interval at `spec.confidence` (`spec.bootstrap` resamples of those
/// cases from the stream `(spec.seed, bootstrap, stream)`); JSON null where no case has both.
fn paired_p90_ratio(
    num: &[f64],
    den: &[f64],
    spec: &SummarySpec,
    stream: u64,
) -> (serde_json::Value, serde_json::Value) {
    let pairs: Vec<(f64, f64)> = num
        .iter()
        .zip(den)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (a, b))
        .collect();
    let n = pairs.len();
    if n == 0 {
        return (serde_json::Value::Null, serde_json::Value::Null);
    }
    let p90_ratio = |idx: &mut dyn Iterator<Item = usize>| {
        let (mut a, mut b): (Vec<f64>, Vec<f64>) = idx.map(|i| pairs[i]).unzip();
        a.sort_by(f64::total_cmp);
        b.sort_by(f64::total_cmp);
        percentile_sorted(&a, 0.90) / percentile_sorted(&b, 0.90)
    };
    let point = p90_ratio(&mut (0..n));
    let mut s = Stream::new(spec.seed, domain::BOOTSTRAP, stream);
    let mut reps: Vec<f64> = (0..spec.bootstrap)
        .map(|_| {
            let draw: Vec<usize> = (0..n).map(|_| s.below(n as u64) as usize).collect();
            p90_ratio(&mut draw.into_iter())
        })
        .collect();
    reps.sort_by(f64::total_cmp);
    let ci = match reps.is_empty() {
        true => serde_json::Value::Null,
        false => serde_json::json!(percentile_interval(&reps, spec.confidence)),
    };
    (serde_json::json!(point), ci)
}

/// The central percentile interval at `confidence` of sorted bootstrap replicates.
fn percentile_interval(sorted: &[f64], confidence: f64) -> [f64; 2] {
    let alpha = 0.5 * (1.0 - confidence);
    [
        percentile_sorted(sorted, alpha),
        percentile_sorted(sorted, 1.0 - alpha),
    ]
}

/// Rows of `tab` that flew without MMC (every reduction exactly 1, compensated =
/// uncompensated): an identified predictor refused for its unstable ACS loop (src/study/runner.rs).
fn runs_without_mmc(tab: &Table) -> usize {
    let red: Vec<usize> = (0..tab.header.len())
        .filter(|&c| tab.header[c].contains("_reduction_"))
        .collect();
    tab.rows
        .iter()
        .filter(|r| !red.is_empty() && red.iter().all(|&c| r[c] == "1"))
        .count()
}

/// The summary of a case table: with predictors, each predictor's summary
/// ([`PredictorTables`]) and the P90 ratios between them.
pub fn summarize(
    spec: &SummarySpec,
    t: &Table,
    requirements: &[Requirement],
) -> Result<serde_json::Value> {
    if spec.predictors.is_empty() {
        return summarize_one(spec, t, requirements);
    }
    let split = PredictorTables::split(spec, t);
    let mut per = Vec::new();
    let mut without = Vec::new();
    for (p, s, tab) in &split.parts {
        per.push((p.clone(), summarize_one(s, tab, requirements)?));
        without.push(runs_without_mmc(tab));
    }
    Ok(serde_json::json!({
        "name": spec.name,
        "kind": spec.kind,
        "cases": split.parts.first().map_or(0, |(_, _, tab)| tab.rows.len()),
        "runs": t.rows.len(),
        "unit": "arcsec (peak-to-peak jitter); reduction = uncompensated / compensated",
        "confidence": spec.confidence,
        "bootstrap_resamples": spec.bootstrap,
        "p90_ratios": p90_ratios(spec, &split),
        "predictors": per
            .iter()
            .zip(&without)
            .map(|((p, s), w)| serde_json::json!({ "predictor": p, "runs_without_mmc": w, "summary": s }))
            .collect::<Vec<_>>(),
    }))
}

/// The summary of a case table without predictors.
fn summarize_one(
    spec: &SummarySpec,
    t: &Table,
    requirements: &[Requirement],
) -> Result<serde_json::Value> {
    let rows = stat_rows(spec, t);
    let metrics = metric_columns(spec, t);
    let stats: Vec<MetricStats> = metrics
        .par_iter()
        .map(|(c, name)| {
            let v: Vec<f64> = rows
                .iter()
                .map(|&i| t.rows[i][*c].parse::<f64>().unwrap_or(f64::NAN))
                .collect();
            metric_stats(
                name,
                &v,
                spec.bootstrap,
                spec.confidence,
                spec.seed,
                *c as u64,
            )
        })
        .collect();
    let mut reqs = Vec::new();
    for r in requirements {
        let cols = r.columns(spec)?;
        let idx: Vec<usize> = cols
            .iter()
            .map(|c| t.col(c).expect("requirement column"))
            .collect();
        let met = rows
            .iter()
            .filter(|&&i| {
                idx.iter().all(|&c| {
                    t.rows[i][c]
                        .parse::<f64>()
                        .map(|v| v < r.limit)
                        .unwrap_or(false)
                })
            })
            .count();
        let n = rows.len();
        reqs.push(RequirementResult {
            requirement: r.text.clone(),
            columns: cols,
            met,
            n,
            probability: Estimate {
                value: met as f64 / n.max(1) as f64,
                ci: wilson(met, n, spec.confidence),
            },
        });
    }
    let sens = sensitivity(spec, t);
    Ok(serde_json::json!({
        "name": spec.name,
        "kind": spec.kind,
        "cases": t.rows.len(),
        "cases_in_statistics": rows.len(),
        "unit": "arcsec (peak-to-peak jitter); reduction = uncompensated / compensated",
        "confidence": spec.confidence,
        "bootstrap_resamples": spec.bootstrap,
        "metrics": stats,
        "requirements": reqs,
        "sensitivity": sens,
    }))
}

/// The sensitivity analysis of the compensated outputs, when asked for and the table is the
/// whole study.
fn sensitivity(spec: &SummarySpec, t: &Table) -> Option<Vec<SensitivityResult>> {
    if spec.sensitivity == SensitivityKind::None || t.rows.len() as u64 != spec.n_cases {
        return None;
    }
    let outputs: Vec<(usize, String)> = metric_columns(spec, t)
        .into_iter()
        .filter(|(_, n)| n.contains("_compensated_"))
        .collect();
    let p0 = 1 + usize::from(spec.saltelli_k.is_some());
    let results = outputs
        .par_iter()
        .map(|(c, name)| {
            let y = t.numbers(*c);
            match spec.sensitivity {
                SensitivityKind::Sobol => {
                    let k = spec.saltelli_k.expect("saltelli k");
                    let n = t.rows.len() / (k + 2);
                    let at = |j: usize, r: usize| y[j * (k + 2) + r];
                    let fa: Vec<f64> = (0..n).map(|j| at(j, 0)).collect();
                    let fb: Vec<f64> = (0..n).map(|j| at(j, 1)).collect();
                    let fab: Vec<Vec<f64>> = (0..k)
                        .map(|g| (0..n).map(|j| at(j, 2 + g)).collect())
                        .collect();
                    let est = sobol_indices(
                        &fa,
                        &fb,
                        &fab,
                        spec.bootstrap,
                        spec.confidence,
                        spec.seed ^ *c as u64,
                    );
                    let mut ranking: Vec<SensitivityEntry> = spec
                        .param_groups
                        .iter()
                        .zip(est)
                        .map(|((label, _, _), (s, st))| SensitivityEntry {
                            parameter: label.clone(),
                            first_order: Some(s),
                            total: Some(st),
                            spearman: None,
                        })
                        .collect();
                    ranking.sort_by(|a, b| {
                        b.total
                            .map(|e| e.value)
                            .unwrap_or(f64::NAN)
                            .total_cmp(&a.total.map(|e| e.value).unwrap_or(f64::NAN))
                    });
                    SensitivityResult {
                        output: name.clone(),
                        method: "sobol".into(),
                        runs: t.rows.len(),
                        ranking,
                    }
                }
                _ => {
                    let mut ranking: Vec<SensitivityEntry> = spec
                        .param_columns
                        .iter()
                        .enumerate()
                        .map(|(i, col)| {
                            let x = t.numbers(p0 + i);
                            let keep: Vec<usize> = (0..x.len())
                                .filter(|&j| x[j].is_finite() && y[j].is_finite())
                                .collect();
                            let xs: Vec<f64> = keep.iter().map(|&j| x[j]).collect();
                            let ys: Vec<f64> = keep.iter().map(|&j| y[j]).collect();
                            SensitivityEntry {
                                parameter: col.clone(),
                                first_order: None,
                                total: None,
                                spearman: Some(spearman(&xs, &ys, spec.confidence)),
                            }
                        })
                        .collect();
                    ranking.sort_by(|a, b| {
                        let v =
                            |e: &SensitivityEntry| e.spearman.map(|s| s.value.abs()).unwrap_or(0.0);
                        v(b).total_cmp(&v(a))
                    });
                    SensitivityResult {
                        output: name.clone(),
                        method: "rank".into(),
                        runs: t.rows.len(),
                        ranking,
                    }
                }
            }
        })
        .collect();
    Some(results)
}

fn est(e: &serde_json::Value) -> String {
    let f = |v: &serde_json::Value| {
        v.as_f64()
            .map(|x| format!("{x:.4}"))
            .unwrap_or_else(|| "nan".into())
    };
    format!(
        "{} [{}, {}]",
        f(&e["value"]),
        f(&e["ci"][0]),
        f(&e["ci"][1])
    )
}

/// The summary as text: with predictors, each predictor's, then the P90 ratios.
pub fn summary_text(spec: &SummarySpec, s: &serde_json::Value, t: &Table) -> String {
    if spec.predictors.is_empty() {
        return summary_text_one(spec, s, t);
    }
    let split = PredictorTables::split(spec, t);
    let mut out = String::new();
    for ((p, sub, tab), ps) in split
        .parts
        .iter()
        .zip(s["predictors"].as_array().into_iter().flatten())
    {
        out += &format!("=== PREDICTOR {p} ===\n");
        let w = ps["runs_without_mmc"].as_u64().unwrap_or(0);
        if w > 0 {
            out += &format!(
                "{w} case(s) flew without MMC: the identified predictor's own ACS loop was unstable (compensated = uncompensated)\n"
            );
        }
        out += &summary_text_one(sub, &ps["summary"], tab);
        out += "\n";
    }
    let conf = (spec.confidence * 100.0).round();
    out += &format!(
        "P90 RATIOS (compensated jitter; [{conf}% paired bootstrap interval: the same cases drawn for both])\n"
    );
    out += &format!(
        "  {:<40} {:>26} {:>26}\n",
        "metric", "identified/perfect", "model/identified"
    );
    let f = |v: &serde_json::Value, ci: &serde_json::Value| match (v.as_f64(), ci.as_array()) {
        (Some(x), Some(c)) if c.len() == 2 => format!(
            "{x:.4} [{:.4}, {:.4}]",
            c[0].as_f64().unwrap_or(f64::NAN),
            c[1].as_f64().unwrap_or(f64::NAN)
        ),
        (Some(x), _) => format!("{x:.4}"),
        _ => "-".into(),
    };
    for r in s["p90_ratios"].as_array().into_iter().flatten() {
        out += &format!(
            "  {:<40} {:>26} {:>26}\n",
            r["metric"].as_str().unwrap_or(""),
            f(
                &r["identified_over_perfect"],
                &r["identified_over_perfect_ci"]
            ),
            f(&r["model_over_identified"], &r["model_over_identified_ci"])
        );
    }
    out
}

/// The summary text of a study without predictors.
fn summary_text_one(spec: &SummarySpec, s: &serde_json::Value, t: &Table) -> String {
    let conf = (spec.confidence * 100.0).round();
    let mut out = format!(
        "{}\n{} study, {} cases ({} in the statistics); jitter = sliding-window peak-to-peak, arcsec\nestimate [{conf}% bootstrap interval, {} resamples]\n\n",
        spec.name,
        spec.kind.replace('_', " "),
        s["cases"],
        s["cases_in_statistics"],
        spec.bootstrap
    );
    // Sweeps: the grid table below says it all (summary.json has the statistics too).
    if let Some(ms) = s["metrics"].as_array().filter(|_| spec.kind != "sweep") {
        for m in ms {
            out += &format!(
                "{}  (n = {}{})\n  mean {}   std {}\n  P50 {}   P90 {}\n  P95 {}   P99 {}\n",
                m["metric"].as_str().unwrap_or(""),
                m["n"],
                if m["non_finite"].as_u64().unwrap_or(0) > 0 {
                    format!(", {} not finite", m["non_finite"])
                } else {
                    String::new()
                },
                est(&m["mean"]),
                est(&m["std"]),
                est(&m["p50"]),
                est(&m["p90"]),
                est(&m["p95"]),
                est(&m["p99"]),
            );
        }
    }
    if let Some(rs) = s["requirements"].as_array() {
        if !rs.is_empty() {
            out += &format!("\nREQUIREMENTS (Wilson {conf}% interval)\n");
        }
        for r in rs {
            out += &format!(
                "  {}: met by {} of {} cases, P = {}\n",
                r["requirement"].as_str().unwrap_or(""),
                r["met"],
                r["n"],
                est(&r["probability"])
            );
        }
    }
    if let Some(ss) = s["sensitivity"].as_array() {
        out += "\nSENSITIVITY\n";
        for r in ss {
            out += &format!(
                "  {} ({}, {} runs)\n",
                r["output"].as_str().unwrap_or(""),
                r["method"].as_str().unwrap_or(""),
                r["runs"]
            );
            for e in r["ranking"].as_array().into_iter().flatten().take(20) {
                if e.get("total").is_some() {
                    out += &format!(
                        "    {:<40} S {}   ST {}\n",
                        e["parameter"].as_str().unwrap_or(""),
                        est(&e["first_order"]),
                        est(&e["total"])
                    );
                } else {
                    out += &format!(
                        "    {:<40} rho {}\n",
                        e["parameter"].as_str().unwrap_or(""),
                        est(&e["spearman"])
                    );
                }
            }
        }
    }
    if spec.kind == "sweep" {
        out += "\nSWEEP (compensated / uncompensated peak-to-peak, arcsec)\n";
        let p0 = 1;
        let np = spec.param_columns.len();
        let mut line = String::new();
        for c in &spec.param_columns {
            line += &format!("{c:>28}");
        }
        let comp: Vec<usize> = (0..t.header.len())
            .filter(|&c| t.header[c].contains("_compensated_"))
            .collect();
        for &c in &comp {
            line += &format!("{:>16}", short(&t.header[c]));
        }
        out += &line;
        out += "\n";
        for r in t.rows.iter().take(1000) {
            let mut line = String::new();
            for v in &r[p0..p0 + np] {
                line += &format!("{v:>28}");
            }
            for &c in &comp {
                let v: f64 = r[c].parse().unwrap_or(f64::NAN);
                let u: f64 = r[c - 1].parse().unwrap_or(f64::NAN);
                line += &format!("{:>16}", format!("{v:.4}/{u:.4}"));
            }
            out += &line;
            out += "\n";
        }
    }
    out
}

/// `ceres_los_roll_compensated_1s` -> `roll@1s`.
fn short(col: &str) -> String {
    match col.split_once("_compensated_") {
        Some((axis, w)) => format!("{}@{w}", axis.rsplit('_').next().unwrap_or(axis)),
        None => col.to_string(),
    }
}

/// Writes `cases.csv`, `summary.json`, `summary.txt` and the figures into `dir`.
pub fn write_outputs(
    dir: &Path,
    spec: &SummarySpec,
    t: &Table,
    requirements: &[Requirement],
) -> Result<()> {
    write_atomic(&dir.join("cases.csv"), &csv_text(&t.header, &t.rows)?)?;
    let s = summarize(spec, t, requirements)?;
    write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&s).expect("json").as_bytes(),
    )?;
    write_atomic(
        &dir.join("summary.txt"),
        summary_text(spec, &s, t).as_bytes(),
    )?;
    super::plots::write_figures(dir, spec, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run without MMC is a row whose every reduction column is exactly 1; one differing
    /// column (an MMC run) or a table without reduction columns counts none.
    #[test]
    fn runs_without_mmc_are_the_rows_with_every_reduction_one() {
        let header: Vec<String> = [
            "case",
            "a_uncompensated_1s",
            "a_compensated_1s",
            "a_reduction_1s",
            "a_reduction_9s",
        ]
        .map(String::from)
        .to_vec();
        let row = |r1: &str, r9: &str| ["0", "2", "2", r1, r9].map(String::from).to_vec();
        let t = Table {
            header: header.clone(),
            rows: vec![
                row("1", "1"),
                row("1", "1.5"),
                row("4.2", "1"),
                row("1", "1"),
            ],
        };
        assert_eq!(runs_without_mmc(&t), 2);
        let plain = Table {
            header: header[..3].to_vec(),
            rows: vec![["0", "2", "2"].map(String::from).to_vec()],
        };
        assert_eq!(runs_without_mmc(&plain), 0);
    }

    #[test]
    fn requirements_parse_and_reject_what_they_must() {
        let r = Requirement::parse("ceres_los_roll@1<0.1").unwrap();
        assert_eq!(r.output.as_deref(), Some("ceres_los_roll"));
        assert_eq!((r.window_s, r.limit), (1.0, 0.1));
        let r = Requirement::parse("@9s<0.25").unwrap();
        assert_eq!((r.output, r.window_s), (None, 9.0));
        for bad in ["ceres_los_roll<0.1", "x@<0.1", "x@1", "x@1<-2", "x@abc<1"] {
            let e = Requirement::parse(bad).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().starts_with("--require: "), "{e}");
        }
        assert!(Requirement::parse("ceres_los_roll<0.1")
            .unwrap_err()
            .to_string()
            .contains("no window"));
    }

    #[test]
    fn wilson_interval_matches_the_closed_form() {
        // k = 0: [0, z^2 / (n + z^2)].
        let z = normal_quantile(0.975);
        let w = wilson(0, 100, 0.95);
        assert!(w[0] == 0.0 && (w[1] - z * z / (100.0 + z * z)).abs() < 1e-12);
        // Symmetric about 1/2 for k = n/2.
        let w = wilson(50, 100, 0.95);
        assert!((w[0] + w[1] - 1.0).abs() < 1e-12);
        // Agresti-Coull table: 81 of 263 at 95% -> [0.2553, 0.3662] (Wilson).
        let w = wilson(81, 263, 0.95);
        assert!(
            (w[0] - 0.2553).abs() < 5e-4 && (w[1] - 0.3662).abs() < 5e-4,
            "{w:?}"
        );
    }

    #[test]
    fn bootstrap_intervals_cover_the_normal_mean_at_about_the_nominal_rate() {
        // 200 samples of N(0, 1): the mean's 90% interval should be about +-1.645/sqrt(200)
        // = +-0.116 wide; check width within 20% and the point statistics exactly.
        let mut s = Stream::new(1, 99, 0);
        let x: Vec<f64> = (0..200).map(|_| normal_quantile(s.uniform())).collect();
        let st = metric_stats("x", &x, 2000, 0.90, 7, 0);
        let half = 0.5 * (st.mean.ci[1] - st.mean.ci[0]);
        let sd = st.std.value;
        let want = 1.645 * sd / (200f64).sqrt();
        assert!((half - want).abs() < 0.2 * want, "{half} vs {want}");
        let m = x.iter().sum::<f64>() / 200.0;
        assert!((st.mean.value - m).abs() < 1e-15);
        let mut y = x.clone();
        y.sort_by(f64::total_cmp);
        assert_eq!(st.p50.value, 0.5 * (y[99] + y[100]));
        assert_eq!((st.min, st.max), (y[0], y[199]));
        // Deterministic: same seed, same intervals.
        let again = metric_stats("x", &x, 2000, 0.90, 7, 0);
        assert_eq!(st.p95.ci, again.p95.ci);
    }

    /// The paired bootstrap of the P90 ratios draws the same cases for both predictors:
    /// where every case's identified jitter is exactly twice its perfect one, every resample's
    /// ratio is 2 and the interval is [2, 2] (independent resamples of the two columns would
    /// spread it over the whole spread of the truths, here 0.1 to 1.6); the point value is
    /// the ratio of the two P90s; a non-finite value leaves its case out of that ratio only;
    /// the same seed gives the same interval.
    #[test]
    fn p90_ratio_intervals_are_paired_over_the_same_cases() {
        let perfect: Vec<f64> = (0..16).map(|i| 0.1 * (1.0 + i as f64 * 0.5)).collect();
        let identified: Vec<f64> = perfect.iter().map(|v| 2.0 * v).collect();
        let mut model: Vec<f64> = perfect.iter().map(|v| 3.0 * v + 0.05).collect();
        model[3] = f64::NAN;
        let spec = SummarySpec {
            name: "t".into(),
            kind: "monte_carlo".into(),
            seed: 11,
            bootstrap: 500,
            confidence: 0.95,
            header: vec![
                "case".into(),
                "predictor".into(),
                "los_compensated_1s".into(),
            ],
            axes: vec!["los".into()],
            windows: vec![1.0],
            param_columns: Vec::new(),
            param_groups: Vec::new(),
            sweep_axes: Vec::new(),
            sensitivity: SensitivityKind::None,
            saltelli_k: None,
            n_cases: 16,
            predictors: vec!["model".into(), "identified".into(), "perfect".into()],
        };
        let mut rows = Vec::new();
        for i in 0..16 {
            for (p, v) in [
                ("model", model[i]),
                ("identified", identified[i]),
                ("perfect", perfect[i]),
            ] {
                rows.push(vec![i.to_string(), p.to_string(), format!("{v}")]);
            }
        }
        let t = Table {
            header: spec.header.clone(),
            rows,
        };
        let split = PredictorTables::split(&spec, &t);
        let r = &p90_ratios(&spec, &split)[0];
        assert_eq!(r["metric"], "los_compensated_1s");
        let p90 = |v: &[f64]| {
            let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            s.sort_by(f64::total_cmp);
            percentile_sorted(&s, 0.9)
        };
        let ip = r["identified_over_perfect"].as_f64().unwrap();
        assert!((ip - 2.0).abs() < 1e-15, "{ip}");
        assert_eq!(r["identified_over_perfect_ci"], serde_json::json!([ip, ip]));
        // Model over identified without case 3 (the model's NaN) on both sides.
        let keep = |v: &[f64]| -> Vec<f64> {
            v.iter()
                .enumerate()
                .filter(|(i, _)| *i != 3)
                .map(|(_, x)| *x)
                .collect()
        };
        let mi = r["model_over_identified"].as_f64().unwrap();
        assert_eq!(mi, p90(&keep(&model)) / p90(&keep(&identified)));
        let ci: Vec<f64> = r["model_over_identified_ci"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        // 3 v + 0.05 over 2 v lies in (1.5, 1.5 + 0.025 / 0.1]: paired, the interval does too.
        assert!(
            ci[0] <= mi && mi <= ci[1] && ci[0] > 1.5 && ci[1] <= 1.75,
            "{ci:?} {mi}"
        );
        assert_eq!(p90_ratios(&spec, &split), vec![r.clone()]);
        // The model's NaN does not leave case 3 out of identified / perfect: with case 3 an
        // outlier of the identified column (no longer proportional), that ratio is the P90s'
        // over all 16 cases (over 15 it would differ).
        let mut t2 = t.clone();
        t2.rows[3 * 3 + 1][2] = "50".into();
        let mut id2 = identified.clone();
        id2[3] = 50.0;
        let r2 = &p90_ratios(&spec, &PredictorTables::split(&spec, &t2))[0];
        let all = p90(&id2) / p90(&perfect);
        assert_eq!(r2["identified_over_perfect"].as_f64().unwrap(), all);
        assert_ne!(all, p90(&keep(&id2)) / p90(&keep(&perfect)));
    }
}
