//! Tests of the ACS design, its sampled closed loop and the runtime bank.
//!
//! Independent truths used: eigenvalues of closed loops assembled here from closed-form
//! double-integrator steps (not from `discretize`), time-domain simulation, RK4 integration of
//! the continuous controller, and the closed-form long-time step response of `C(s) F(s)`.

use nalgebra::{Complex, DMatrix};

use super::closed_loop::eigenvalues;
use super::*;
use crate::error::Error;

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

/// Representative rigid inertias of an EOS A-1 class spacecraft, kg m^2 (the design scales with them).
const INERTIA: [f64; 3] = [1.5e4, 4.0e4, 4.5e4];

fn design(inertia: [f64; 3]) -> AcsDesign {
    AcsDesign::new(&AcsParams::default(), Some(inertia), "test").unwrap()
}

/// The solar array mode of the tests: 0.208 Hz, zeta 0.0015, collocated (gyro row = wheel row)
/// with participation `I_a phi_a^2 = [0.3, 0.1, 0.3]` (30 % of the roll and yaw rigid inertia
/// moves with the array: a large array). Its resonance in the gyro is then
/// `0.3 / (2 * 0.0015) = 100` (+40 dB) times the rigid response at 0.208 Hz.
fn array_mode(sign: f64, participation: [f64; 3]) -> FlexMode {
    let phi: [f64; 3] = std::array::from_fn(|a| (participation[a] / INERTIA[a]).sqrt());
    FlexMode {
        omega: TWO_PI * 0.208,
        zeta: 0.0015,
        gyro: phi.map(|p| sign * p),
        wheel: phi,
    }
}

/// Single-axis sampled closed loop built from the closed-form ZOH double integrator
/// `theta+ = theta + ts theta' + ts^2/(2I) u`, `theta'+ = theta' + ts u / I`, with the loop gain
/// scaled by `k` and `delay` extra control periods between command and torque.
fn siso_closed_loop(ax: &AxisDesign, ts: f64, k: f64, delay: usize) -> DMatrix<f64> {
    let nc = ax.ad.nrows();
    let n = 2 + nc + delay;
    let mut m = DMatrix::zeros(n, n);
    let g = [ts * ts / (2.0 * ax.inertia), ts / ax.inertia];
    m[(0, 0)] = 1.0;
    m[(0, 1)] = ts;
    m[(1, 1)] = 1.0;
    // Commanded torque row: u_cmd = -k (Cd x_c + Dd theta).
    let mut ucmd = vec![0.0; n];
    ucmd[0] = -k * ax.dd[(0, 0)];
    for j in 0..nc {
        ucmd[2 + j] = -k * ax.cd[(0, j)];
    }
    // Applied torque: u_cmd itself, or the last cell of the delay line.
    let applied: Vec<f64> = if delay == 0 {
        ucmd.clone()
    } else {
        let mut v = vec![0.0; n];
        v[n - 1] = 1.0;
        v
    };
    for r in 0..2 {
        for c in 0..n {
            m[(r, c)] += g[r] * applied[c];
        }
    }
    for j in 0..nc {
        m[(2 + j, 0)] = ax.bd[(j, 0)];
        for l in 0..nc {
            m[(2 + j, 2 + l)] = ax.ad[(j, l)];
        }
    }
    if delay > 0 {
        let d0 = 2 + nc;
        for c in 0..n {
            m[(d0, c)] = ucmd[c];
        }
        for i in 1..delay {
            m[(d0 + i, d0 + i - 1)] = 1.0;
        }
    }
    m
}

fn stable(m: DMatrix<f64>) -> bool {
    eigenvalues(m).unwrap().iter().all(|z| z.norm() < 1.0)
}

