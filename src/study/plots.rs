//! Study figures (SVG): histograms and empirical CDFs of the jitter of Monte Carlo studies,
//! jitter against the swept parameter for sweeps (one curve per outer value on a 2-D grid).

use std::path::Path;

use plotters::prelude::*;

use crate::error::Result;
use crate::io::plot::{line_plot, write_svg, Series};

use super::definition::fmt_num;
use super::summary::{SummarySpec, Table};

/// A histogram of `sets` (label, values) on common bins, written to `path`.
fn histogram(path: &Path, title: &str, x_label: &str, sets: &[(&str, Vec<f64>)]) -> Result<()> {
    let all: Vec<f64> = sets
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .collect();
    let (mut lo, mut hi) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi <= lo {
        hi = lo + lo.abs().max(1e-12) * 0.1;
        lo -= lo.abs().max(1e-12) * 0.1;
    }
    let n = all.len().max(1);
    // Square-root rule, 10..60 bins.
    let bins = ((n as f64).sqrt().ceil() as usize).clamp(10, 60);
    let w = (hi - lo) / bins as f64;
    let counts: Vec<Vec<usize>> = sets
        .iter()
        .map(|(_, v)| {
            let mut c = vec![0usize; bins];
            for &x in v.iter().filter(|x| x.is_finite()) {
                let b = (((x - lo) / w) as usize).min(bins - 1);
                c[b] += 1;
            }
            c
        })
        .collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f64;
    write_svg(path, |root, err| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, 0.0..top * 1.05)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("cases")
            .draw()
            .map_err(|e| err(&e))?;
        for (i, ((label, _), c)) in sets.iter().zip(&counts).enumerate() {
            let color = Palette99::pick(i).mix(0.45);
            chart
                .draw_series(c.iter().enumerate().map(|(b, &k)| {
                    let x0 = lo + b as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w, k as f64)], color.filled())
                }))
                .map_err(|e| err(&e))?
                .label(*label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        Ok(())
    })
}

/// File-name-safe text.
fn safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// An empirical CDF: sorted values and the fraction of values at or below each.
type Cdf = (Vec<f64>, Vec<f64>);

/// The empirical CDF of the finite values of `v`: sorted values and `(i + 1) / n`.
fn empirical_cdf(v: &[f64]) -> Cdf {
    let mut x: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    x.sort_by(f64::total_cmp);
    let n = x.len().max(1) as f64;
    let y: Vec<f64> = (0..x.len()).map(|i| (i as f64 + 1.0) / n).collect();
    (x, y)
}

/// The figures of a predictor comparison: per axis and window, `cdf_predictors_<axis>_<w>s.svg`
/// with the compensated jitter's empirical CDF of each predictor and the uncompensated one
/// (the same truths under every predictor).
fn predictor_figures(dir: &Path, spec: &SummarySpec, t: &Table) -> Result<()> {
    let split = super::summary::PredictorTables::split(spec, t);
    let column = |tab: &Table, name: &str| -> Option<Vec<f64>> {
        let rows: Vec<usize> = match spec.saltelli_k {
            // The row's matrix label is column 1 once the predictor column is removed.
            Some(_) => (0..tab.rows.len())
                .filter(|&i| matches!(tab.rows[i][1].as_str(), "A" | "B"))
                .collect(),
            None => (0..tab.rows.len()).collect(),
        };
        let c = tab.col(name)?;
        Some(
            rows.iter()
                .map(|&i| tab.rows[i][c].parse::<f64>().unwrap_or(f64::NAN))
                .collect(),
        )
    };
    for axis in &spec.axes {
        for w in &spec.windows {
            let w = fmt_num(*w);
            let mut curves: Vec<(String, Cdf)> = Vec::new();
            for (p, _, tab) in &split.parts {
                if let Some(c) = column(tab, &format!("{axis}_compensated_{w}s")) {
                    curves.push((format!("MMC, {p} predictor"), empirical_cdf(&c)));
                }
            }
            if let Some((_, _, tab)) = split.parts.first() {
                if let Some(u) = column(tab, &format!("{axis}_uncompensated_{w}s")) {
                    curves.push(("uncompensated".into(), empirical_cdf(&u)));
                }
            }
            if curves.is_empty() {
                continue;
            }
            let series: Vec<Series<'_>> = curves
                .iter()
                .map(|(label, (x, y))| Series { label, x, y })
                .collect();
            line_plot(
                &dir.join(format!("cdf_predictors_{}_{w}s.svg", safe(axis))),
                &format!("{}: {axis}, {w} s window", spec.name),
                "peak-to-peak jitter [arcsec]",
                "fraction of cases <= x",
                &series,
            )?;
        }
    }
    Ok(())
}

