//! Test and benchmark models: deterministic batches of every shape the backends must handle,
//! and the EOS-shaped workload of `mmcsim bench`.
//!
//! Everything random here draws from [`Stream`] (the crate's one SplitMix64, in
//! [`crate::study::sampling`]) started from a fixed seed, so every run, backend and machine
//! sees the same numbers. The library's tests, the integration tests (`tests/`) and the
//! benchmarks (`benches/`) all build their models here rather than each with its own generator.

use std::f64::consts::PI;

use crate::backend::{BatchSpec, Quantity, Shapes};
use crate::discretize::Hold;
use crate::study::sampling::Stream;

/// A fixture generator: the SplitMix64 [`Stream`] whose state starts at `seed`.
pub fn stream(seed: u64) -> Stream {
    Stream::from_state(seed)
}

/// A uniform number in `(-1, 1)`.
pub fn sym(rng: &mut Stream) -> f64 {
    2.0 * rng.uniform() - 1.0
}

/// `n` uniform numbers in `(-1, 1)`.
pub fn sym_vec(rng: &mut Stream, n: usize) -> Vec<f64> {
    (0..n).map(|_| sym(rng)).collect()
}

/// A uniform number in `(lo, hi)`.
pub fn between(rng: &mut Stream, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.uniform()
}

/// How the modes of a [`RandomBatch`] are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModeMix {
    /// Every regime the exact step distinguishes, one in six each: rigid (`omega = 0`), slow
    /// and undamped (0.2-0.4 Hz), above the step's series branch (`omega h` 1.9-3.8), over- and
    /// critically damped (`zeta` 1-2), and lightly damped up to 100 Hz (the rest).
    Regimes,
    /// A structure: the first `rigid` modes of each case rigid, the others log-uniform in
    /// `hz` (Hz) with damping ratios uniform in `zeta`.
    Structural {
        /// Rigid modes per case.
        rigid: usize,
        /// Frequency range of the flexible modes, Hz.
        hz: (f64, f64),
        /// Damping range of the flexible modes.
        zeta: (f64, f64),
    },
}

/// A random batch: its sizes and what is drawn; [`RandomBatch::spec`] draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomBatch {
    /// Cases `B`.
    pub cases: usize,
    /// Modes `N`.
    pub modes: usize,
    /// Input channels `m`.
    pub inputs: usize,
    /// What each output row reads (`p` rows).
    pub quantities: Vec<Quantity>,
    /// Input interpolation.
    pub hold: Hold,
    /// Time step, s.
    pub dt: f64,
    /// Input shapes per case (else shared).
    pub per_case_in: bool,
    /// Output shapes per case (else shared).
    pub per_case_out: bool,
    /// How frequencies and damping are drawn (per case and mode).
    pub mix: ModeMix,
}

impl RandomBatch {
    /// `cases x modes`, `inputs` channels, `outputs` rows cycling through displacement,
    /// velocity and acceleration, FOH, `h = 1 ms`, shared shapes, [`ModeMix::Regimes`].
    pub fn new(cases: usize, modes: usize, inputs: usize, outputs: usize) -> Self {
        const CYCLE: [Quantity; 3] = [
            Quantity::Displacement,
            Quantity::Velocity,
            Quantity::Acceleration,
        ];
        Self {
            cases,
            modes,
            inputs,
            quantities: (0..outputs).map(|r| CYCLE[r % 3]).collect(),
            hold: Hold::FirstOrder,
            dt: 1e-3,
            per_case_in: false,
            per_case_out: false,
            mix: ModeMix::Regimes,
        }
    }

    /// The same with `hold`.
    pub fn hold(self, hold: Hold) -> Self {
        Self { hold, ..self }
    }

    /// The same with per-case input and/or output shapes.
    pub fn per_case(self, input: bool, output: bool) -> Self {
        Self {
            per_case_in: input,
            per_case_out: output,
            ..self
        }
    }

    /// The same with modes drawn by `mix`.
    pub fn mix(self, mix: ModeMix) -> Self {
        Self { mix, ..self }
    }

    /// The same with output rows reading `quantities`.
    pub fn quantities(self, quantities: &[Quantity]) -> Self {
        Self {
            quantities: quantities.to_vec(),
            ..self
        }
    }