/// `|T(e^{jwT})|` of `theta / theta_cmd` for one axis, from the closed-loop state space with the
/// reference entering as `e = theta - theta_cmd` (independent of `freq.rs`).
fn closed_loop_gain(ax: &AxisDesign, ts: f64, w: f64) -> f64 {
    let m = siso_closed_loop(ax, ts, 1.0, 0);
    let n = m.nrows();
    let g = [ts * ts / (2.0 * ax.inertia), ts / ax.inertia];
    let mut br = vec![0.0; n];
    for r in 0..2 {
        br[r] = g[r] * ax.dd[(0, 0)];
    }
    for j in 0..ax.ad.nrows() {
        br[2 + j] = -ax.bd[(j, 0)];
    }
    let z = Complex::new((w * ts).cos(), (w * ts).sin());
    let a = DMatrix::from_fn(
        n,
        n,
        |r, c| if r == c { z } else { Complex::new(0.0, 0.0) } - m[(r, c)],
    );
    let b = DMatrix::from_fn(n, 1, |r, _| Complex::new(br[r], 0.0));
    a.lu().solve(&b).unwrap()[(0, 0)].norm()
}

/// The -3 dB bandwidth (Hz) of `closed_loop_gain` on a uniform 1e-5 Hz grid.
fn brute_bandwidth(ax: &AxisDesign, ts: f64) -> f64 {
    let mut f = 1e-4;
    while closed_loop_gain(ax, ts, TWO_PI * f) >= std::f64::consts::FRAC_1_SQRT_2 {
        f += 1e-5;
        assert!(f < 1.0, "no bandwidth found");
    }
    f
}

#[test]
fn default_design_has_the_bandwidth_for_every_inertia() {
    let ref_d = design(INERTIA);
    for inertia in [[1.0e2, 1.0e3, 1.0e4], INERTIA, [2.0e6, 5.0e5, 7.0e5]] {
        let d = design(inertia);
        for (a, ax) in d.axes.iter().enumerate() {
            // Brute-force scan of the closed loop's own frequency response: 1e-5 Hz grid, so
            // the 3 % tolerance of the spec is the only thing tested, with 100x headroom on the grid.
            let bw = brute_bandwidth(ax, d.discrete.ts);
            assert!(
                (bw / 0.03 - 1.0).abs() < 0.03,
                "axis {a}, inertia {}: bandwidth {bw} Hz",
                ax.inertia
            );
            // And the design's own figure agrees with the brute force to the grid step.
            assert!(
                (ax.sampled.bandwidth_hz - bw).abs() <= 1.1e-5,
                "{} vs {bw}",
                ax.sampled.bandwidth_hz
            );
            // Gains scale with inertia: the normalised loop is the same (1e-8: bisection to 1e-10).
            let r = &ref_d.axes[0];
            for (g, g0) in [
                (ax.gains.kp, r.gains.kp),
                (ax.gains.ki, r.gains.ki),
                (ax.gains.kii, r.gains.kii),
                (ax.gains.kd, r.gains.kd),
            ] {
                assert!((g / ax.inertia / (g0 / r.inertia) - 1.0).abs() < 1e-8);
            }
        }
    }
}

