//! The generic inner kernel: one time tile of one case, every mode.
//!
//! Modes are grouped in lanes of `L` (a lane group is one or two SIMD registers
//! wide); every per-mode quantity is an `[T; L]` array, and each arithmetic
//! line is a loop over `0..L` that LLVM unrolls and turns into vector
//! instructions. The function is `#[inline(always)]` so that each
//! `#[target_feature]` wrapper in [`super::isa`] compiles its own copy with
//! that instruction set.
//!
//! Time blocking: for one lane group the loop runs every step of the tile, so
//! the group's state, its [`coef::COUNT`] coefficients and its shape rows stay in
//! registers or L1; the modal force at the end of step `k` is kept as the force
//! at the start of step `k + 1` (computed once per sample). Outputs are summed
//! lane-wise into `yacc[step][row]` (one `[T; L]` per output row and step) in
//! lane-group order; the caller adds the `L` lanes in lane order. The summation
//! order is thus fixed by the layout alone, never by the thread count.

use super::lanes::Lanes;
use super::real::Real;
use crate::backend::coef;

/// Coefficient rows per lane group, in [`coef`] order (`E11, E12, E21, E22, G0q, G0v,
/// G1q, G1v, -2 zeta omega, -omega^2`: the last two stored negated).
pub const N_COEF: usize = coef::COUNT;

/// Sizes of one batch, as the kernel sees them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Lane groups per case (`ceil(n_modes / L)`; padding modes are all zero).
    pub groups: usize,
    /// Input channels `m`.
    pub m: usize,
    /// Output rows reading displacement (stored first).
    pub nd: usize,
    /// Output rows reading velocity (stored next).
    pub nv: usize,
    /// Output rows reading acceleration (stored last).
    pub na: usize,
}

impl Dims {
    /// Output rows `p`.
    pub fn p(&self) -> usize {
        self.nd + self.nv + self.na
    }

    /// Shape rows per lane group: `m` input rows then `p` output rows.
    pub fn shape_rows(&self) -> usize {
        self.m + self.p()
    }
}

/// The modal force of one lane group, `f[l] = sum_j phi_in[j][l] u[j]`, in channel order.
#[inline(always)]
fn force<T: Real, const L: usize, V: Lanes<T, L>>(phi_in: &[[T; L]], u: &[T]) -> V {
    let mut f = V::zero();
    for (ph, &uj) in phi_in.iter().zip(u) {
        f = V::fma(V::load(ph), V::splat(uj), f);
    }
    f
}

/// `y += phi * x` for each output row `y` and its shape row `phi`.
#[inline(always)]
fn accumulate<T: Real, const L: usize, V: Lanes<T, L>>(y: &mut [[T; L]], phi: &[[T; L]], x: V) {
    for (yr, ph) in y.iter_mut().zip(phi) {
        V::fma(V::load(ph), x, V::load(yr)).store(yr);
    }
}

