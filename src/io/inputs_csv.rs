//! Input time histories from CSV: a column `t` (s, strictly increasing) and one
//! column per input DOF, piecewise linear between rows.
//!
//! DOFs of the model that have no column are zero. A column whose name is not an
//! input DOF of the model is an error (a typo would otherwise silently drop a load).

use std::path::Path;

use crate::error::{Error, Result};
use crate::model::ModalModel;

/// A table of input samples.
#[derive(Debug, Clone, PartialEq)]
pub struct InputTable {
    /// Sample times, s, strictly increasing.
    pub t: Vec<f64>,
    /// `(input row in the model, values)` per column, in file order.
    pub columns: Vec<(usize, Vec<f64>)>,
}

impl InputTable {
    /// Reads and validates `path` against the model's input DOFs.
    pub fn read(path: &Path, model: &ModalModel) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        Self::parse(file, &path.display().to_string(), model)
    }

    /// Reads and validates CSV text from `reader` (`place` names it in errors) against the
    /// model's input DOFs: [`InputTable::read`] after the file is opened.
    pub fn parse<R: std::io::Read>(reader: R, place: &str, model: &ModalModel) -> Result<Self> {
        let place = place.to_string();
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(reader);
        let headers = rdr
            .headers()
            .map_err(|e| Error::input(&place, format!("cannot read the header line: {e}")))?
            .clone();
        let t_col = headers.iter().position(|h| h == "t").ok_or_else(|| {
            Error::input(format!("{place}:1"), "has no column `t` (time in seconds)")
        })?;
        let mut cols = Vec::new();
        for (c, h) in headers.iter().enumerate() {
            if c == t_col {
                continue;
            }
            let row = model.input_index(h).ok_or_else(|| {
                let names: Vec<&str> = model.inputs.iter().map(|d| d.name.as_str()).collect();
                Error::input(
                    format!("{place}:1:{}", c + 1),
                    format!(
                        "column `{h}` is not an input DOF of model `{}` (inputs: {})",
                        model.name,
                        names.join(", ")
                    ),
                )
            })?;
            if cols.iter().any(|&(_, r)| r == row) {
                return Err(Error::input(
                    format!("{place}:1:{}", c + 1),
                    format!("column `{h}` appears twice"),
                ));
            }
            cols.push((c, row));
        }
        let mut t = Vec::new();
        let mut values: Vec<Vec<f64>> = vec![Vec::new(); cols.len()];
        for (r, rec) in rdr.records().enumerate() {
            let line = r + 2;
            let rec = rec.map_err(|e| Error::input(format!("{place}:{line}"), e.to_string()))?;
            let num = |c: usize| -> Result<f64> {
                let s = rec.get(c).unwrap_or("");
                let v: f64 = s.parse().map_err(|_| {
                    Error::input(
                        format!("{place}:{line}:{}", c + 1),
                        format!("`{s}` is not a number"),
                    )
                })?;
                if !v.is_finite() {
                    return Err(Error::input(
                        format!("{place}:{line}:{}", c + 1),
                        format!("value {v} is not finite"),
                    ));
                }
                Ok(v)
            };
            let tv = num(t_col)?;
            if let Some(&prev) = t.last() {
                if tv <= prev {
                    return Err(Error::input(
                        format!("{place}:{line}:{}", t_col + 1),
                        format!("time column must increase strictly: {tv} follows {prev}"),
                    ));
                }
            }
            t.push(tv);
            for (k, &(c, _)) in cols.iter().enumerate() {
                values[k].push(num(c)?);
            }
        }
        if t.len() < 2 {
            return Err(Error::input(&place, "needs at least two rows of samples"));
        }
        Ok(InputTable {
            t,
            columns: cols
                .iter()
                .zip(values)
                .map(|(&(_, row), v)| (row, v))
                .collect(),
        })
    }

    /// A table from arrays: sample times `t` and `columns[k] = (input row, values)`, checked as
    /// [`read`](Self::read) checks a file (finite values, strictly increasing times, at least
    /// two samples, one column per input row); `place` names the arrays in errors.
    pub fn from_columns(t: Vec<f64>, columns: Vec<(usize, Vec<f64>)>, place: &str) -> Result<Self> {
        let bad = |field: &str, what: String| Error::input(format!("{place}: {field}"), what);
        if t.len() < 2 {
            return Err(bad("t", "needs at least two samples".into()));
        }
        if let Some(i) = t.iter().position(|v| !v.is_finite()) {
            return Err(bad("t", format!("sample {i} is {}", t[i])));
        }
        if let Some(i) = (1..t.len()).find(|&i| t[i] <= t[i - 1]) {
            return Err(bad(
                "t",
                format!(
                    "must increase strictly: sample {i} ({}) follows {}",
                    t[i],
                    t[i - 1]
                ),
            ));
        }
        for (row, v) in &columns {
            if v.len() != t.len() {
                return Err(bad(
                    "u",
                    format!("input {row} has {} samples, t has {}", v.len(), t.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(bad("u", format!("input {row} sample {i} is {}", v[i])));
            }
        }
        Ok(InputTable { t, columns })
    }

    /// Number of whole steps of `dt` from the first to the last sample time.
    pub fn steps(&self, dt: f64) -> usize {
        let span = self.t[self.t.len() - 1] - self.t[0];
        // Tolerate rounding in `span / dt` (e.g. 0.3 / 0.1 = 2.9999999999999996).
        ((span / dt) * (1.0 + 1e-12)).floor() as usize
    }

    /// Linear interpolation of column `k` at time `t` (clamped to the table's span).
    pub fn value(&self, k: usize, t: f64) -> f64 {
        interp(&self.t, &self.columns[k].1, t)
    }

    /// Fills `out[s][m]` for steps `step0 ..= step0 + steps` at spacing `dt` from the
    /// first sample time: the input samples of one chunk, `n_inputs` channels wide.
    pub fn fill_chunk(
        &self,
        dt: f64,
        step0: usize,
        steps: usize,
        n_inputs: usize,
        out: &mut [f64],
    ) {
        out.fill(0.0);
        for s in 0..=steps {
            let t = self.t[0] + (step0 + s) as f64 * dt;
            for (k, (row, _)) in self.columns.iter().enumerate() {
                out[s * n_inputs + row] = self.value(k, t);
            }
        }
    }
}

/// Piecewise-linear interpolation through `(xs, ys)`, clamped at the ends; `xs` increasing.
pub fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if x <= xs[0] {
        return ys[0];
    }
    let n = xs.len();
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    let i = xs.partition_point(|&v| v <= x) - 1;
    let w = (x - xs[i]) / (xs[i + 1] - xs[i]);
    ys[i] + w * (ys[i + 1] - ys[i])
}