#[test]
fn margins_are_sensible_and_confirmed_by_eigenvalues() {
    let d = design(INERTIA);
    let ts = d.discrete.ts;
    for ax in &d.axes {
        let s = &ax.sampled;
        // The design numbers (docs/acs.md): PM 45.0 deg, GM +10.6 / -13.6 dB, -46 dB at 0.208 Hz.
        assert!(
            s.phase_margin_deg > 40.0 && s.phase_margin_deg < 50.0,
            "{s:?}"
        );
        assert!(s.gain_margin_up_db > 9.0, "{s:?}");
        assert!(s.gain_margin_down_db < -12.0, "{s:?}");
        assert!(s.array_gain_db < -40.0, "{s:?}");
        assert_eq!(s.gain_crossovers, 1);
        // Gain margins are where eigenvalues cross the unit circle: 1 % either side (0.09 dB;
        // the margins are bisected to 1e-13 in frequency, so only a wrong margin fails).
        let k_up = 10f64.powf(s.gain_margin_up_db / 20.0);
        let k_dn = 10f64.powf(s.gain_margin_down_db / 20.0);
        assert!(stable(siso_closed_loop(ax, ts, 1.0, 0)));
        assert!(stable(siso_closed_loop(ax, ts, 0.99 * k_up, 0)));
        assert!(!stable(siso_closed_loop(ax, ts, 1.01 * k_up, 0)));
        assert!(stable(siso_closed_loop(ax, ts, 1.01 * k_dn, 0)));
        assert!(!stable(siso_closed_loop(ax, ts, 0.99 * k_dn, 0)));
        // Phase margin as a delay margin: z^-N adds N w ts of lag and leaves |L| alone, so the
        // loop goes unstable when N w_c ts reaches the phase margin (one gain crossover). The
        // margin is ~87 periods; 3 % either side is 2-3 periods.
        let n_star = s.phase_margin_deg.to_radians() / (TWO_PI * s.crossover_hz * ts);
        assert!(stable(siso_closed_loop(
            ax,
            ts,
            1.0,
            (0.97 * n_star).floor() as usize
        )));
        assert!(!stable(siso_closed_loop(
            ax,
            ts,
            1.0,
            (1.03 * n_star).ceil() as usize
        )));
        // The continuous loop is within a degree and a few tenths of a dB of the sampled one.
        let c = &ax.continuous;
        assert!((c.phase_margin_deg - s.phase_margin_deg).abs() < 1.0);
        assert!((c.gain_margin_up_db - s.gain_margin_up_db).abs() < 0.5);
    }
}

#[test]
fn sampled_closed_loop_is_stable_with_the_array_mode() {
    let d = design(INERTIA);
    let rigid = d.analyse(&[]).unwrap();
    assert!(rigid.stable);
    assert_eq!(rigid.poles.len(), 6 + 18);
    for sign in [1.0, -1.0] {
        let mode = array_mode(sign, [0.3, 0.1, 0.3]);
        let cl = d.analyse(&[mode]).unwrap();
        // The stability check computes the same eigenvalues without the margins.
        let checked = d.require_stable(&[mode], "test").unwrap();
        assert_eq!(
            checked.poles.iter().map(|p| p.z).collect::<Vec<_>>(),
            cl.poles.iter().map(|p| p.z).collect::<Vec<_>>()
        );
        assert_eq!(checked.max_abs_z, cl.max_abs_z);
        assert!(cl.stable && cl.max_abs_z < 1.0);
        assert_eq!(cl.poles.len(), 6 + 2 + 18);
        // The array pole stays near 0.208 Hz with positive damping (gain stabilised).
        let p = cl
            .poles
            .iter()
            .find(|p| (p.freq_hz / 0.208 - 1.0).abs() < 0.02)
            .expect("array pole");
        assert!(p.zeta > 0.0 && p.zeta < 0.01, "{p:?}");
        // With the resonance the loop still has > 4 dB of gain margin at the array mode:
        // +40 dB of resonance against -46 dB of rigid loop gain.
        assert!(
            cl.margins[0].array_peak_db < -4.0 && cl.margins[0].array_peak_db > -10.0,
            "{:?}",
            cl.margins[0]
        );
        assert!(cl.margins[0].gain_margin_up_db > 4.0, "{:?}", cl.margins[0]);
    }
}

/// Exact ZOH step of the rigid axes and the flexible modes, with the bank closing the loop.
struct Sim {
    theta: [[f64; 2]; 3],
    q: Vec<[f64; 2]>,
}

impl Sim {
    fn gyro(&self, flex: &[FlexMode]) -> [f64; 3] {
        std::array::from_fn(|a| {
            self.theta[a][0]
                + flex
                    .iter()
                    .zip(&self.q)
                    .map(|(m, q)| m.gyro[a] * q[0])
                    .sum::<f64>()
        })
    }

