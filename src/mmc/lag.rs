//! The motor lag filter of the EOS study: `Ta' = a (Tr - Ta)`.
//!
//! The report models the gimbal motor's finite rise time with a first-order lag of
//! rate `a = RSLOPE` (1/s; baseline 5, a 200 ms time constant): a commanded step
//! `Tr` gives the applied torque `Ta = Tr (1 - e^{-a t})`. The predictor does not
//! know about the lag, which is one of the two residual error sources of MMC.
//!
//! The filter is advanced exactly for a command that is linear between samples
//! (the same first-order-hold assumption as the modal integrator), with
//! cancellation-free coefficients for small `a h`.

/// A first-order lag, or a pass-through when `rate` is `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagFilter {
    /// `e^{-a h}`.
    decay: f64,
    /// Weight of the command at the start of the step.
    w0: f64,
    /// Weight of the command at the end of the step.
    w1: f64,
    /// The rate `a`, 1/s (unused for a pass-through).
    rate: f64,
    /// The step `h`, s.
    h: f64,
    passthrough: bool,
}

impl LagFilter {
    /// The exact step over `h` seconds of a lag with rate `a` (1/s), or no lag for `None`.
    pub fn new(rate: Option<f64>, h: f64) -> Self {
        let Some(a) = rate else {
            return Self {
                decay: 0.0,
                w0: 0.0,
                w1: 1.0,
                rate: 0.0,
                h,
                passthrough: true,
            };
        };
        let x = a * h;
        let decay = (-x).exp();
        // c = 1 - e^{-x};  d = (1 - e^{-x}(1 + x)) / x  (both exact integrals of the
        // lag's impulse response against the hat functions of linear interpolation).
        let c = -(-x).exp_m1();
        let d = if x < 1e-3 {
            // Taylor series: x/2 - x^2/3 + x^3/8 - x^4/30
            x * (0.5 - x * (1.0 / 3.0 - x * (1.0 / 8.0 - x / 30.0)))
        } else {
            (c - x * decay) / x
        };
        // y1 = decay*y0 + c*r0 + (r1 - r0)*(c - d)  =>  w0 = d, w1 = c - d.
        Self {
            decay,
            w0: d,
            w1: c - d,
            rate: a,
            h,
            passthrough: false,
        }
    }

    /// Whether this is the no-lag pass-through.
    pub fn is_passthrough(&self) -> bool {
        self.passthrough
    }

    /// The exact integral over each step of the filtered torque, `int Ta dt`, for a
    /// command linear between its samples and `applied = self.apply(command)`: from
    /// `Ta' = a (Tr - Ta)`, `int Ta = int Tr - (Ta_{k+1} - Ta_k) / a` with
    /// `int Tr = h (Tr_k + Tr_{k+1}) / 2`. (The difference loses about `log10(1/(a h))`
    /// digits, 2.3 at the baseline a = 5 and h = 1 ms: relative error ~1e-14.) For the
    /// pass-through, the trapezoid of the command itself. `n + 1` samples give `n` values.
    pub fn step_integrals(&self, command: &[f64], applied: &[f64]) -> Vec<f64> {
        assert_eq!(
            command.len(),
            applied.len(),
            "one applied sample per command sample"
        );
        (1..command.len())
            .map(|k| {
                let trapezoid = 0.5 * self.h * (command[k - 1] + command[k]);
                if self.passthrough {
                    trapezoid
                } else {
                    trapezoid - (applied[k] - applied[k - 1]) / self.rate
                }
            })
            .collect()
    }

    /// Filters a command sampled every `h` seconds, starting from rest (`Ta(0) = 0`
    /// unless the command itself starts non-zero with no lag).
    pub fn apply(&self, command: &[f64]) -> Vec<f64> {
        if self.passthrough {
            return command.to_vec();
        }
        let mut out = Vec::with_capacity(command.len());
        let mut y = 0.0;
        for (k, &r) in command.iter().enumerate() {
            if k > 0 {
                y = self.step(y, command[k - 1], r);
            }
            out.push(y);
        }
        out
    }

    /// One exact step: state `y` with command going linearly from `r0` to `r1`.
    pub fn step(&self, y: f64, r0: f64, r1: f64) -> f64 {
        if self.passthrough {
            r1
        } else {
            self.decay * y + self.w0 * r0 + self.w1 * r1
        }
    }
}

/// [`LagFilter::apply`] and the running sum of [`LagFilter::step_integrals`], one sample at a
/// time: the same arithmetic in the same order as the whole-record functions, so the
/// streaming pipeline's lagged torque is bit-identical to theirs.
#[derive(Debug, Clone)]
pub struct LagStream {
    filter: LagFilter,
    /// The previous command sample and filter output, if any.
    prev: Option<(f64, f64)>,
    /// Running integral of the filtered torque, `int_0^t Ta`.
    integral: f64,
}

impl LagStream {
    /// A filter starting from rest.
    pub fn new(filter: LagFilter) -> Self {
        Self {
            filter,
            prev: None,
            integral: 0.0,
        }
    }

