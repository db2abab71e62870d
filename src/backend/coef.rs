//! The per-mode coefficients every backend uploads: one definition of their count, their
//! order and how they are computed.
//!
//! A mode's `COUNT` reals are the exact step in increment form (`E = F - I`, then `G0`,
//! `G1`) and the two constants of the acceleration output, at the indices below.
//! `shaders/modal_step.wgsl` declares the same count and indices (`NCOEF`, `C_E11`, ...):
//! the tests of [`crate::backend::gpu::contract`] reflect the shader with naga and fail when
//! the two disagree.

use crate::discretize::StepCoefficients;

/// Reals per (case, mode).
pub const COUNT: usize = 10;

/// Index of `E[0][0]` (`q` row, `q` column of `F - I`).
pub const E11: usize = 0;
/// Index of `E[0][1]`.
pub const E12: usize = 1;
/// Index of `E[1][0]`.
pub const E21: usize = 2;
/// Index of `E[1][1]`.
pub const E22: usize = 3;
/// Index of `G0[0]` (start-of-step force into `q`).
pub const G0Q: usize = 4;
/// Index of `G0[1]` (start-of-step force into `q'`).
pub const G0V: usize = 5;
/// Index of `G1[0]` (end-of-step force into `q`).
pub const G1Q: usize = 6;
/// Index of `G1[1]` (end-of-step force into `q'`).
pub const G1V: usize = 7;
/// Index of `2 zeta omega` (acceleration output).
pub const TWO_ZETA_OMEGA: usize = 8;
/// Index of `omega^2` (acceleration output).
pub const OMEGA_SQ: usize = 9;

/// Every index with its name in the shader (`C_` + the name), in storage order.
pub const NAMES: [(&str, usize); COUNT] = [
    ("E11", E11),
    ("E12", E12),
    ("E21", E21),
    ("E22", E22),
    ("G0Q", G0Q),
    ("G0V", G0V),
    ("G1Q", G1Q),
    ("G1V", G1V),
    ("TWO_ZETA_OMEGA", TWO_ZETA_OMEGA),
    ("OMEGA_SQ", OMEGA_SQ),
];

/// The coefficients of one mode with circular frequency `omega` and damping ratio `zeta`
/// whose exact step is `step`, in f64 (each backend rounds them once to its precision).
pub fn pack(step: &StepCoefficients, omega: f64, zeta: f64) -> [f64; COUNT] {
    let mut c = [0.0; COUNT];
    c[E11] = step.e[0][0];
    c[E12] = step.e[0][1];
    c[E21] = step.e[1][0];
    c[E22] = step.e[1][1];
    c[G0Q] = step.g0[0];
    c[G0V] = step.g0[1];
    c[G1Q] = step.g1[0];
    c[G1V] = step.g1[1];
    c[TWO_ZETA_OMEGA] = 2.0 * zeta * omega;
    c[OMEGA_SQ] = omega * omega;
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretize::{discretize, Hold};

    #[test]
    fn every_slot_is_filled_once_and_in_order() {
        // Indices are a permutation of 0..COUNT, listed in storage order.
        for (i, (_, at)) in NAMES.iter().enumerate() {
            assert_eq!(*at, i);
        }
        let (w, z) = (7.0, 0.03);
        let s = discretize(w, z, 1e-3, Hold::FirstOrder);
        let c = pack(&s, w, z);
        let want = [
            s.e[0][0],
            s.e[0][1],
            s.e[1][0],
            s.e[1][1],
            s.g0[0],
            s.g0[1],
            s.g1[0],
            s.g1[1],
            2.0 * z * w,
            w * w,
        ];
        assert_eq!(c, want);
    }
}