    fn step(&mut self, flex: &[FlexMode], inertia: [f64; 3], ts: f64, u: [f64; 3]) {
        for a in 0..3 {
            let [th, om] = self.theta[a];
            self.theta[a] = [
                th + ts * om + ts * ts / (2.0 * inertia[a]) * u[a],
                om + ts * u[a] / inertia[a],
            ];
        }
        for (m, q) in flex.iter().zip(self.q.iter_mut()) {
            let sc =
                crate::discretize::discretize(m.omega, m.zeta, ts, crate::discretize::Hold::Zero);
            let f = sc.transition();
            let force: f64 = (0..3).map(|a| m.wheel[a] * u[a]).sum();
            *q = [
                f[0][0] * q[0] + f[0][1] * q[1] + sc.g0[0] * force,
                f[1][0] * q[0] + f[1][1] * q[1] + sc.g0[1] * force,
            ];
        }
    }
}

#[test]
fn flexible_decay_in_time_matches_the_closed_loop_pole() {
    let d = design(INERTIA);
    let ts = d.discrete.ts;
    let flex = [array_mode(1.0, [0.3, 0.1, 0.3])];
    let cl = d.analyse(&flex).unwrap();
    let pole = cl
        .poles
        .iter()
        .find(|p| (p.freq_hz / 0.208 - 1.0).abs() < 0.02)
        .unwrap();
    let mut sim = Sim {
        theta: [[0.0; 2]; 3],
        q: vec![[0.0, 1e-3]],
    };
    let mut bank = AcsBank::new(&d.discrete, 1);
    let mut u = [0.0; 3];
    let (mut peak_a, mut peak_b) = (0.0f64, 0.0f64);
    for k in 0..14_000 {
        bank.step(&sim.gyro(&flex), &mut u);
        sim.step(&flex, INERTIA, ts, u);
        let t = (k + 1) as f64 * ts;
        if (300.0..=310.0).contains(&t) {
            peak_a = peak_a.max(sim.q[0][0].abs());
        }
        if (1300.0..=1310.0).contains(&t) {
            peak_b = peak_b.max(sim.q[0][0].abs());
        }
    }
    // Over 1000 s the flexible amplitude decays by |z|^(1000/ts); the slower-decaying terms of
    // the rigid loop (sigma 0.0097/s) are gone by 300 s to well below 1 %, so 2 % on the rate.
    let measured = (peak_b / peak_a).ln() / 1000.0;
    let predicted = pole.z.norm().ln() / ts;
    println!("array-mode decay rate: measured {measured:.6e} /s, pole {predicted:.6e} /s");
    assert!(
        (measured / predicted - 1.0).abs() < 0.02,
        "measured {measured}, predicted {predicted}"
    );
}

#[test]
fn an_unstable_loop_is_refused_and_does_diverge() {
    let d = design(INERTIA);
    let ts = d.discrete.ts;
    // Non-collocated (gyro sign opposite the wheel) with a resonance 60 dB above the rigid
    // response: the mode pokes 14 dB above 0 dB of loop gain with the wrong phase.
    let flex = [array_mode(-1.0, [3.0, 0.0, 0.0])];
    let cl = d.analyse(&flex).unwrap();
    assert!(!cl.stable, "max |z| {}", cl.max_abs_z);
    match d.require_stable(&flex, "s.toml") {
        Err(Error::Input { place, .. }) => assert_eq!(place, "s.toml: acs.filter"),
        other => panic!("{other:?}"),
    }
    let mut sim = Sim {
        theta: [[1e-6, 0.0]; 3],
        q: vec![[0.0, 0.0]],
    };
    let mut bank = AcsBank::new(&d.discrete, 1);
    let mut u = [0.0; 3];
    let n = 20_000;
    let mut late = 0.0f64;
    for k in 0..n {
        bank.step(&sim.gyro(&flex), &mut u);
        sim.step(&flex, INERTIA, ts, u);
        if k > n - 100 {
            late = late.max(sim.q[0][0].abs());
        }
    }
    // Growth rate predicted by the largest |z|: check the simulation has grown by at least
    // half of it (in log) from the 1e-6 rad start.
    let growth = cl.max_abs_z.ln() * n as f64;
    println!(
        "unstable case: max |z| {}, predicted log growth {growth:.2}, simulated {:.2}",
        cl.max_abs_z,
        (late / 1e-6).ln()
    );
    assert!(growth > 5.0, "growth {growth}");
    assert!(late > 1e-6 * (0.5 * growth).exp(), "late {late}");
}