    /// Takes command sample `r_k`; returns the filtered torque `Ta_k` and the running integral
    /// `int_0^(t_k) Ta dt` (the cumulative [`LagFilter::step_integrals`]).
    pub fn push(&mut self, r: f64) -> (f64, f64) {
        let f = &self.filter;
        let y = match self.prev {
            None if f.passthrough => r,
            None => 0.0,
            Some((r0, y0)) => {
                let y = f.step(y0, r0, r);
                let trapezoid = 0.5 * f.h * (r0 + r);
                let d = if f.passthrough {
                    trapezoid
                } else {
                    trapezoid - (y - y0) / f.rate
                };
                self.integral += d;
                y
            }
        };
        self.prev = Some((r, y));
        (y, self.integral)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Step response equals the report's Ta = Tr (1 - e^{-a t}) (exact: a constant
    /// command is linear); the recurrence adds at most a few ulps per step, so the bound
    /// is 4 u per step taken.
    #[test]
    fn step_response_matches_the_report_formula() {
        for a in [1.0, 5.0, 10.0, 1e-5] {
            let h = 0.001;
            let f = LagFilter::new(Some(a), h);
            let mut y = 0.0;
            for k in 1..=5000 {
                y = f.step(y, 1.0, 1.0);
                let t = k as f64 * h;
                let want = -(-a * t).exp_m1();
                let tol = 4.0 * f64::EPSILON * k as f64;
                assert!((y - want).abs() < tol, "a={a} t={t}: {y} vs {want}");
            }
        }
    }

    /// A ramp command r = t: the exact response is t - (1 - e^{-a t})/a.
    #[test]
    fn ramp_response_is_exact() {
        for (a, h) in [(5.0, 0.001), (5.0, 0.1), (0.5, 0.3), (1e-4, 0.01)] {
            let f = LagFilter::new(Some(a), h);
            let mut y = 0.0;
            for k in 1..=2000 {
                let t0 = (k - 1) as f64 * h;
                let t1 = k as f64 * h;
                y = f.step(y, t0, t1);
                let want = t1 + (-a * t1).exp_m1() / a;
                assert!(
                    (y - want).abs() < 1e-12 * t1.max(1.0),
                    "a={a} h={h} t={t1}: {y} vs {want}"
                );
            }
        }
    }

    #[test]
    fn step_integrals_match_quadrature_of_the_exact_response() {
        // Command ramp then step then sine, sampled at h; the exact lag response between
        // samples is y(t) = e^{-a t} y0 + int a e^{-a (t - s)} r(s) ds; integrate it by
        // composite Simpson on 200 sub-steps of each step (error ~1e-13 of h r here).
        let (a, h) = (5.0, 1e-3);
        let lag = LagFilter::new(Some(a), h);
        let r: Vec<f64> = (0..=200)
            .map(|k| {
                let t = k as f64 * h;
                t * 30.0 + (2.0 * std::f64::consts::PI * 36.0 * t).sin()
            })
            .collect();
        let y = lag.apply(&r);
        let got = lag.step_integrals(&r, &y);
        for k in 0..200 {
            let n = 200;
            let (r0, r1, y0) = (r[k], r[k + 1], y[k]);
            let yt = |t: f64| {
                // closed form of the lag of a ramp r0 + (r1 - r0) t / h from y0
                let slope = (r1 - r0) / h;
                let e = (-a * t).exp();
                y0 * e + r0 * (1.0 - e) + slope * (t - (1.0 - e) / a)
            };
            let mut sum = 0.0;
            for i in 0..=n {
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                sum += w * yt(h * i as f64 / n as f64);
            }
            let want = sum * h / (3.0 * n as f64);
            assert!(
                (got[k] - want).abs() <= 1e-12 * h * (1.0 + want.abs() / h),
                "step {k}: {} vs {want}",
                got[k]
            );
        }
        let none = LagFilter::new(None, h);
        assert_eq!(none.step_integrals(&[1.0, 3.0], &[1.0, 3.0]), vec![2.0 * h]);
    }

    /// The stream is `apply` plus the running sum of `step_integrals`, bit for bit.
    #[test]
    fn stream_equals_the_whole_record_functions() {
        for rate in [Some(5.0), Some(0.3), None] {
            let f = LagFilter::new(rate, 1e-3);
            let r: Vec<f64> = (0..500).map(|k| (k as f64 * 0.05).sin() + 0.2).collect();
            let y = f.apply(&r);
            let mut integral = vec![0.0];
            for d in f.step_integrals(&r, &y) {
                integral.push(integral.last().unwrap() + d);
            }
            let mut s = LagStream::new(f);
            for k in 0..r.len() {
                let (yk, ik) = s.push(r[k]);
                assert_eq!(yk.to_bits(), y[k].to_bits(), "{rate:?} sample {k}");
                assert_eq!(ik.to_bits(), integral[k].to_bits(), "{rate:?} integral {k}");
            }
        }
    }

    #[test]
    fn no_lag_passes_through() {
        let f = LagFilter::new(None, 0.001);
        assert_eq!(f.apply(&[0.0, 1.0, 2.0]), vec![0.0, 1.0, 2.0]);
    }
}
