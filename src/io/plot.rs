//! SVG figures (plotters): time histories and sweep curves, written atomically.

use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;

/// The drawing area a figure is drawn on.
pub type Canvas<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// The error of a failed drawing call, naming the figure's file.
pub type DrawError<'a> = dyn Fn(&dyn std::fmt::Display) -> Error + 'a;

/// Draws one figure (960 x 540 px, white background) with `draw` and writes it to `path`
/// atomically. `draw` gets the canvas and the constructor of drawing errors.
pub fn write_svg(
    path: &Path,
    draw: impl FnOnce(&Canvas<'_>, &DrawError<'_>) -> Result<()>,
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 540)).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| {
            Error::input(
                path.display().to_string(),
                format!("cannot draw the figure: {e}"),
            )
        };
        root.fill(&WHITE).map_err(|e| err(&e))?;
        draw(&root, &err)?;
        root.present().map_err(|e| err(&e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// One curve: a label and its points.
pub struct Series<'a> {
    /// Legend text.
    pub label: &'a str,
    /// Abscissae.
    pub x: &'a [f64],
    /// Ordinates.
    pub y: &'a [f64],
}

/// Largest number of points drawn per curve; longer curves are reduced to a min/max
/// envelope per bucket so that peaks (what jitter is about) stay visible.
const MAX_POINTS: usize = 4000;

fn envelope(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n <= MAX_POINTS {
        return (0..n).map(|i| (x[i], y[i])).collect();
    }
    let buckets = MAX_POINTS / 2;
    let per = n.div_ceil(buckets);
    let mut pts = Vec::with_capacity(2 * buckets);
    for s in (0..n).step_by(per) {
        let e = (s + per).min(n);
        let (mut lo, mut hi) = (s, s);
        for i in s..e {
            if y[i] < y[lo] {
                lo = i;
            }
            if y[i] > y[hi] {
                hi = i;
            }
        }
        let (a, b) = if lo < hi { (lo, hi) } else { (hi, lo) };
        pts.push((x[a], y[a]));
        if b != a {
            pts.push((x[b], y[b]));
        }
    }
    pts
}

/// Writes a line plot of `series` to `path` (SVG).
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<()> {
    write_svg(path, |root, err| {
        let curves: Vec<Vec<(f64, f64)>> = series.iter().map(|s| envelope(s.x, s.y)).collect();
        let finite = curves
            .iter()
            .flatten()
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in finite {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        let pad = if y1 > y0 {
            0.05 * (y1 - y0)
        } else {
            y0.abs().max(1e-12) * 0.1
        };
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(|e| err(&e))?;
        for (i, (s, pts)) in series.iter().zip(curves).enumerate() {
            let color = Palette99::pick(i).mix(0.9);
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(1)))
                .map_err(|e| err(&e))?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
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