#[test]
fn step_disturbance_is_rejected_within_a_few_hundred_seconds() {
    let d = design(INERTIA);
    let ts = d.discrete.ts;
    let dist = 1e-3; // N m on roll, from t = 0
    let mut sim = Sim {
        theta: [[0.0; 2]; 3],
        q: vec![],
    };
    let mut bank = AcsBank::new(&d.discrete, 1);
    let mut u = [0.0; 3];
    let mut hist = Vec::new();
    for _ in 0..10_000 {
        bank.step(&sim.gyro(&[]), &mut u);
        sim.step(&[], INERTIA, ts, [u[0] + dist, u[1], u[2]]);
        hist.push((sim.theta[0][0], u[0]));
    }
    let peak = hist.iter().map(|h| h.0.abs()).fold(0.0, f64::max);
    let t_peak = hist.iter().position(|h| h.0.abs() == peak).unwrap() as f64 * ts;
    let settle = hist.iter().rposition(|h| h.0.abs() > 0.05 * peak).unwrap() as f64 * ts;
    let (theta_end, u_end) = hist[hist.len() - 1];
    println!("peak {peak:.3e} rad at {t_peak:.1} s, 5 % settling {settle:.1} s, theta(1000 s) {theta_end:.2e}");
    // Scale of the peak: d / (I wc^2) with wc the crossover (a factor of a few either way).
    let scale = dist / (INERTIA[0] * d.axes[0].crossover.powi(2));
    assert!(
        peak > 0.3 * scale && peak < 3.0 * scale,
        "peak {peak}, scale {scale}"
    );
    // A 0.03 Hz loop: the peak near half a period of the 0.0144 Hz crossover (35 s; measured
    // 44.5 s) and settled within a few hundred seconds (measured 512 s to 5 %)
    // (the study: "by approximately 600 seconds only the flexible response remains").
    assert!(t_peak > 15.0 && t_peak < 90.0, "t_peak {t_peak}");
    assert!(settle > 30.0 && settle < 600.0, "settle {settle}");
    // Double integral action: zero steady-state error, the wheel cancels the disturbance.
    assert!(theta_end.abs() < 1e-3 * peak);
    assert!((u_end + dist).abs() < 1e-4 * dist);
    // The other axes never moved.
    assert_eq!(sim.theta[1], [0.0, 0.0]);
}

/// RK4 of the continuous controller `x' = A x + B y` with `y = 1` (a unit step), output `C x`.
fn rk4_step_response(ax: &AxisDesign, t_end: f64, h: f64, samples_every: usize) -> Vec<f64> {
    let n = ax.a.nrows();
    let f = |x: &DMatrix<f64>| &ax.a * x + &ax.b;
    let mut x = DMatrix::zeros(n, 1);
    let mut out = vec![(&ax.c * &x)[(0, 0)]];
    let steps = (t_end / h).round() as usize;
    for k in 1..=steps {
        let k1 = f(&x);
        let k2 = f(&(&x + &k1 * (h / 2.0)));
        let k3 = f(&(&x + &k2 * (h / 2.0)));
        let k4 = f(&(&x + &k3 * h));
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        if k % samples_every == 0 {
            out.push((&ax.c * &x)[(0, 0)]);
        }
    }
    out
}

