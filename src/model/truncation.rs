//! Optional modal truncation with a static (residual-flexibility) correction.
//!
//! **An approximation, off unless asked for** (`mmcsim simulate --truncate-above HZ`).
//! A mode far above the frequency content of its forcing responds quasi-statically:
//! from `q'' + 2 zeta omega q' + omega^2 q = f`, `q ~ f / omega^2` once `omega` is well
//! above the forcing (the error of that is of order `(omega_f / omega)^2` and
//! `2 zeta omega_f / omega`). Truncating the modes above a cut-off `f_c` and adding their
//! static response to the displacement outputs,
//!
//! ```text
//! y = phi_out,kept q_kept + D u,   D = sum over dropped modes i of phi_out,i phi_in,i^T / omega_i^2
//! ```
//!
//! (the residual flexibility of the dropped modes), keeps the low-frequency displacement
//! of the full model while the integrator advances only the kept modes. The modal step
//! costs in proportion to the modes: cutting the EOS model at 40 Hz keeps 162 of 655,
//! and `mmcsim bench --modes 162` runs the closed loop 2.3 times faster than 655 modes
//! (the per-step ACS, input and jitter work stays). What is lost is the *dynamic* part of
//! the dropped modes: their resonances, which a scanning mirror's steps do excite (AMSU's
//! 31-36 Hz modes: cut at 10 Hz, its 1 s jitter at the CERES mount is 41 % low). Measure
//! the error against the full model for the disturbance at hand before trusting a
//! truncated run: docs/models.md has figures.
//! Only displacement outputs get the correction (a velocity output of a static
//! response is the derivative of the input, an acceleration output its second
//! derivative: not corrected, so truncated velocity or acceleration outputs simply lose
//! the dropped modes).

use nalgebra::DMatrix;

use super::ModalModel;
use crate::error::{Error, Result};

/// A model cut at a frequency: the kept modes and the static correction of the rest.
#[derive(Debug, Clone)]
pub struct Truncated {
    /// The model with only the modes at or below the cut-off, in their original order.
    pub model: ModalModel,
    /// Original (0-based) index of each kept mode.
    pub kept: Vec<usize>,
    /// `D`, `[n_out, n_in]`: the static displacement response of the dropped modes,
    /// `y += D u`.
    pub residual: DMatrix<f64>,
    /// The cut-off, Hz.
    pub cutoff_hz: f64,
}

/// Cuts `model` at `cutoff_hz`: modes with `omega <= 2 pi cutoff_hz` are kept, the others
/// replaced by their residual flexibility (module docs). `place` names the option in errors.
pub fn truncate(model: &ModalModel, cutoff_hz: f64, place: &str) -> Result<Truncated> {
    if !(cutoff_hz.is_finite() && cutoff_hz > 0.0) {
        return Err(Error::input(
            place,
            format!("must be a positive frequency in Hz, got {cutoff_hz}"),
        ));
    }
    let w_c = 2.0 * std::f64::consts::PI * cutoff_hz;
    let kept: Vec<usize> = (0..model.n_modes())
        .filter(|&i| model.omega[i] <= w_c)
        .collect();
    if kept.is_empty() {
        return Err(Error::input(
            place,
            format!(
                "{cutoff_hz} Hz is below every mode of the model (lowest {:.4} Hz): nothing would be integrated",
                model.omega.iter().cloned().fold(f64::INFINITY, f64::min)
                    / (2.0 * std::f64::consts::PI)
            ),
        ));
    }
    let (p, m) = (model.outputs.len(), model.inputs.len());
    let mut residual = DMatrix::zeros(p, m);
    for i in (0..model.n_modes()).filter(|i| !kept.contains(i)) {
        // omega_i > w_c > 0 here, so the division is safe.
        let w2 = model.omega[i] * model.omega[i];
        for r in 0..p {
            let a = model.phi_out[(r, i)] / w2;
            if a != 0.0 {
                for j in 0..m {
                    residual[(r, j)] += a * model.phi_in[(j, i)];
                }
            }
        }
    }
    let mut cut = model.subset(&kept);
    cut.name = format!(
        "{} (modes <= {cutoff_hz} Hz + static correction)",
        model.name
    );
    Ok(Truncated {
        model: cut,
        kept,
        residual,
        cutoff_hz,
    })
}

