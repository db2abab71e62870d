//! Samples of the feed-forward torque that deliver its exact impulse over every step.
//!
//! The MMC torque is a continuous signal: `tau(t) = -J a_pred(t)`, then through the motor
//! lag. The truth run applies it as samples joined by straight lines (first-order hold)
//! and the free gimbal (`J r'' = tau`) integrates it twice, so any *bias* in the impulse
//! that the joined samples deliver turns into a gimbal velocity error and a drift of the
//! line of sight that a 1000 s window sees. Joining the samples is the trapezoid rule,
//! whose defect over a step is `-h^3 tau''/12`. Summed, the defects telescope to
//! `-h^2 (tau'(t) - tau'(0)) / 12`: bounded, except for the constant `tau'(0)` part,
//! which is a velocity bias. It is large wherever the torque switches on at `t = 0`: the
//! lagged torque starts with `Ta'(0) = a Tr(0)`. Measured on AMSU (its scan starts
//! mid-move at `t = 0`, CERES roll LOS, compensated, 1000 s window, the 60 s window
//! being 0.184 arcsec): 0.242 at 1 ms, 0.198 at 0.5 ms, 0.187 at 0.25 ms (the `h^2`
//! drift), and 0.182 at 1 ms both with the first move delayed by 0.1 s and with the
//! correction below.
//!
//! [`impulse_consistent`] corrects each sample by the smoothed trapezoid defect of the
//! signal's exact running integral `V` (for the command: the predictor's base velocity,
//! an output of the same exact modal step; for the lagged torque:
//! [`super::lag::LagFilter::step_integrals`]): with
//! `e_k = 2 (V_{k+1} - V_k) / h - s_k - s_{k+1}`, `u_k = s_k + (e_{k-1} + e_k) / 4`.
//! Then `h (u_k + u_{k+1}) / 2` equals `V_{k+1} - V_k` up to
//! `h (e_{k-1} - 2 e_k + e_{k+1}) / 8`, a second difference: where `e` is smooth that
//! is `(omega h)^2 / 4` of the trapezoid defect, and an isolated defect (a jump between
//! samples) is spread over three steps with zero net impulse error, so nothing
//! accumulates. Solving `u_k + u_{k+1} = 2 dV/h` exactly is no option: that recurrence
//! passes every error on with alternating sign and never forgets it.

/// Samples `u` whose straight-line interpolation delivers the increment
/// `vel[k + 1] - vel[k]` of every step of length `h`, to second-difference accuracy
/// (module docs). `acc` are the signal's samples at the `n + 1` sample times and `vel`
/// its exact running integral there (for an acceleration: the velocity); `acc` is
/// returned as is when there is no step.
pub fn impulse_consistent(acc: &[f64], vel: &[f64], h: f64) -> Vec<f64> {
    assert_eq!(acc.len(), vel.len(), "one velocity per acceleration sample");
    let n = acc.len().saturating_sub(1);
    if n == 0 {
        return acc.to_vec();
    }
    // Trapezoid defect of each step, as an acceleration.
    let e: Vec<f64> = (0..n)
        .map(|k| 2.0 * (vel[k + 1] - vel[k]) / h - acc[k] - acc[k + 1])
        .collect();
    (0..=n)
        .map(|k| {
            // Beyond the ends the defect is continued as its end value.
            let before = e[k.saturating_sub(1).min(n - 1)];
            let after = e[k.min(n - 1)];
            acc[k] + 0.25 * (before + after)
        })
        .collect()
}

/// [`impulse_consistent`] one sample at a time, for the streaming pipeline: the same
/// arithmetic in the same order, so the corrected samples are bit-identical to the
/// whole-record function's.
///
/// Sample `u_k` needs the defects `e_(k-1)` and `e_k`, so it comes out when sample `k + 1`
/// goes in ([`push`](Self::push) returns it); the last one, `u_n`, comes from
/// [`finish`](Self::finish), which continues the end defect (`e_n := e_(n-1)`) as the
/// whole-record function does (and `e_(-1) := e_0` at the start).
#[derive(Debug, Clone)]
pub struct ImpulseCorrector {
    h: f64,
    /// The latest sample `(s_k, V_k)`, if any.
    last: Option<(f64, f64)>,
    /// The defect of the step before the latest sample, `e_(k-1)` (None before two samples).
    e_prev: Option<f64>,
}

