//! CPU twin of `shaders/modal_step.wgsl`: one chunk of steps for one case.
//!
//! Written to read like the shader, loop for loop. The shader's workgroup is one case and
//! its invocations share the modes; here one call is one case and the mode loops are
//! explicit:
//! * prologue: each mode's state and its modal force at the chunk's first sample (the
//!   shader's registers `q`, `v`, `f0`);
//! * per step, for each mode: the force at the end of the step, the exact update in
//!   increment form, the acceleration, and the end force carried forward as the next
//!   step's start force (each sample is projected once);
//! * per step, for each output row: the sum over modes, in mode order (the shader reduces
//!   in workgroup memory or with subgroup operations, in another order);
//! * epilogue: the states written back.
//!
//! Everything is f64. This is the reference every other backend is validated against, so
//! it favours clarity over speed.

use crate::backend::coef::{self, COUNT};
use crate::backend::Quantity;

/// Modal force of mode `i` at one input sample `u`: `f = sum_j phi_in[j, i] u_j`.
fn modal_force(phi_in: &[f64], n: usize, i: usize, u: &[f64]) -> f64 {
    let mut f = 0.0;
    for (j, &uj) in u.iter().enumerate() {
        f += phi_in[j * n + i] * uj;
    }
    f
}

/// Advances one case by `steps` steps.
///
/// * `coefs`: `[N]` packed coefficients ([`coef`]); `state`: `[N]` of `(q, q')`.
/// * `phi_in`: `[m][N]`; `phi_out`: `[p][N]`; `quantities`: `[p]`.
/// * `inputs`: `[steps + 1][m]`; `outputs`: `[steps][p]`, overwritten.
#[allow(clippy::too_many_arguments)]
pub fn modal_step(
    coefs: &[[f64; COUNT]],
    state: &mut [[f64; 2]],
    phi_in: &[f64],
    phi_out: &[f64],
    quantities: &[Quantity],
    inputs: &[f64],
    outputs: &mut [f64],
    steps: usize,
) {
    let n = coefs.len();
    let m = phi_in.len().checked_div(n).unwrap_or(0);
    let p = quantities.len();
    let sample = |s: usize| &inputs[s * m..(s + 1) * m];

    let mut q: Vec<f64> = state.iter().map(|x| x[0]).collect();
    let mut v: Vec<f64> = state.iter().map(|x| x[1]).collect();
    let mut a = vec![0.0; n];
    let mut f0: Vec<f64> = (0..n)
        .map(|i| modal_force(phi_in, n, i, sample(0)))
        .collect();

    for k in 0..steps {
        for i in 0..n {
            // Force at the end of the step.
            let f1 = modal_force(phi_in, n, i, sample(k + 1));
            // Exact update in increment form: x += E x + G0 f0 + G1 f1.
            let c = &coefs[i];
            let dq = c[coef::E11] * q[i]
                + c[coef::E12] * v[i]
                + c[coef::G0Q] * f0[i]
                + c[coef::G1Q] * f1;
            let dv = c[coef::E21] * q[i]
                + c[coef::E22] * v[i]
                + c[coef::G0V] * f0[i]
                + c[coef::G1V] * f1;
            q[i] += dq;
            v[i] += dv;
            a[i] = f1 - c[coef::TWO_ZETA_OMEGA] * v[i] - c[coef::OMEGA_SQ] * q[i];
            f0[i] = f1;
        }
        // Outputs: sum over modes of phi_out[r, i] times q, q' or q''.
        for (r, quantity) in quantities.iter().enumerate() {
            let x = match quantity {
                Quantity::Displacement => &q,
                Quantity::Velocity => &v,
                Quantity::Acceleration => &a,
            };
            let mut y = 0.0;
            for i in 0..n {
                y += phi_out[r * n + i] * x[i];
            }
            outputs[k * p + r] = y;
        }
    }

    for (s, (&q, &v)) in state.iter_mut().zip(q.iter().zip(&v)) {
        *s = [q, v];
    }
}