/// Advances one case by `steps` steps (one time tile).
///
/// * `coef`: `[groups][N_COEF]` lane arrays; `shapes`: `[groups][m + p]` (input
///   rows, then output rows ordered displacement, velocity, acceleration).
/// * `state`: `[groups][2]` (`q`, `q'`), updated in place.
/// * `u`: `[steps + 1][m]` input samples of the tile.
/// * `yacc`: at least `[steps][p]` lane arrays, overwritten with the lane-wise output sums.
#[inline(always)]
pub fn tile<T: Real, const L: usize, V: Lanes<T, L>>(
    d: &Dims,
    coef: &[[T; L]],
    shapes: &[[T; L]],
    state: &mut [[T; L]],
    u: &[T],
    steps: usize,
    yacc: &mut [[T; L]],
) {
    let (m, p, rows) = (d.m, d.p(), d.shape_rows());
    let yacc = &mut yacc[..steps * p];
    yacc.fill([T::ZERO; L]);
    let u = &u[..(steps + 1) * m];
    for g in 0..d.groups {
        let c = &coef[g * N_COEF..(g + 1) * N_COEF];
        let ld = |at: usize| V::load(&c[at]);
        let (e11, e12, e21, e22) = (ld(coef::E11), ld(coef::E12), ld(coef::E21), ld(coef::E22));
        let (g0q, g0v, g1q, g1v) = (ld(coef::G0Q), ld(coef::G0V), ld(coef::G1Q), ld(coef::G1V));
        let (tzw, w2) = (ld(coef::TWO_ZETA_OMEGA), ld(coef::OMEGA_SQ));
        let sh = &shapes[g * rows..(g + 1) * rows];
        let (phi_in, phi_out) = sh.split_at(m);
        let (phi_d, rest) = phi_out.split_at(d.nd);
        let (phi_v, phi_a) = rest.split_at(d.nv);
        let st = &mut state[2 * g..2 * g + 2];
        let (mut q, mut v) = (V::load(&st[0]), V::load(&st[1]));
        // A tile (and so an `advance` call) starts from its own u_0: an input that
        // jumps at the chunk boundary is taken as given.
        let mut f0: V = force(phi_in, &u[..m]);
        for k in 0..steps {
            let f1: V = force(phi_in, &u[(k + 1) * m..(k + 2) * m]);
            // Exact update in increment form: x += E x + G0 f0 + G1 f1.
            let dq = V::fma(e11, q, V::fma(e12, v, V::fma(g0q, f0, V::mul(g1q, f1))));
            let dv = V::fma(e21, q, V::fma(e22, v, V::fma(g0v, f0, V::mul(g1v, f1))));
            q = V::add(q, dq);
            v = V::add(v, dv);
            let y = &mut yacc[k * p..(k + 1) * p];
            let (yd, rest) = y.split_at_mut(d.nd);
            let (yv, ya) = rest.split_at_mut(d.nv);
            accumulate(yd, phi_d, q);
            accumulate(yv, phi_v, v);
            if d.na > 0 {
                // q'' = f1 - 2 zeta omega q' - omega^2 q at the end of the step
                // (the last two coefficient rows are stored negated).
                accumulate(ya, phi_a, V::fma(w2, q, V::fma(tzw, v, f1)));
            }
            f0 = f1;
        }
        q.store(&mut st[0]);
        v.store(&mut st[1]);
    }
}

/// A batch shape: input channels and displacement, velocity and acceleration rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Input channels `m`.
    pub m: usize,
    /// Displacement rows.
    pub nd: usize,
    /// Velocity rows.
    pub nv: usize,
    /// Acceleration rows.
    pub na: usize,
}

impl Dims {
    /// The shape of these dims (everything but the lane groups).
    pub fn shape(&self) -> Shape {
        Shape {
            m: self.m,
            nd: self.nd,
            nv: self.nv,
            na: self.na,
        }
    }
}

/// `mmcsim bench`'s shape, the EOS A-1 truth model as the bench drives it: 8 inputs (3
/// disturbance, 2 gimbal, 3 wheel torques), 5 displacement rows (LOS roll and yaw, 3 gyros).
pub const BENCH: Shape = Shape {
    m: 8,
    nd: 5,
    nv: 0,
    na: 0,
};
/// The MMC pipeline's truth batch on the EOS A-1 scenarios (`mmc::pipeline::truth`) beside
/// a NAVBASE feedback case, without histories (`reproduce`'s MODIS-T batch): 8 inputs; LOS
/// and gyro displacement rows (5) and the feedback sensor's 2 acceleration rows. (Without a
/// feedback case the truth of a study has the [`BENCH`] shape; with histories, `mmcsim run`,
/// it adds the base and gimbal-angle rows and takes the generic kernel.)
pub const TRUTH: Shape = Shape {
    m: 8,
    nd: 5,
    nv: 0,
    na: 2,
};
/// The MMC pipeline's predictor batch on the EOS A-1 scenarios (`mmc::pipeline::predictor`):
/// 8 inputs; base acceleration (2 rows), gyro displacement (3), base velocity (2).
pub const PREDICTOR: Shape = Shape {
    m: 8,
    nd: 3,
    nv: 2,
    na: 2,
};