#[test]
fn discrete_controller_step_response_matches_the_continuous_one() {
    let d = design(INERTIA);
    let ts = d.discrete.ts;
    let ax = &d.axes[0];
    let p = &d.params;
    // A step is piecewise constant, so the ZOH-on-input controller is exact at the samples.
    let t_end = 300.0;
    let rk4 = rk4_step_response(ax, t_end, ts / 20.0, 20);
    let mut bank = AcsBank::new(&d.discrete, 1);
    let mut u = [0.0; 3];
    let g = &ax.gains;
    for (k, &truth) in rk4.iter().enumerate() {
        bank.step(&[1.0, 0.0, 0.0], &mut u);
        // u[k] = -Cd x[k]: the response to samples before k, i.e. the continuous response at k ts.
        // RK4 with h = ts/20 is accurate to ~(h w_filter)^4 ~ 1e-10 relative; the output grows
        // to kii t^2/2 ~ 160 N m, so 1e-7 of the running scale.
        let scale = g.kd + g.kp + g.ki * k as f64 * ts + g.kii * (k as f64 * ts).powi(2);
        assert!(
            (-u[0] - truth).abs() < 1e-7 * scale,
            "k {k}: {} vs {truth}",
            -u[0]
        );
    }
    // Low frequency: once the filter has settled, C F step response = the polynomial part of
    // C(s) F(s) / s: kii t^2/2 + (ki + kii f1) t + (kp + ki f1 + kii f2), where
    // F(s) = 1 + f1 s + f2 s^2 + ... (f1 = -sum 2 zeta_i / w_i,
    // f2 = sum (a_i^2 - b_i) + a_1 a_2 with a_i = 2 zeta_i / w_i, b_i = 1 / w_i^2).
    let (w1, w2) = (
        TWO_PI * p.filter.corner_hz[0],
        TWO_PI * p.filter.corner_hz[1],
    );
    let (a1, a2) = (2.0 * p.filter.zeta[0] / w1, 2.0 * p.filter.zeta[1] / w2);
    let (b1, b2) = (1.0 / (w1 * w1), 1.0 / (w2 * w2));
    let f1 = -(a1 + a2);
    let f2 = a1 * a1 - b1 + a2 * a2 - b2 + a1 * a2;
    let mut bank = AcsBank::new(&d.discrete, 1);
    for k in 0..=3000 {
        bank.step(&[1.0, 0.0, 0.0], &mut u);
        let t = k as f64 * ts;
        if k >= 2000 {
            // By 200 s the filter transient is below e^(-0.28 * 200): below 1e-20 of the output.
            let poly =
                g.kii * t * t / 2.0 + (g.ki + g.kii * f1) * t + (g.kp + g.ki * f1 + g.kii * f2);
            assert!(
                (-u[0] / poly - 1.0).abs() < 1e-9,
                "t {t}: {} vs {poly}",
                -u[0]
            );
        }
    }
    // Frequency response: the discrete controller is the continuous one fed a held staircase of
    // the samples, i.e. times the ZOH's e^{-j w ts/2} (to O((w ts)^2) ~ 1e-4 at the crossover,
    // where w ts ~ 0.01): 1e-3 relative. (Without the factor the error would be w ts ~ 1e-2.)
    for f in [1e-4, 1e-3, 0.005, 0.01, 0.0144] {
        let w = TWO_PI * f;
        let ratio =
            ax.controller_z(w, ts) / ax.controller_s(p, w) * Complex::new(0.0, 0.5 * w * ts).exp();
        assert!((ratio - 1.0).norm() < 1e-3, "f {f}: ratio {ratio}");
    }
}

#[test]
fn bank_of_cases_equals_single_case_runs() {
    let d = design(INERTIA);
    let n_cases = 4;
    let mut bank = AcsBank::new(&d.discrete, n_cases);
    let mut singles: Vec<AcsBank> = (0..n_cases).map(|_| AcsBank::new(&d.discrete, 1)).collect();
    // Per-axis reference with the SISO blocks (nalgebra products): block-diagonal stacking check.
    let mut xs: Vec<[DMatrix<f64>; 3]> = (0..n_cases)
        .map(|_| std::array::from_fn(|_| DMatrix::zeros(6, 1)))
        .collect();
    let gyro_of = |c: usize, k: usize| -> [f64; 3] {
        std::array::from_fn(|a| {
            1e-4 * ((0.013 * (k as f64) * (1.0 + c as f64 + a as f64)).sin()
                + 0.1 * (c as f64 - a as f64))
        })
    };
    let mut out = vec![0.0; 3 * n_cases];
    for k in 0..2000 {
        let gyro: Vec<f64> = (0..n_cases).flat_map(|c| gyro_of(c, k)).collect();
        bank.step(&gyro, &mut out);
        for c in 0..n_cases {
            let mut o = [0.0; 3];
            singles[c].step(&gyro[3 * c..3 * c + 3], &mut o);
            assert_eq!(&out[3 * c..3 * c + 3], &o, "case {c} step {k}");
            for a in 0..3 {
                let ax = &d.axes[a];
                let y = gyro[3 * c + a];
                let v = (&ax.cd * &xs[c][a])[(0, 0)] + ax.dd[(0, 0)] * y;
                xs[c][a] = &ax.ad * &xs[c][a] + &ax.bd * y;
                assert!(
                    (o[a] + v).abs() <= 1e-12 * v.abs().max(1e-6),
                    "case {c} axis {a} step {k}: {} vs {}",
                    o[a],
                    -v
                );
            }
        }
    }
    bank.reset();
    assert!(bank.state().iter().all(|&x| x == 0.0));
}