    /// Draws the batch: frequencies and damping per case and mode by the `mix` field, then
    /// the shapes uniform in `(-1, 1)`.
    pub fn spec(&self, rng: &mut Stream) -> BatchSpec {
        let (b, n, m, p) = (self.cases, self.modes, self.inputs, self.quantities.len());
        let mut omega = Vec::with_capacity(b * n);
        let mut zeta = Vec::with_capacity(b * n);
        for i in 0..b * n {
            let (w, z) = self.draw_mode(rng, i % n);
            omega.push(w);
            zeta.push(z);
        }
        let mut shapes = |rows: usize, per_case: bool| {
            if per_case {
                Shapes::PerCase(sym_vec(rng, b * rows * n))
            } else {
                Shapes::Shared(sym_vec(rng, rows * n))
            }
        };
        let phi_in = shapes(m, self.per_case_in);
        let phi_out = shapes(p, self.per_case_out);
        BatchSpec {
            dt: self.dt,
            hold: self.hold,
            n_cases: b,
            n_modes: n,
            n_inputs: m,
            omega,
            zeta,
            phi_in,
            phi_out,
            quantities: self.quantities.clone(),
        }
    }

    /// `(omega, zeta)` of mode `mode` of a case.
    fn draw_mode(&self, rng: &mut Stream, mode: usize) -> (f64, f64) {
        match self.mix {
            ModeMix::Regimes => match rng.below(6) {
                0 => (0.0, 0.0),
                1 => (2.0 * PI * 0.2 * (1.0 + rng.uniform()), 0.0),
                2 => (
                    2.0 * PI * 300.0 * (1.0 + rng.uniform()),
                    0.02 * rng.uniform(),
                ),
                3 => (50.0 * rng.uniform(), 1.0 + rng.uniform()),
                _ => (2.0 * PI * 100.0 * rng.uniform(), 0.05 * rng.uniform()),
            },
            ModeMix::Structural { rigid, hz, zeta } => {
                if mode < rigid {
                    (0.0, 0.0)
                } else {
                    let f = hz.0 * (hz.1 / hz.0).powf(rng.uniform());
                    (2.0 * PI * f, between(rng, zeta.0, zeta.1))
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The EOS-shaped workload of `mmcsim bench`.

/// Time step of the EOS-shaped workload, s.
pub const EOS_DT: f64 = 1e-3;
/// Steps per ACS sample of the EOS-shaped workload (10 Hz at 1 ms).
pub const EOS_CONTROL_STEPS: usize = 100;
/// Input channels of the EOS-shaped workload: 3 disturbances, 2 gimbal torques, 3 wheel torques.
pub const EOS_INPUTS: usize = 8;
/// Output rows of the EOS-shaped workload: LOS roll, LOS yaw, gyro roll, pitch, yaw.
pub const EOS_OUTPUTS: usize = 5;
/// First wheel-torque input channel of the EOS-shaped workload (roll, pitch, yaw follow).
pub const EOS_WHEEL0: usize = 5;
/// First gyro output row of the EOS-shaped workload.
pub const EOS_GYRO0: usize = 2;
/// Rigid inertias of an EOS A-1 class spacecraft, kg m^2 (as in the ACS tests).
pub const EOS_INERTIA: [f64; 3] = [1.5e4, 4.0e4, 4.5e4];

/// The synthetic EOS-shaped batch: `cases x modes`, 8 FOH inputs, 5 displacement rows.
///
/// Modes 0-2 are rigid translations (seen by no row), 3-5 rigid rotations with mass-normalised
/// shapes `1/sqrt(I_a)` at wheel `a`, gyro `a` and (roll, yaw) the LOS rows, so the ACS sees
/// `1/(I s^2)`. Flexible modes are log-uniform in 0.5-150 Hz, each case perturbed by up to 1 %,
/// `zeta = 0.0015`; their wheel and gyro shapes are scaled so that the summed participation
/// `I phi^2` stays near 0.17 (well above the ACS filter's corners, the loop stays stable).
pub fn eos_like_spec(cases: usize, modes: usize) -> BatchSpec {
    let mut r = stream(0x5EED_0E05_A1A1_0655);
    let n_flex = modes.saturating_sub(6).max(1) as f64;
    let base_hz: Vec<f64> = (0..modes)
        .map(|i| {
            if i < 6 {
                0.0
            } else {
                0.5 * (150.0f64 / 0.5).powf(r.uniform())
            }
        })
        .collect();
    let mut omega = Vec::with_capacity(cases * modes);
    let mut zeta = Vec::with_capacity(cases * modes);
    for _ in 0..cases {
        for &f in &base_hz {
            omega.push(2.0 * PI * f * (1.0 + 0.01 * sym(&mut r)));
            zeta.push(if f == 0.0 { 0.0 } else { 0.0015 });
        }
    }
    let (wheel, gyro) = (EOS_WHEEL0, EOS_GYRO0);
    let mut phi_in = vec![0.0; EOS_INPUTS * modes];
    let mut phi_out = vec![0.0; EOS_OUTPUTS * modes];
    for i in 3..modes {
        if i < 6 {
            let a = i - 3;
            let s = 1.0 / EOS_INERTIA[a].sqrt();
            phi_in[(wheel + a) * modes + i] = s;
            phi_in[a * modes + i] = s; // disturbance torque about axis a
            phi_out[(gyro + a) * modes + i] = s;
            if a != 1 {
                phi_out[(a / 2) * modes + i] = s; // LOS roll <- roll, LOS yaw <- yaw
            }
            continue;
        }
        for a in 0..3 {
            let s = (0.5 / (n_flex * EOS_INERTIA[a])).sqrt();
            phi_in[(wheel + a) * modes + i] = s * sym(&mut r);
            phi_in[a * modes + i] = s * sym(&mut r);
            phi_out[(gyro + a) * modes + i] = s * sym(&mut r);
        }
        let s = (0.5 / (n_flex * EOS_INERTIA[0])).sqrt();
        for ch in 3..5 {
            phi_in[ch * modes + i] = s * sym(&mut r);
        }
        for row in 0..2 {
            phi_out[row * modes + i] = s * sym(&mut r);
        }
    }
    BatchSpec {
        dt: EOS_DT,
        hold: Hold::FirstOrder,
        n_cases: cases,
        n_modes: modes,
        n_inputs: EOS_INPUTS,
        omega,
        zeta,
        phi_in: Shapes::Shared(phi_in),
        phi_out: Shapes::Shared(phi_out),
        quantities: vec![Quantity::Displacement; EOS_OUTPUTS],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigid_rotations_give_the_acs_the_inertias() {
        // The ACS design assumes 1/(I s^2) per axis: the rigid compliance gyro x wheel must be 1/I.
        let s = eos_like_spec(1, 40);
        let (Shapes::Shared(pi), Shapes::Shared(po)) = (&s.phi_in, &s.phi_out) else {
            panic!("shared shapes expected");
        };
        for a in 0..3 {
            let c: f64 = (0..6)
                .map(|i| pi[(EOS_WHEEL0 + a) * 40 + i] * po[(EOS_GYRO0 + a) * 40 + i])
                .sum();
            assert!((c * EOS_INERTIA[a] - 1.0).abs() < 1e-12, "axis {a}: {c}");
        }
        s.validate().unwrap();
        assert!(s.omega.iter().all(|w| *w <= 2.0 * PI * 151.5));
    }

    #[test]
    fn random_batches_are_valid_reproducible_and_cover_every_regime() {
        let shape = RandomBatch::new(3, 40, 2, 4).per_case(true, false);
        let a = shape.spec(&mut stream(1));
        a.validate().unwrap();
        assert_eq!(a, shape.spec(&mut stream(1)));
        assert_ne!(a, shape.spec(&mut stream(2)));
        assert!(a.phi_in.is_per_case() && !a.phi_out.is_per_case());
        let h = a.dt;
        let has =
            |f: &dyn Fn(f64, f64) -> bool| a.omega.iter().zip(&a.zeta).any(|(&w, &z)| f(w, z));
        assert!(has(&|w, _| w == 0.0), "rigid");
        assert!(has(&|w, z| w > 0.0 && w < 3.0 && z == 0.0), "slow undamped");
        assert!(has(&|w, _| w * h > 1.0), "omega h > 1");
        assert!(has(&|_, z| z >= 1.0), "overdamped");
        let s = RandomBatch::new(2, 10, 1, 1)
            .mix(ModeMix::Structural {
                rigid: 3,
                hz: (1.0, 10.0),
                zeta: (0.01, 0.02),
            })
            .spec(&mut stream(3));
        for (i, (&w, &z)) in s.omega.iter().zip(&s.zeta).enumerate() {
            if i % 10 < 3 {
                assert_eq!((w, z), (0.0, 0.0));
            } else {
                assert!((2.0 * PI..=20.0 * PI).contains(&w) && (0.01..=0.02).contains(&z));
            }
        }
    }
}