/// Lanes `h * H .. (h + 1) * H` of `a`.
#[inline(always)]
fn part<T, const L: usize, const H: usize>(a: &[T; L], h: usize) -> &[T; H] {
    a[h * H..(h + 1) * H].try_into().unwrap()
}

/// Lanes `h * H .. (h + 1) * H` of `a`, mutably.
#[inline(always)]
fn part_mut<T, const L: usize, const H: usize>(a: &mut [T; L], h: usize) -> &mut [T; H] {
    (&mut a[h * H..(h + 1) * H]).try_into().unwrap()
}

/// The modal force `sum_j phi_in[j] u[j]` of one lane part, in channel order (as [`force`]).
#[inline(always)]
fn force_fixed<T: Real, const H: usize, V: Lanes<T, H>, const M: usize>(
    phi_in: &[V; M],
    u: &[T],
) -> V {
    let uk: &[T; M] = u[..M].try_into().unwrap();
    let mut f = V::zero();
    for j in 0..M {
        f = V::fma(phi_in[j], V::splat(uk[j]), f);
    }
    f
}

/// Lanes part `h` of `a`, loaded.
#[inline(always)]
fn load_part<T: Real, const L: usize, const H: usize, V: Lanes<T, H>>(a: &[T; L], h: usize) -> V {
    V::load(part::<T, L, H>(a, h))
}

/// `y[r] += sum_i phi[i][r] * x[i]` on lanes part `h` of each row `y[r]`, the terms added
/// one after the other in `i` order (the order of the groups `i` stands for): the same
/// roundings as adding each group's term to the stored row in turn.
#[inline(always)]
fn accumulate_parts<
    T: Real,
    const L: usize,
    const H: usize,
    V: Lanes<T, H>,
    const R: usize,
    const G: usize,
>(
    y: &mut [[T; L]],
    phi: &[[V; R]; G],
    x: &[V; G],
    h: usize,
) {
    for (r, yr) in y[..R].iter_mut().enumerate() {
        let yr = part_mut::<T, L, H>(yr, h);
        let mut acc = V::load(yr);
        for i in 0..G {
            acc = V::fma(phi[i][r], x[i], acc);
        }
        acc.store(yr);
    }
}

/// Lane groups [`tile_fixed`] steps side by side.
///
/// Why: a group's state update is a chain of dependent FMAs (`v -> q -> v`, about 11
/// cycles a step at 4-cycle FMA latency) against about 10 cycles of FMA throughput for the
/// whole step: one group alone leaves the FMA pipes idle while the chain drains, two
/// interleave. Measured on AMD EPYC (Zen 3 class, AVX2), with the forces first (see
/// [`tile_fixed`]): 1.1x (f64) and 1.2-1.4x (f32) on the bench shape, 1.3-1.4x (f64) and 1.5x
/// (f32) on the truth shape (docs/benchmarks.md, issue 12); three groups gained nothing more.
pub const INTERLEAVE: usize = 2;