impl ImpulseCorrector {
    /// A corrector for steps of `h` seconds.
    pub fn new(h: f64) -> Self {
        Self {
            h,
            last: None,
            e_prev: None,
        }
    }

    /// Takes sample `k + 1` (`acc`, its running integral `vel`) and returns the corrected
    /// sample `u_k` (None for the first sample).
    pub fn push(&mut self, acc: f64, vel: f64) -> Option<f64> {
        let out = self.last.map(|(a0, v0)| {
            // The same expression as `impulse_consistent`: the defect of the step just closed.
            let e = 2.0 * (vel - v0) / self.h - a0 - acc;
            let before = self.e_prev.unwrap_or(e);
            self.e_prev = Some(e);
            a0 + 0.25 * (before + e)
        });
        self.last = Some((acc, vel));
        out
    }

    /// The last corrected sample `u_n`, once the record's final sample has been pushed
    /// (the sample itself when it was the only one; None when nothing was pushed).
    pub fn finish(&self) -> Option<f64> {
        let (a, _) = self.last?;
        Some(match self.e_prev {
            Some(e) => a + 0.25 * (e + e),
            None => a,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Velocity change that the straight-line interpolation of `u` delivers over step `k`.
    fn delivered(u: &[f64], k: usize, h: f64) -> f64 {
        0.5 * h * (u[k] + u[k + 1])
    }

    #[test]
    fn smooth_acceleration_gets_its_impulses_to_high_order() {
        // a = sin(w t), v = (1 - cos(w t)) / w exactly; 30 samples per period (36 Hz at 1 ms).
        let (w, h, n) = (2.0 * std::f64::consts::PI * 36.0, 1e-3, 20_000);
        let acc: Vec<f64> = (0..=n).map(|k| (w * k as f64 * h).sin()).collect();
        let vel: Vec<f64> = (0..=n)
            .map(|k| (1.0 - (w * k as f64 * h).cos()) / w)
            .collect();
        let u = impulse_consistent(&acc, &vel, h);
        // Per step, with e_k the trapezoid defect (as an acceleration), the corrected samples
        // deliver dv + h (e_(k-1) - 2 e_k + e_(k+1)) / 8, so the running sum of the impulse
        // errors telescopes to h (e_(K+1) - e_K) / 8: bounded by h max|de| / 8 for ever.
        // The plain samples' running error is the running sum of h e_k / 2 itself.
        let e: Vec<f64> = (0..n)
            .map(|k| 2.0 * (vel[k + 1] - vel[k]) / h - acc[k] - acc[k + 1])
            .collect();
        let max_de = e
            .windows(2)
            .map(|p| (p[1] - p[0]).abs())
            .fold(0.0, f64::max);
        let (mut worst, mut worst_a) = (0.0f64, 0.0f64);
        let (mut run_u, mut run_a, mut worst_run_u, mut worst_run_a) = (0.0, 0.0, 0.0f64, 0.0f64);
        for k in 0..n {
            let dv = vel[k + 1] - vel[k];
            if k > 0 && k + 1 < n {
                // Interior steps (at the two ends the defect is continued as a constant).
                worst = worst.max((delivered(&u, k, h) - dv).abs());
            }
            worst_a = worst_a.max((delivered(&acc, k, h) - dv).abs());
            run_u += delivered(&u, k, h) - dv;
            run_a += delivered(&acc, k, h) - dv;
            worst_run_u = worst_run_u.max(run_u.abs());
            worst_run_a = worst_run_a.max(run_a.abs());
        }
        // Plain samples: the trapezoid defect h^3 w^2 / 12 (4.3e-6 here) per step.
        let trap = h * h * h * w * w / 12.0;
        assert!(
            worst_a <= 1.01 * trap && worst_a > 0.9 * trap,
            "{worst_a:e} vs {trap:e}"
        );
        // Corrected, per step: a second difference of the defect, (w h)^2 / 4 of the
        // trapezoid's (5.5e-8 here); bound 6e-8.
        assert!(worst < 6e-8, "per-step impulse error {worst:e}");
        // Corrected, running over the 20,000 steps: the telescoped first difference
        // (1e-15 for the rounding of 20,000 sums); the plain samples' running error is
        // 4 / (w h)^2 ~ 80 times larger.
        assert!(
            worst_run_u <= h * max_de / 8.0 + 1e-15,
            "running {worst_run_u:e} vs {:e}",
            h * max_de / 8.0
        );
        assert!(
            worst_run_a > 20.0 * worst_run_u,
            "{worst_run_a:e} vs {worst_run_u:e}"
        );
    }

    #[test]
    fn a_jump_between_samples_is_delivered_without_a_net_error() {
        // The acceleration steps from 0 to 1 at t = 10.25 h (inside step 10): the samples see
        // the jump at sample 11 only, the velocity carries it exactly.
        let (h, n) = (1e-3, 40);
        let t_jump = 10.25 * h;
        let acc: Vec<f64> = (0..=n)
            .map(|k| if k as f64 * h > t_jump { 1.0 } else { 0.0 })
            .collect();
        let vel: Vec<f64> = (0..=n).map(|k| (k as f64 * h - t_jump).max(0.0)).collect();
        let u = impulse_consistent(&acc, &vel, h);
        let net = |x: &[f64]| (0..n).map(|k| delivered(x, k, h)).sum::<f64>() - vel[n];
        // Plain samples: the trapezoid over the jump step delivers 0.5 h instead of 0.75 h.
        assert!((net(&acc) + 0.25 * h).abs() < 1e-15, "{:e}", net(&acc));
        // Corrected: the defect e_10 = 0.5 of the jump step is spread over steps 9, 10, 11 as
        // h (e_(k-1) - 2 e_k + e_(k+1)) / 8 = +h/16, -h/8, +h/16 (zero net), nothing elsewhere.
        for k in 0..n {
            let err = delivered(&u, k, h) - (vel[k + 1] - vel[k]);
            let want = match k {
                9 | 11 => h / 16.0,
                10 => -h / 8.0,
                _ => 0.0,
            };
            assert!((err - want).abs() < 1e-15, "step {k}: {err:e} vs {want:e}");
        }
        assert!(net(&u).abs() < 1e-15, "{:e}", net(&u));
        // And the correction stays local: the two samples of the jump step.
        for k in (0..=n).filter(|k| !(10..=11).contains(k)) {
            // (2 dv / h rounds at 1e-13 of the unit jump)
            assert!(
                (u[k] - acc[k]).abs() < 1e-12,
                "sample {k}: {} vs {}",
                u[k],
                acc[k]
            );
        }
    }

    /// The streaming corrector is the whole-record function, bit for bit, for every length.
    #[test]
    fn streaming_corrector_equals_the_whole_record_function() {
        let h = 1e-3;
        for n in 0..40usize {
            let acc: Vec<f64> = (0..=n)
                .map(|k| (k as f64 * 0.37).sin() * 3.0 + 0.1)
                .collect();
            let vel: Vec<f64> = (0..=n).map(|k| (k as f64 * 0.11).cos() * 1e-3).collect();
            let want = impulse_consistent(&acc, &vel, h);
            let mut c = ImpulseCorrector::new(h);
            let mut got: Vec<f64> = acc
                .iter()
                .zip(&vel)
                .filter_map(|(&a, &v)| c.push(a, v))
                .collect();
            got.extend(c.finish());
            assert_eq!(got.len(), want.len(), "n = {n}");
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(g.to_bits(), w.to_bits(), "n = {n}, sample {k}: {g} vs {w}");
            }
        }
        assert_eq!(ImpulseCorrector::new(h).finish(), None);
    }

    #[test]
    fn degenerate_lengths() {
        assert_eq!(impulse_consistent(&[2.0], &[0.0], 1e-3), vec![2.0]);
        assert!(impulse_consistent(&[], &[], 1e-3).is_empty());
    }
}
