//! The floating-point element type of the fast CPU backend: `f32` or `f64`.
//!
//! Coefficients are always computed in f64 ([`crate::backend::BatchSpec`] via
//! `packed_case_coefficients`) and converted once; only the per-step arithmetic runs
//! in `T`.

use std::ops::{Add, Mul, Neg, Sub};

/// A float the kernel can run in. Implemented for `f32` and `f64` only.
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialEq
    + std::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + 'static
{
    /// Additive identity.
    const ZERO: Self;
    /// Rounds an f64 to this type (round to nearest).
    fn from_f64(x: f64) -> Self;
    /// Widens (or copies) to f64, exactly.
    fn to_f64(self) -> f64;
    /// `self * a + b` with one rounding (the hardware FMA where the caller enables it).
    fn mul_add(self, a: Self, b: Self) -> Self;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f32::mul_add(self, a, b)
    }
}
