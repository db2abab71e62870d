//! Time histories of the cases, handed to a sink row by row as the truth produces them.

use crate::error::Result;
use crate::scenario::Compensation;

use super::Study;

/// Receives the recorded history rows while a study runs (`--history-every`).
///
/// A row is recorded at every `every`-th step of the record (from its first sample, the
/// settling steps left out), with every case's values in the channel order given to
/// [`begin`](Self::begin). Nothing is kept by the pipeline: a sink that writes to disk keeps
/// the run's memory independent of the record length.
pub trait HistorySink {
    /// The channels of every case, `(name, unit)`, before the first row.
    fn begin(&mut self, channels: &[Vec<(String, String)>]) -> Result<()>;
    /// One row: time `t` (s) and `values[case][channel]`.
    fn record(&mut self, t: f64, values: &[Vec<f64>]) -> Result<()>;
}

/// Time histories of one case, every `every`-th step.
#[derive(Debug, Clone, Default)]
pub struct CaseHistory {
    /// Sample spacing in steps.
    pub every: usize,
    /// Times, s.
    pub t: Vec<f64>,
    /// `(name, unit, values)`.
    pub channels: Vec<(String, String, Vec<f64>)>,
}

impl CaseHistory {
    /// No rows yet, the channels `(name, unit)`, rows every `every` steps.
    pub fn empty(every: usize, channels: &[(String, String)]) -> Self {
        CaseHistory {
            every,
            t: Vec::new(),
            channels: channels
                .iter()
                .map(|(n, u)| (n.clone(), u.clone(), Vec::new()))
                .collect(),
        }
    }

    /// Appends a row.
    pub fn push(&mut self, t: f64, values: &[f64]) {
        self.t.push(t);
        for (ch, &x) in self.channels.iter_mut().zip(values) {
            ch.2.push(x);
        }
    }
}

/// A [`HistorySink`] that keeps every row in memory, one [`CaseHistory`] per case (for short
/// records, tests and `validate`).
#[derive(Debug, Clone, Default)]
pub struct HistoryCollector {
    every: usize,
    /// The histories, one per case.
    pub cases: Vec<CaseHistory>,
}

impl HistoryCollector {
    /// A collector for rows every `every` steps.
    pub fn new(every: usize) -> Self {
        Self {
            every,
            cases: Vec::new(),
        }
    }
}

impl HistorySink for HistoryCollector {
    fn begin(&mut self, channels: &[Vec<(String, String)>]) -> Result<()> {
        self.cases = channels
            .iter()
            .map(|ch| CaseHistory::empty(self.every, ch))
            .collect();
        Ok(())
    }

    fn record(&mut self, t: f64, values: &[Vec<f64>]) -> Result<()> {
        for (h, v) in self.cases.iter_mut().zip(values) {
            h.push(t, v);
        }
        Ok(())
    }
}

/// The channels of a case: LOS, base and gimbal angle per axis (arcsec; base and gimbal
/// where bound), the applied torque when compensated, and `a_pred` and the command for MMC.
pub(super) fn channels(study: &Study, compensation: Compensation) -> Vec<(String, String)> {
    let names: Vec<String> = study
        .rows
        .axis_names
        .iter()
        .map(|n| n.rsplit('_').next().unwrap_or(n).to_string())
        .collect();
    let mut out = Vec::new();
    let mut group = |prefix: &str, unit: &str| {
        for n in &names {
            out.push((format!("{prefix}_{n}"), unit.to_string()));
        }
    };
    group("los", "arcsec");
    if !study.rows.base.is_empty() {
        group("base", "arcsec");
    }
    if !study.rows.gimbal_angle.is_empty() {
        group("gimbal", "arcsec");
    }
    if compensation != Compensation::None {
        group("tau_applied", "N*m");
    }
    if compensation == Compensation::Mmc {
        group("a_pred", "rad/s^2");
        group("tau_cmd", "N*m");
    }
    out
}
