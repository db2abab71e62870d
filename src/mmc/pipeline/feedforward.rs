//! Stages 2 and 3, command and lag: from the predicted base acceleration of one case to the
//! torque applied at its gimbals, sample by sample.
//!
//! * **Command**: `tau_cmd = -J_assumed * u`, where `u` are the predicted acceleration
//!   samples corrected so that straight lines between them deliver each step's exact impulse
//!   (the predicted velocity is the exact running integral; [`ImpulseCorrector`]).
//! * **Lag**: `Ta' = a (Tr - Ta)` advanced exactly for the linear command ([`LagStream`]);
//!   its samples corrected the same way from the lag's exact step integrals.
//!
//! Each correction needs the next sample, so the applied torque of sample `k` is known once
//! the predictor has produced sample `k + 2` (the end of the record closes both).

use std::collections::VecDeque;

use crate::error::Result;
use crate::mmc::command::ImpulseCorrector;
use crate::mmc::lag::{LagFilter, LagStream};

/// Samples of one quantity, `[sample][axis]`, from sample `first` on.
#[derive(Debug, Clone)]
pub(super) struct SampleQueue {
    axes: usize,
    first: usize,
    values: VecDeque<f64>,
}

impl SampleQueue {
    fn new(axes: usize) -> Self {
        Self {
            axes,
            first: 0,
            values: VecDeque::new(),
        }
    }

    fn push(&mut self, v: f64) {
        self.values.push_back(v);
    }

    /// Samples held up to (excluding) this index.
    pub fn end(&self) -> usize {
        self.first + self.values.len() / self.axes
    }

    /// The value of `axis` at `sample`.
    pub fn get(&self, sample: usize, axis: usize) -> f64 {
        self.values[(sample - self.first) * self.axes + axis]
    }

    /// Forgets the samples before `sample`.
    pub fn drop_before(&mut self, sample: usize) {
        let n = sample
            .saturating_sub(self.first)
            .min(self.values.len() / self.axes);
        self.values.drain(..n * self.axes);
        self.first += n;
    }
}

/// One axis of the chain.
#[derive(Debug, Clone)]
struct AxisChain {
    /// `-J_assumed`, the command's scale.
    minus_j: f64,
    command: ImpulseCorrector,
    lag: LagStream,
    /// The lag output's correction; `None` for no lag (its output is the command).
    lag_correction: Option<ImpulseCorrector>,
}

/// The command and lag stages of one MMC case, all axes.
#[derive(Debug, Clone)]
pub(super) struct FeedForward {
    chains: Vec<AxisChain>,
    /// Predicted acceleration as the predictor gave it (for the histories).
    pub a_pred: SampleQueue,
    /// Corrected command samples `tau_cmd`.
    pub cmd: SampleQueue,
    /// Corrected applied torque samples `tau_applied`, the truth's gimbal input.
    pub applied: SampleQueue,
}

impl FeedForward {
    /// The stages of a case with assumed mirror inertias `j_assumed` (per axis), lag `lag`.
    pub fn new(j_assumed: &[f64], lag: LagFilter, dt: f64) -> Self {
        let axes = j_assumed.len();
        Self {
            chains: j_assumed
                .iter()
                .map(|&j| AxisChain {
                    minus_j: -j,
                    command: ImpulseCorrector::new(dt),
                    lag: LagStream::new(lag),
                    lag_correction: (!lag.is_passthrough()).then(|| ImpulseCorrector::new(dt)),
                })
                .collect(),
            a_pred: SampleQueue::new(axes),
            cmd: SampleQueue::new(axes),
            applied: SampleQueue::new(axes),
        }
    }

    /// Takes the predicted acceleration and velocity of the next sample, `[axis]` each.
    pub fn push(&mut self, acc: &[f64], vel: &[f64]) {
        for (a, ch) in self.chains.iter_mut().enumerate() {
            self.a_pred.push(acc[a]);
            if let Some(u) = ch.command.push(acc[a], vel[a]) {
                Self::commanded(ch, u, &mut self.cmd, &mut self.applied);
            }
        }
    }

    /// Closes the record after its last sample: the end corrections.
    pub fn finish(&mut self) -> Result<()> {
        // Axis by axis within each sample: the queues are `[sample][axis]`, so the command's
        // last sample (and the lag's second-to-last) of every axis goes first, then the lag's last.
        for ch in self.chains.iter_mut() {
            if let Some(u) = ch.command.finish() {
                Self::commanded(ch, u, &mut self.cmd, &mut self.applied);
            }
        }
        for ch in &self.chains {
            if let Some(t) = ch.lag_correction.as_ref().and_then(|c| c.finish()) {
                self.applied.push(t);
            }
        }
        Ok(())
    }