/// [`tile`] for exactly `M` inputs and `ND`, `NV`, `NA` displacement, velocity and
/// acceleration rows, with the same arithmetic in the same order, so the same bits.
///
/// Why: with the channel and row counts known at compile time the loops over them
/// unroll and a lane group's coefficients, input and output shape rows stay in
/// registers for the whole tile (as far as the vector registers go; the rest are read
/// from L1), instead of being reloaded every step (the generic kernel's loads competed
/// with its FMAs). A lane group of `L` lanes is stepped as `L / H` independent parts of
/// `H` lanes (one register each): lanes never mix.
///
/// Latency hiding, both without changing an operation or its order:
/// * the modal forces of every step of the tile are computed first, into a buffer (each a
///   chain of `M` FMAs that depends on no state, so all steps' chains overlap), and
/// * the state recurrence then steps [`INTERLEAVE`] lane groups at once, their output
///   terms added to each output row in group order ([`accumulate_parts`]).
///
/// Each output lane still gets its groups' terms in group order, each lane's state the
/// same FMAs, so each lane's numbers are those of [`tile`] (unit tests, every shape and
/// instruction set, both precisions).
///
/// The caller must pass dims of this shape (`d.m == M`, ...), and `H` dividing `L`.
#[inline(always)]
pub fn tile_fixed<
    T: Real,
    const L: usize,
    const H: usize,
    V: Lanes<T, H>,
    const M: usize,
    const ND: usize,
    const NV: usize,
    const NA: usize,
>(
    d: &Dims,
    coef: &[[T; L]],
    shapes: &[[T; L]],
    state: &mut [[T; L]],
    u: &[T],
    steps: usize,
    yacc: &mut [[T; L]],
) {
    const { assert!(H > 0 && L.is_multiple_of(H)) };
    debug_assert!(d.m == M && d.nd == ND && d.nv == NV && d.na == NA);
    let p = ND + NV + NA;
    let yacc = &mut yacc[..steps * p];
    yacc.fill([T::ZERO; L]);
    let t = Tile {
        coef,
        shapes,
        u: &u[..(steps + 1) * M],
        steps,
    };
    // `[step][group of the block]` forces of one lane part, reused by every block.
    let mut forces = vec![V::zero(); (steps + 1) * INTERLEAVE];
    let mut g = 0;
    // Blocks in group order (the last groups one by one): the output rows get the groups'
    // terms in group order.
    while g < d.groups {
        if d.groups - g >= INTERLEAVE {
            fixed_block::<T, L, H, V, M, ND, NV, NA, INTERLEAVE>(&t, g, state, yacc, &mut forces);
            g += INTERLEAVE;
        } else {
            fixed_block::<T, L, H, V, M, ND, NV, NA, 1>(&t, g, state, yacc, &mut forces);
            g += 1;
        }
    }
}

/// What every block of a [`tile_fixed`] call reads.
struct Tile<'a, T, const L: usize> {
    coef: &'a [[T; L]],
    shapes: &'a [[T; L]],
    /// `[steps + 1][M]` input samples.
    u: &'a [T],
    steps: usize,
}

/// Lane groups `g0 .. g0 + G` of a [`tile_fixed`] call, every lane part, every step: the
/// forces first into `forces` (`[step][G]`), then the recurrence of the `G` groups side by
/// side, their terms added to `yacc` in group order.
#[inline(always)]
fn fixed_block<
    T: Real,
    const L: usize,
    const H: usize,
    V: Lanes<T, H>,
    const M: usize,
    const ND: usize,
    const NV: usize,
    const NA: usize,
    const G: usize,
