//! Instruction-set dispatch: which compiled copy of the kernel a batch runs.
//!
//! The crate is built for the default target (x86-64 with SSE2 only), so the
//! AVX2 and AVX-512 copies are compiled through `#[target_feature]` wrappers
//! around the one generic [`tile`] and chosen at run time with
//! `is_x86_feature_detected!`. Each wrapper fixes the lane count `L`: one
//! register (AVX-512 f32: 16; AVX2: 4 f64 / 8 f32; portable: 2 / 4, the 128-bit
//! width every SSE2 and NEON machine has), except AVX-512 f64, which steps two
//! registers (16 lanes) per group: measured 15-20% faster on Zen 4 (more
//! independent work per step), while two registers gained nothing for f32.

use super::kernel::{tile, tile_fixed, Dims, Shape, BENCH, PREDICTOR, TRUTH};
use super::lanes::Arr;

/// The instruction set a batch's kernel was compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// x86-64 AVX-512F with FMA: 512-bit vectors.
    Avx512,
    /// x86-64 AVX2 with FMA: 256-bit vectors.
    Avx2,
    /// Whatever the build target has (SSE2 on default x86-64, NEON on aarch64).
    Portable,
}

impl Isa {
    /// The best instruction set this CPU supports.
    pub fn detect() -> Isa {
        [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .find(|isa| isa.is_supported())
            .unwrap_or(Isa::Portable)
    }

    /// Whether this CPU can run the kernel compiled for `self`.
    pub fn is_supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx512 | Isa::Avx2 => false,
            Isa::Portable => true,
        }
    }

    /// Short name, shown in [`crate::backend::BackendInfo::device`].
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512f+fma",
            Isa::Avx2 => "avx2+fma",
            Isa::Portable => "portable",
        }
    }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A compiled copy of [`tile`] for one element type and lane count. Unsafe to
/// call: the CPU must support the copy's instruction set ([`Isa::is_supported`]).
pub type TileFn<T, const L: usize> =
    unsafe fn(&Dims, &[[T; L]], &[[T; L]], &mut [[T; L]], &[T], usize, &mut [[T; L]]);

/// Shapes with a specialised kernel per instruction set and element type.
pub const N_FIXED: usize = 3;

/// The compiled copies of one instruction set and element type: [`tile`] for any shape, and
/// [`tile_fixed`] for each shape that has its own ([`BENCH`], [`TRUTH`], [`PREDICTOR`]).
#[derive(Clone, Copy)]
pub struct Kernels<T, const L: usize> {
    /// Any channel and row counts.
    pub generic: TileFn<T, L>,
    /// The specialised copies, each with the shape it was compiled for.
    pub fixed: [(Shape, TileFn<T, L>); N_FIXED],
    /// Whether the specialised copies are used (false: the generic one for every shape).
    pub specialise: bool,
}

impl<T, const L: usize> Kernels<T, L> {
    /// These kernels, with the specialised copies used only if `specialise` is true.
    pub fn specialised(self, specialise: bool) -> Self {
        Self { specialise, ..self }
    }

    /// The specialised copy for `shape`, if it has one and they are used.
    pub fn specialised_for(&self, shape: Shape) -> Option<TileFn<T, L>> {
        self.fixed
            .iter()
            .find(|(s, _)| self.specialise && *s == shape)
            .map(|&(_, f)| f)
    }

    /// The kernel for `shape`: its specialised copy if it has one, else the generic one.
    pub fn for_shape(&self, shape: Shape) -> TileFn<T, L> {
        self.specialised_for(shape).unwrap_or(self.generic)
    }
}

/// Lanes per group of the AVX-512 f64 kernel.
pub const AVX512_F64: usize = 16;
/// Lanes per group of the AVX-512 f32 kernel.
pub const AVX512_F32: usize = 16;
/// Lanes per group of the AVX2 f64 kernel.
pub const AVX2_F64: usize = 4;
/// Lanes per group of the AVX2 f32 kernel.
pub const AVX2_F32: usize = 8;
/// Lanes per group of the portable f64 kernel.
pub const PORTABLE_F64: usize = 2;
/// Lanes per group of the portable f32 kernel.
pub const PORTABLE_F32: usize = 4;

/// Whether the portable copy may use fused multiply-adds: only where the build
/// target has them in hardware (otherwise `mul_add` is a slow library call).
pub(super) const PORTABLE_FUSED: bool = cfg!(any(target_arch = "aarch64", target_feature = "fma"));