#[test]
fn bad_designs_are_refused_naming_the_field() {
    let place_of =
        |p: AcsParams, inertia: Option<[f64; 3]>| match AcsDesign::new(&p, inertia, "s.toml") {
            Err(Error::Input { place, what }) => (place, what),
            other => panic!("expected an input error, got {other:?}"),
        };
    let mut p = AcsParams::default();
    p.filter.corner_hz = [0.09, 0.25];
    assert_eq!(place_of(p, Some(INERTIA)).0, "s.toml: acs.filter.corner_hz");
    // 0.085 Hz cannot be reached with a stable loop behind a 0.09/0.12 Hz filter.
    let p = AcsParams {
        bandwidth_hz: 0.085,
        ..AcsParams::default()
    };
    let (place, what) = place_of(p, Some(INERTIA));
    assert_eq!(place, "s.toml: acs.bandwidth_hz");
    assert!(what.contains("unstable"), "{what}");
    // 0.08 Hz is stable, but with 1.9 deg of phase margin: refused on the margins.
    let p = AcsParams {
        bandwidth_hz: 0.08,
        ..AcsParams::default()
    };
    let (place, what) = place_of(p, Some(INERTIA));
    assert_eq!(place, "s.toml: acs.bandwidth_hz");
    assert!(what.contains("phase margin"), "{what}");
    // ... and 0.06 Hz (PM 36.6 deg, GM +7.2 / -12.8 dB) is accepted.
    let p = AcsParams {
        bandwidth_hz: 0.06,
        ..AcsParams::default()
    };
    assert!(AcsDesign::new(&p, Some(INERTIA), "s").is_ok());
    let p = AcsParams {
        min_gain_margin_db: -1.0,
        ..AcsParams::default()
    };
    assert_eq!(
        place_of(p, Some(INERTIA)).0,
        "s.toml: acs.min_gain_margin_db"
    );
    let p = AcsParams {
        rate_hz: 1.0,
        ..AcsParams::default()
    };
    assert_eq!(place_of(p, Some(INERTIA)).0, "s.toml: acs.rate_hz");
    assert_eq!(
        place_of(AcsParams::default(), None).0,
        "s.toml: acs.inertia"
    );
    let p = AcsParams {
        inertia: Some([1.0, -2.0, 3.0]),
        ..AcsParams::default()
    };
    assert_eq!(place_of(p, None).0, "s.toml: acs.inertia");
    let p = AcsParams {
        lead_ratio: 0.5,
        ..AcsParams::default()
    };
    assert_eq!(place_of(p, Some(INERTIA)).0, "s.toml: acs.lead_ratio");
    let p = AcsParams {
        bandwidth_hz: f64::NAN,
        ..AcsParams::default()
    };
    assert_eq!(place_of(p, Some(INERTIA)).0, "s.toml: acs.bandwidth_hz");
    // The inertia of the table wins over the model's.
    let p = AcsParams {
        inertia: Some([1.0e3, 2.0e3, 3.0e3]),
        ..AcsParams::default()
    };
    assert_eq!(
        AcsDesign::new(&p, Some(INERTIA), "s").unwrap().axes[2].inertia,
        3.0e3
    );
}