    /// A corrected acceleration sample `u` leaves the command stage: the command, then the lag.
    fn commanded(ch: &mut AxisChain, u: f64, cmd: &mut SampleQueue, applied: &mut SampleQueue) {
        // The same expression as the whole-record path: `-j * x` of the corrected samples.
        let tau = ch.minus_j * u;
        cmd.push(tau);
        let (ta, integral) = ch.lag.push(tau);
        match ch.lag_correction.as_mut() {
            None => applied.push(ta),
            Some(c) => {
                if let Some(t) = c.push(ta, integral) {
                    applied.push(t);
                }
            }
        }
    }

    /// Forgets every sample before `sample`.
    pub fn drop_before(&mut self, sample: usize) {
        self.a_pred.drop_before(sample);
        self.cmd.drop_before(sample);
        self.applied.drop_before(sample);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mmc::command::impulse_consistent;

    /// The streaming chain equals the whole-record computation of the old pipeline
    /// (`impulse_consistent`, `-j x`, `LagFilter::apply`, the running step integrals and a
    /// second `impulse_consistent`) bit for bit, with and without lag.
    #[test]
    fn streaming_chain_equals_the_whole_record_computation() {
        let dt = 1e-3;
        let n = 300;
        let acc: Vec<f64> = (0..=n)
            .map(|k| (k as f64 * 0.03).sin() + 0.5 * (k as f64 * 0.2).cos())
            .collect();
        let mut vel = vec![0.0];
        for k in 0..n {
            vel.push(vel[k] + 0.5 * dt * (acc[k] + acc[k + 1]) * (1.0 + 1e-3 * (k as f64).sin()));
        }
        for rate in [Some(5.0), None] {
            let lag = LagFilter::new(rate, dt);
            let j = 1.7;
            let series: Vec<f64> = impulse_consistent(&acc, &vel, dt)
                .into_iter()
                .map(|x| -j * x)
                .collect();
            let want = if lag.is_passthrough() {
                lag.apply(&series)
            } else {
                let ta = lag.apply(&series);
                let mut integral = vec![0.0];
                for d in lag.step_integrals(&series, &ta) {
                    integral.push(integral.last().unwrap() + d);
                }
                impulse_consistent(&ta, &integral, dt)
            };
            // Two axes: the second carries the same signal scaled by 3 (its inertia 3 j), so
            // its samples are 3 x the first's up to rounding, and a mix-up of the axes shows.
            let mut ff = FeedForward::new(&[j, 3.0 * j], lag, dt);
            for k in 0..=n {
                ff.push(&[acc[k], acc[k]], &[vel[k], vel[k]]);
            }
            ff.finish().unwrap();
            assert_eq!(ff.applied.end(), n + 1);
            assert_eq!(ff.cmd.end(), n + 1);
            for k in 0..=n {
                assert_eq!(
                    ff.cmd.get(k, 0).to_bits(),
                    series[k].to_bits(),
                    "{rate:?} cmd {k}"
                );
                assert_eq!(
                    ff.applied.get(k, 0).to_bits(),
                    want[k].to_bits(),
                    "{rate:?} applied {k}"
                );
                assert_eq!(ff.a_pred.get(k, 0), acc[k]);
                // Rounding differs by a few ulps of the signal's scale (the corrections difference
                // running integrals); 1e-12 of the largest sample is far above that and far below
                // an axis mix-up.
                let scale = 3.0
                    * want
                        .iter()
                        .chain(&series)
                        .fold(0.0f64, |m, v| m.max(v.abs()));
                let rel = |x: f64, y: f64| (x - y).abs() <= 1e-12 * scale;
                assert!(
                    rel(ff.applied.get(k, 1), 3.0 * want[k]),
                    "{rate:?} axis 1 applied {k}"
                );
                assert!(
                    rel(ff.cmd.get(k, 1), 3.0 * series[k]),
                    "{rate:?} axis 1 cmd {k}"
                );
            }
            // The applied sample k is out once sample k + 2 is in (k + 1 without lag).
            let mut ff = FeedForward::new(&[j], lag, dt);
            for k in 0..=10 {
                ff.push(&[acc[k]], &[vel[k]]);
                let lagging = if lag.is_passthrough() { 1 } else { 2 };
                assert_eq!(
                    ff.applied.end(),
                    (k + 1).saturating_sub(lagging),
                    "{rate:?} after {k}"
                );
            }
            ff.drop_before(5);
            assert_eq!(ff.applied.get(7, 0).to_bits(), want[7].to_bits());
        }
    }
}