/// One [`tile_fixed`] copy for `$shape`, compiled with the attributes given.
macro_rules! fixed_copy {
    (#[cfg($cfg:meta)] $(#[target_feature($tf:meta)])? $fixed:ident, $shape:ident, $t:ty, $l:expr, $h:expr, $vh:ty) => {
        #[cfg($cfg)]
        $(#[target_feature($tf)])?
        #[doc = concat!("[`tile_fixed`] (", stringify!($t), ", shape [`", stringify!($shape), "`]) compiled as `", stringify!($fixed), "`.")]
        pub fn $fixed(
            d: &Dims,
            coef: &[[$t; $l]],
            shapes: &[[$t; $l]],
            state: &mut [[$t; $l]],
            u: &[$t],
            steps: usize,
            yacc: &mut [[$t; $l]],
        ) {
            tile_fixed::<$t, $l, $h, $vh, { $shape.m }, { $shape.nd }, { $shape.nv }, { $shape.na }>(
                d, coef, shapes, state, u, steps, yacc,
            )
        }
    };
}

/// The generic copy, one specialised copy per shape ([`BENCH`], [`TRUTH`], [`PREDICTOR`]) and
/// the [`Kernels`] constant that holds them, for one instruction set and element type.
macro_rules! wrapper {
    (#[cfg($cfg:meta)] $(#[target_feature($tf:meta)])? $kernels:ident, $name:ident, [$bench:ident, $truth:ident, $predictor:ident], $t:ty, $l:expr, $v:ty, $h:expr, $vh:ty) => {
        #[cfg($cfg)]
        $(#[target_feature($tf)])?
        #[doc = concat!("[`tile`] for `", stringify!($t), "` compiled as `", stringify!($name), "`.")]
        pub fn $name(
            d: &Dims,
            coef: &[[$t; $l]],
            shapes: &[[$t; $l]],
            state: &mut [[$t; $l]],
            u: &[$t],
            steps: usize,
            yacc: &mut [[$t; $l]],
        ) {
            tile::<$t, $l, $v>(d, coef, shapes, state, u, steps, yacc)
        }

        fixed_copy!(#[cfg($cfg)] $(#[target_feature($tf)])? $bench, BENCH, $t, $l, $h, $vh);
        fixed_copy!(#[cfg($cfg)] $(#[target_feature($tf)])? $truth, TRUTH, $t, $l, $h, $vh);
        fixed_copy!(#[cfg($cfg)] $(#[target_feature($tf)])? $predictor, PREDICTOR, $t, $l, $h, $vh);

        #[cfg($cfg)]
        #[doc = concat!("Every compiled copy of `", stringify!($name), "`.")]
        pub const $kernels: Kernels<$t, $l> = Kernels {
            generic: $name,
            fixed: [(BENCH, $bench), (TRUTH, $truth), (PREDICTOR, $predictor)],
            specialise: true,
        };
    };
}

wrapper!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,fma")]
    KERNELS_AVX512_F64,
    tile_avx512_f64,
    [
        tile_avx512_f64_bench,
        tile_avx512_f64_truth,
        tile_avx512_f64_predictor
    ],
    f64,
    AVX512_F64,
    super::lanes::X2<std::arch::x86_64::__m512d>,
    8,
    std::arch::x86_64::__m512d
);
wrapper!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,fma")]
    KERNELS_AVX512_F32,
    tile_avx512_f32,
    [
        tile_avx512_f32_bench,
        tile_avx512_f32_truth,
        tile_avx512_f32_predictor
    ],
    f32,
    AVX512_F32,
    std::arch::x86_64::__m512,
    AVX512_F32,
    std::arch::x86_64::__m512
);
wrapper!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    KERNELS_AVX2_F64,
    tile_avx2_f64,
    [
        tile_avx2_f64_bench,
        tile_avx2_f64_truth,
        tile_avx2_f64_predictor
    ],
    f64,
    AVX2_F64,
    std::arch::x86_64::__m256d,
    AVX2_F64,
    std::arch::x86_64::__m256d
);
wrapper!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    KERNELS_AVX2_F32,
    tile_avx2_f32,
    [
        tile_avx2_f32_bench,
        tile_avx2_f32_truth,
        tile_avx2_f32_predictor
    ],
    f32,
    AVX2_F32,
    std::arch::x86_64::__m256,
    AVX2_F32,
    std::arch::x86_64::__m256
);
wrapper!(
    #[cfg(all())]
    KERNELS_PORTABLE_F64,
    tile_portable_f64,
    [tile_portable_f64_bench, tile_portable_f64_truth, tile_portable_f64_predictor],
    f64,
    PORTABLE_F64,
    Arr<f64, PORTABLE_F64, PORTABLE_FUSED>,
    PORTABLE_F64,
    Arr<f64, PORTABLE_F64, PORTABLE_FUSED>
);
wrapper!(
    #[cfg(all())]
    KERNELS_PORTABLE_F32,
    tile_portable_f32,
    [tile_portable_f32_bench, tile_portable_f32_truth, tile_portable_f32_predictor],
    f32,
    PORTABLE_F32,
    Arr<f32, PORTABLE_F32, PORTABLE_FUSED>,
    PORTABLE_F32,
    Arr<f32, PORTABLE_F32, PORTABLE_FUSED>
);