#[test]
fn acs_table_parses_with_defaults_and_rejects_unknown_fields() {
    #[derive(serde::Deserialize)]
    struct Scenario {
        acs: AcsParams,
    }
    let s: Scenario =
        toml::from_str("[acs]\nrate_hz = 20.0\n[acs.filter]\nzeta = [0.6, 0.4]\n").unwrap();
    assert_eq!(s.acs.rate_hz, 20.0);
    assert_eq!(s.acs.bandwidth_hz, 0.03);
    assert_eq!(s.acs.filter.zeta, [0.6, 0.4]);
    assert_eq!(s.acs.filter.corner_hz, [0.09, 0.12]);
    assert!(s.acs.inertia.is_none());
    assert!(toml::from_str::<Scenario>("[acs]\nbandwith_hz = 0.03\n").is_err());
    let p = AcsParams::default();
    assert_eq!(p.steps_per_sample(0.01, "s").unwrap(), 10);
    assert!(p.steps_per_sample(0.03, "s").is_err());
}

#[test]
fn plant_from_model_takes_inertias_and_flexible_modes() {
    use crate::model::{Dof, ModalModel};
    let dof = |n: &str| Dof {
        name: n.into(),
        unit: "rad".into(),
        description: String::new(),
    };
    // Three rigid rotations (phi = 1/sqrt(I) at both gyro and wheel) and one array mode.
    let phi_r: Vec<f64> = INERTIA.iter().map(|i| 1.0 / i.sqrt()).collect();
    let n = 4;
    let mut phi_in = DMatrix::zeros(3, n);
    let mut phi_out = DMatrix::zeros(4, n);
    for a in 0..3 {
        phi_in[(a, a)] = phi_r[a];
        phi_out[(a, a)] = phi_r[a];
    }
    let m = array_mode(1.0, [0.3, 0.1, 0.3]);
    for a in 0..3 {
        phi_in[(a, 3)] = m.wheel[a];
        phi_out[(a, 3)] = m.gyro[a];
    }
    phi_out[(3, 3)] = 7.0; // an instrument DOF the ACS does not read
    let model = ModalModel {
        name: "toy".into(),
        omega: vec![0.0, 0.0, 0.0, m.omega],
        zeta: vec![0.0, 0.0, 0.0, m.zeta],
        inputs: vec![dof("rw_x"), dof("rw_y"), dof("rw_z")],
        outputs: vec![dof("nav_rx"), dof("nav_ry"), dof("nav_rz"), dof("ceres")],
        phi_in,
        phi_out,
    };
    let plant = AcsPlant::from_model(
        &model,
        ["nav_rx", "nav_ry", "nav_rz"],
        ["rw_x", "rw_y", "rw_z"],
        100.0,
        "m",
    )
    .unwrap();
    for (got, want) in plant.inertia.iter().zip(INERTIA) {
        assert!((got / want - 1.0).abs() < 1e-12);
    }
    assert_eq!(plant.flex, vec![m]);
    assert!(AcsPlant::from_model(
        &model,
        ["nav_rx", "nav_ry", "nav_rz"],
        ["rw_x", "rw_y", "rw_z"],
        0.1,
        "m"
    )
    .unwrap()
    .flex
    .is_empty());
    match AcsPlant::from_model(
        &model,
        ["nav_rx", "nope", "nav_rz"],
        ["rw_x", "rw_y", "rw_z"],
        1.0,
        "m",
    ) {
        Err(Error::Input { place, .. }) => assert_eq!(place, "m: acs.gyro"),
        other => panic!("{other:?}"),
    }
    // The whole chain: design from the model's inertias, refuse nothing, report.
    let d = AcsDesign::new(&AcsParams::default(), Some(plant.inertia), "m").unwrap();
    let text = info_text(&d, &plant.flex);
    assert!(
        text.contains("STABLE") && text.contains("0.208 Hz array mode"),
        "{text}"
    );
}