>(
    t: &Tile<'_, T, L>,
    g0: usize,
    state: &mut [[T; L]],
    yacc: &mut [[T; L]],
    forces: &mut [V],
) {
    let (p, steps) = (ND + NV + NA, t.steps);
    let rows = M + p;
    let forces = &mut forces[..(steps + 1) * G];
    // No closures here: a closure is its own function, without the target features of the
    // wrapper this is inlined into, and LLVM stopped inlining them once the kernel grew.
    for h in 0..L / H {
        let c: [&[[T; L]]; G] = std::array::from_fn(|i| &t.coef[(g0 + i) * N_COEF..]);
        let sh: [&[[T; L]]; G] = std::array::from_fn(|i| &t.shapes[(g0 + i) * rows..]);
        macro_rules! ld {
            ($a:expr) => {
                load_part::<T, L, H, V>($a, h)
            };
        }
        macro_rules! per_group {
            ($f:expr) => {
                std::array::from_fn::<_, G, _>($f)
            };
        }
        {
            let phi_in: [[V; M]; G] = per_group!(|i| std::array::from_fn(|j| ld!(&sh[i][j])));
            for (k, fk) in forces.chunks_exact_mut(G).enumerate() {
                for i in 0..G {
                    fk[i] = force_fixed::<T, H, V, M>(&phi_in[i], &t.u[k * M..]);
                }
            }
        }
        let e11: [V; G] = per_group!(|i| ld!(&c[i][coef::E11]));
        let e12: [V; G] = per_group!(|i| ld!(&c[i][coef::E12]));
        let e21: [V; G] = per_group!(|i| ld!(&c[i][coef::E21]));
        let e22: [V; G] = per_group!(|i| ld!(&c[i][coef::E22]));
        let g0q: [V; G] = per_group!(|i| ld!(&c[i][coef::G0Q]));
        let g0v: [V; G] = per_group!(|i| ld!(&c[i][coef::G0V]));
        let g1q: [V; G] = per_group!(|i| ld!(&c[i][coef::G1Q]));
        let g1v: [V; G] = per_group!(|i| ld!(&c[i][coef::G1V]));
        // The two acceleration coefficients only where there are acceleration rows.
        let tzw: [V; G] = per_group!(|i| match NA {
            0 => V::zero(),
            _ => ld!(&c[i][coef::TWO_ZETA_OMEGA]),
        });
        let w2: [V; G] = per_group!(|i| match NA {
            0 => V::zero(),
            _ => ld!(&c[i][coef::OMEGA_SQ]),
        });
        let phi_d: [[V; ND]; G] = per_group!(|i| std::array::from_fn(|r| ld!(&sh[i][M + r])));
        let phi_v: [[V; NV]; G] = per_group!(|i| std::array::from_fn(|r| ld!(&sh[i][M + ND + r])));
        let phi_a: [[V; NA]; G] =
            per_group!(|i| std::array::from_fn(|r| ld!(&sh[i][M + ND + NV + r])));
        let mut q: [V; G] = per_group!(|i| ld!(&state[2 * (g0 + i)]));
        let mut v: [V; G] = per_group!(|i| ld!(&state[2 * (g0 + i) + 1]));
        for k in 0..steps {
            let mut a = [V::zero(); G];
            for i in 0..G {
                let (f0, f1) = (forces[k * G + i], forces[(k + 1) * G + i]);
                // Exact update in increment form: x += E x + G0 f0 + G1 f1 (as in `tile`).
                let dq = V::fma(
                    e11[i],
                    q[i],
                    V::fma(e12[i], v[i], V::fma(g0q[i], f0, V::mul(g1q[i], f1))),
                );
                let dv = V::fma(
                    e21[i],
                    q[i],
                    V::fma(e22[i], v[i], V::fma(g0v[i], f0, V::mul(g1v[i], f1))),
                );
                q[i] = V::add(q[i], dq);
                v[i] = V::add(v[i], dv);
                if NA > 0 {
                    // q'' = f1 - 2 zeta omega q' - omega^2 q, as in `tile`.
                    a[i] = V::fma(w2[i], q[i], V::fma(tzw[i], v[i], f1));
                }
            }
            let y = &mut yacc[k * p..(k + 1) * p];
            let (yd, rest) = y.split_at_mut(ND);
            let (yv, ya) = rest.split_at_mut(NV);
            accumulate_parts::<T, L, H, V, ND, G>(yd, &phi_d, &q, h);
            accumulate_parts::<T, L, H, V, NV, G>(yv, &phi_v, &v, h);
            if NA > 0 {
                accumulate_parts::<T, L, H, V, NA, G>(ya, &phi_a, &a, h);
            }
        }
        for i in 0..G {
            q[i].store(part_mut::<T, L, H>(&mut state[2 * (g0 + i)], h));
            v[i].store(part_mut::<T, L, H>(&mut state[2 * (g0 + i) + 1], h));
        }
    }
}