/// Writes the figures of a study.
pub fn write_figures(dir: &Path, spec: &SummarySpec, t: &Table) -> Result<()> {
    if !spec.predictors.is_empty() {
        return predictor_figures(dir, spec, t);
    }
    let rows: Vec<usize> = match spec.saltelli_k {
        Some(_) => (0..t.rows.len())
            .filter(|&i| matches!(t.rows[i][1].as_str(), "A" | "B"))
            .collect(),
        None => (0..t.rows.len()).collect(),
    };
    let col = |name: &str| -> Option<Vec<f64>> {
        let c = t.col(name)?;
        Some(
            rows.iter()
                .map(|&i| t.rows[i][c].parse::<f64>().unwrap_or(f64::NAN))
                .collect(),
        )
    };
    if spec.kind == "monte_carlo" {
        for axis in &spec.axes {
            for w in &spec.windows {
                let w = fmt_num(*w);
                let (Some(u), Some(c)) = (
                    col(&format!("{axis}_uncompensated_{w}s")),
                    col(&format!("{axis}_compensated_{w}s")),
                ) else {
                    continue;
                };
                let stem = format!("{}_{w}s", safe(axis));
                histogram(
                    &dir.join(format!("hist_{stem}.svg")),
                    &format!("{}: {axis}, {w} s window", spec.name),
                    "peak-to-peak jitter [arcsec]",
                    &[("uncompensated", u.clone()), ("compensated", c.clone())],
                )?;
                let cdf = |v: &[f64]| {
                    let mut x: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
                    x.sort_by(f64::total_cmp);
                    let n = x.len().max(1) as f64;
                    let y: Vec<f64> = (0..x.len()).map(|i| (i as f64 + 1.0) / n).collect();
                    (x, y)
                };
                let (xu, yu) = cdf(&u);
                let (xc, yc) = cdf(&c);
                line_plot(
                    &dir.join(format!("cdf_{stem}.svg")),
                    &format!("{}: {axis}, {w} s window", spec.name),
                    "peak-to-peak jitter [arcsec]",
                    "fraction of cases <= x",
                    &[
                        Series {
                            label: "uncompensated",
                            x: &xu,
                            y: &yu,
                        },
                        Series {
                            label: "compensated",
                            x: &xc,
                            y: &yc,
                        },
                    ],
                )?;
            }
        }
        return Ok(());
    }
    // Sweeps: x = the last axis; one figure per output and window, one curve per value of
    // the other axes (a single curve on a 1-D sweep), plus the uncompensated curve(s).
    let Some((x_label, x_text)) = spec.sweep_axes.last() else {
        return Ok(());
    };
    let nx = x_text.len();
    let numeric: Option<Vec<f64>> = x_text.iter().map(|s| s.parse::<f64>().ok()).collect();
    let xs: Vec<f64> = numeric.unwrap_or_else(|| (0..nx).map(|i| i as f64).collect());
    let x_desc = if xs
        .iter()
        .zip(x_text)
        .all(|(x, s)| s.parse::<f64>().ok() == Some(*x))
    {
        x_label.clone()
    } else {
        format!("{x_label} (0..{}: {})", nx - 1, x_text.join(", "))
    };
    let outer = t.rows.len() / nx.max(1);
    let outer_label = |o: usize| -> String {
        let r = &t.rows[o * nx];
        spec.sweep_axes[..spec.sweep_axes.len() - 1]
            .iter()
            .enumerate()
            .map(|(i, (l, _))| format!("{l} = {}", r[1 + i]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for axis in &spec.axes {
        for w in &spec.windows {
            let w = fmt_num(*w);
            let (Some(cc), Some(uc)) = (
                t.col(&format!("{axis}_compensated_{w}s")),
                t.col(&format!("{axis}_uncompensated_{w}s")),
            ) else {
                continue;
            };
            let mut labels = Vec::new();
            let mut ys = Vec::new();
            for o in 0..outer {
                let get = |c: usize| -> Vec<f64> {
                    (0..nx)
                        .map(|i| t.rows[o * nx + i][c].parse::<f64>().unwrap_or(f64::NAN))
                        .collect()
                };
                let name = if outer > 1 {
                    outer_label(o)
                } else {
                    String::new()
                };
                labels.push(if outer > 1 {
                    format!("compensated, {name}")
                } else {
                    "compensated".into()
                });
                ys.push(get(cc));
                let u = get(uc);
                // The uncompensated curve is drawn once when it does not change along x.
                if outer == 1 || u.windows(2).any(|p| p[0] != p[1]) || o == 0 {
                    labels.push(if outer > 1 {
                        format!("uncompensated, {name}")
                    } else {
                        "uncompensated".into()
                    });
                    ys.push(u);
                }
            }
            let series: Vec<Series<'_>> = labels
                .iter()
                .zip(&ys)
                .map(|(l, y)| Series {
                    label: l,
                    x: &xs,
                    y,
                })
                .collect();
            line_plot(
                &dir.join(format!("sweep_{}_{w}s.svg", safe(axis))),
                &format!("{}: {axis}, {w} s window", spec.name),
                &x_desc,
                "peak-to-peak jitter [arcsec]",
                &series,
            )?;
        }
    }
    Ok(())
}