impl Truncated {
    /// Adds the static correction `D u` to one output sample `y` (`[n_out]`) for inputs `u` (`[n_in]`).
    pub fn correct(&self, u: &[f64], y: &mut [f64]) {
        for (r, yr) in y.iter_mut().enumerate() {
            *yr += (0..u.len())
                .map(|j| self.residual[(r, j)] * u[j])
                .sum::<f64>();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::reference::ReferenceBackend;
    use crate::backend::{Backend, BatchSpec, Quantity, Shapes};
    use crate::discretize::Hold;
    use crate::model::{row_major, Dof};
    use crate::sim::run_open_loop;

    fn dof(name: &str) -> Dof {
        Dof {
            name: name.into(),
            unit: "rad".into(),
            description: String::new(),
        }
    }

    /// Two modes: 1 Hz and 80 Hz, one input, one output.
    fn two_modes() -> ModalModel {
        ModalModel {
            name: "two".into(),
            omega: vec![
                2.0 * std::f64::consts::PI,
                2.0 * std::f64::consts::PI * 80.0,
            ],
            zeta: vec![0.01, 0.01],
            inputs: vec![dof("u")],
            outputs: vec![dof("y")],
            phi_in: DMatrix::from_row_slice(1, 2, &[0.3, 0.7]),
            phi_out: DMatrix::from_row_slice(1, 2, &[0.5, -0.4]),
        }
    }

    /// Displacement of `model` under `u(t)` sampled every `h` for `n` steps (reference backend).
    fn simulate(model: &ModalModel, u: &dyn Fn(f64) -> f64, h: f64, n: usize) -> Vec<f64> {
        let spec = BatchSpec {
            dt: h,
            hold: Hold::FirstOrder,
            n_cases: 1,
            n_modes: model.n_modes(),
            n_inputs: 1,
            omega: model.omega.clone(),
            zeta: model.zeta.clone(),
            phi_in: Shapes::Shared(row_major(&model.phi_in)),
            phi_out: Shapes::Shared(row_major(&model.phi_out)),
            quantities: vec![Quantity::Displacement],
        };
        let mut batch = ReferenceBackend::new().create_batch(&spec).unwrap();
        let mut y = Vec::new();
        run_open_loop(
            batch.as_mut(),
            n,
            500,
            |s0, k, buf| {
                for (s, b) in buf.iter_mut().enumerate().take(k + 1) {
                    *b = u((s0 + s) as f64 * h);
                }
            },
            &mut |_, _, out: &[f64]| {
                y.extend_from_slice(out);
                Ok(())
            },
            |_| {},
        )
        .unwrap();
        y
    }

    #[test]
    fn residual_is_the_static_flexibility_of_the_dropped_modes() {
        let m = two_modes();
        let t = truncate(&m, 10.0, "--truncate-above").unwrap();
        assert_eq!(t.kept, vec![0]);
        assert_eq!(t.model.n_modes(), 1);
        let w = m.omega[1];
        let want = -0.4 * 0.7 / (w * w);
        assert!((t.residual[(0, 0)] - want).abs() <= 1e-15 * want.abs());
    }

    #[test]
    fn static_correction_recovers_the_slow_response_of_a_high_mode() {
        // Slow forcing (0.5 Hz sine, well below both the 1 Hz and the 80 Hz mode): after
        // the start transient of the 80 Hz mode has decayed (zeta 0.01: e-folding 0.2 s),
        // the full response equals kept mode + D u up to the dropped mode's dynamic
        // amplification (0.5/80)^2 = 3.9e-5 in phase and its damping lag
        // 2 zeta 0.5/80 = 1.25e-4 in quadrature: 1.31e-4 of its static part (bound 1.5e-4);
        // without the correction the error is that whole part.
        let m = two_modes();
        let t = truncate(&m, 10.0, "x").unwrap();
        let (h, n) = (1e-3, 10_000);
        let u = |t: f64| (2.0 * std::f64::consts::PI * 0.5 * t).sin();
        let full = simulate(&m, &u, h, n);
        let kept = simulate(&t.model, &u, h, n);
        let static_part = t.residual[(0, 0)].abs();
        let (mut err_cut, mut err_corr) = (0.0f64, 0.0f64);
        for k in 5000..n {
            let mut y = [kept[k]];
            t.correct(&[u((k + 1) as f64 * h)], &mut y);
            err_corr = err_corr.max((y[0] - full[k]).abs());
            err_cut = err_cut.max((kept[k] - full[k]).abs());
        }
        assert!(
            err_cut > 0.9 * static_part,
            "{err_cut:e} vs {static_part:e}"
        );
        assert!(
            err_corr < 1.5e-4 * static_part,
            "{err_corr:e} vs {static_part:e}"
        );
    }

    #[test]
    fn bad_cutoffs_are_input_errors() {
        let m = two_modes();
        for f in [0.0, -1.0, f64::NAN] {
            let e = truncate(&m, f, "--truncate-above").unwrap_err().to_string();
            assert!(e.contains("--truncate-above"), "{e}");
        }
        let e = truncate(&m, 0.5, "--truncate-above")
            .unwrap_err()
            .to_string();
        assert!(e.contains("below every mode"), "{e}");
    }
}
