//! Seeded sampling for studies: per-case random streams, distributions by inverse CDF,
//! Latin hypercube and scrambled Sobol' designs.
//!
//! Every number a case uses is a function of `(seed, case index)` alone (plus the design
//! size for Latin hypercube strata), never of the batch, thread count, backend or shard:
//!
//! * [`Stream`]: SplitMix64 (Steele, Lea and Flood 2014; the generator of Java's
//!   `SplittableRandom`) started from a hash of `(seed, domain, index)`. It is a few lines,
//!   passes BigCrush, and its outputs are fixed here forever (a crate's generator may change
//!   between versions and with it every published study).
//! * Latin hypercube: the stratum of point `j` in dimension `d` is `perm_d(j)`, a keyed
//!   bijection of `0..n` (a cycle-walking Feistel network), so no table of `n` entries is
//!   stored and any point is computed on its own.
//! * Sobol': direction numbers of Joe and Kuo for dimensions 1..10 and, beyond, primitive
//!   polynomials in the same order with seeded odd initial direction numbers (see
//!   [`SobolDirections`]); points in Gray-code order (as Joe-Kuo's generator and SciPy), then
//!   nested uniform (Owen) scrambling by the Laine-Karras hash of Burley (2020).
//!
//! Distributions take a uniform `u` in (0, 1) and return `F^-1(u)`, so random, Latin
//! hypercube and Sobol' designs all go through the same transforms.

use crate::error::{Error, Result};

/// The SplitMix64 increment (the golden ratio in 64 bits).
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// The SplitMix64 output function: a bijective 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A key for `(seed, domain, index)`: different domains (parameter draws, LHS offsets,
/// Sobol' scrambles, bootstrap) never share a stream.
pub fn key(seed: u64, domain: u64, index: u64) -> u64 {
    mix64(mix64(mix64(seed ^ GOLDEN).wrapping_add(domain.wrapping_mul(GOLDEN))) ^ index)
}

/// A SplitMix64 random stream.
#[derive(Debug, Clone)]
pub struct Stream {
    state: u64,
}

impl Stream {
    /// The stream whose state starts at `state` (SplitMix64's own seeding).
    pub fn from_state(state: u64) -> Self {
        Stream { state }
    }

    /// The stream of `(seed, domain, index)`.
    pub fn new(seed: u64, domain: u64, index: u64) -> Self {
        Stream::from_state(key(seed, domain, index))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN);
        mix64(self.state)
    }

    /// A uniform number in the open interval (0, 1): 53 random bits, centred in their cell,
    /// so 0 and 1 (infinite quantiles) never occur.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform integer in `0..n` (`n > 0`), by rejection (no modulo bias).
    pub fn below(&mut self, n: u64) -> u64 {
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let x = self.next_u64();
            if x < zone {
                return x % n;
            }
        }
    }
}

/// Stream domains.
pub(crate) mod domain {
    /// Plain random draws of a design point.
    pub const DRAW: u64 = 1;
    /// Latin hypercube: offsets within strata.
    pub const LHS_OFFSET: u64 = 2;
    /// Latin hypercube: stratum permutations, one per dimension.
    pub const LHS_PERM: u64 = 3;
    /// Sobol' scrambling seeds, one per dimension.
    pub const SOBOL: u64 = 4;
    /// Bootstrap resampling.
    pub const BOOTSTRAP: u64 = 5;
    /// Sobol' initial direction numbers beyond Joe-Kuo's table.
    pub const SOBOL_INIT: u64 = 6;
    /// Reaction-wheel harmonic phases, one stream per wheel (src/disturbance/wheel.rs).
    pub const WHEEL_PHASE: u64 = 7;
    /// Sensor noise of the identification experiment of each Monte Carlo truth sample
    /// (`[study.monte_carlo] predictors`, src/study/definition.rs).
    pub const IDENTIFICATION_NOISE: u64 = 8;
}

// ---------------------------------------------------------------------------------------------
// The normal distribution.

/// The standard normal quantile `Phi^-1(p)`, `0 < p < 1`: Wichura's algorithm AS 241
/// (PPND16, Applied Statistics 37 (1988) 477-484), relative error about 1e-16.
#[allow(clippy::excessive_precision)] // the coefficients as published
pub fn normal_quantile(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 8] = [
        3.387_132_872_796_366_608,
        1.331_416_678_917_843_774_5e2,
        1.971_590_950_306_551_442_7e3,
        1.373_169_376_550_946_112_5e4,
        4.592_195_393_154_987_145_7e4,
        6.726_577_092_700_870_085_3e4,
        3.343_057_558_358_812_810_5e4,
        2.509_080_928_730_122_672_7e3,
    ];
    const B: [f64; 8] = [
        1.0,
        4.231_333_070_160_091_125_2e1,
        6.871_870_074_920_579_083e2,
        5.394_196_021_424_751_107_7e3,
        2.121_379_430_158_659_586_7e4,
        3.930_789_580_009_271_061e4,
        2.872_908_573_572_194_267_4e4,
        5.226_495_278_852_854_561e3,
    ];
    const C: [f64; 8] = [
        1.423_437_110_749_683_577_34,
        4.630_337_846_156_545_295_9,
        5.769_497_221_460_691_405_5,
        3.647_848_324_763_204_605_04,
        1.270_458_252_452_368_382_58,
        2.417_807_251_774_506_117_7e-1,
        2.272_384_498_926_918_458_33e-2,
        7.745_450_142_783_414_076_4e-4,
    ];
    const D: [f64; 8] = [
        1.0,
        2.053_191_626_637_758_821_87,
        1.676_384_830_183_803_849_4,
        6.897_673_349_851_000_045_5e-1,
        1.481_039_764_274_800_745_9e-1,
        1.519_866_656_361_645_719_66e-2,
        5.475_938_084_995_344_946e-4,
        1.050_750_071_644_416_843_24e-9,
    ];
    const E: [f64; 8] = [
        6.657_904_643_501_103_777_2,
        5.463_784_911_164_114_369_9,
        1.784_826_539_917_291_335_8,
        2.965_605_718_285_048_912_3e-1,
        2.653_218_952_657_612_309_3e-2,
        1.242_660_947_388_078_438_6e-3,
        2.711_555_568_743_487_578_15e-5,
        2.010_334_399_292_288_132_65e-7,
    ];
    const F: [f64; 8] = [
        1.0,
        5.998_322_065_558_879_376_9e-1,
        1.369_298_809_227_358_053_1e-1,
        1.487_536_129_085_061_485_25e-2,
        7.868_691_311_456_132_591e-4,
        1.846_318_317_510_054_681_8e-5,
        1.421_511_758_316_445_888_7e-7,
        2.044_263_103_389_939_785_64e-15,
    ];
    let poly = |c: &[f64; 8], x: f64| c.iter().rev().fold(0.0, |acc, &k| acc * x + k);
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180_625 - q * q;
        return q * poly(&A, r) / poly(&B, r);
    }
    let r = if q < 0.0 { p } else { 1.0 - p };
    let r = (-r.ln()).sqrt();
    let x = if r <= 5.0 {
        let r = r - 1.6;
        poly(&C, r) / poly(&D, r)
    } else {
        let r = r - 5.0;
        poly(&E, r) / poly(&F, r)
    };
    if q < 0.0 {
        -x
    } else {
        x
    }
}

/// `erfc(x)` for `x >= 0`: the all-positive series
/// `erf x = 2/sqrt(pi) e^{-x^2} sum 2^n x^{2n+1} / (1 3 ... (2n+1))` below 2.5 (no
/// cancellation; `erfc >= 4e-4` there, so `1 - erf` keeps 12 digits), and the continued
/// fraction `erfc x = e^{-x^2}/sqrt(pi) / (x + (1/2)/(x + 1/(x + (3/2)/(x + ...))))`
/// (modified Lentz) above, where it converges in a few dozen terms.
fn erfc_nonneg(x: f64) -> f64 {
    let sqrt_pi = std::f64::consts::PI.sqrt();
    if x < 2.5 {
        let x2 = x * x;
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while term > 1e-17 * sum {
            n += 1.0;
            term *= 2.0 * x2 / (2.0 * n + 1.0);
            sum += term;
        }
        1.0 - 2.0 / sqrt_pi * (-x2).exp() * sum
    } else {
        // f = x + a1/(x + a2/(x + ...)), a_k = k/2.
        let tiny = 1e-300;
        let mut f = x;
        let mut c = x;
        let mut d = 0.0;
        for k in 1..200 {
            let a = k as f64 / 2.0;
            d = x + a * d;
            if d.abs() < tiny {
                d = tiny;
            }
            c = x + a / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = c * d;
            f *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (-x * x).exp() / sqrt_pi / f
    }
}

/// The standard normal CDF `Phi(x)`, with full relative precision in the lower tail.
pub fn normal_cdf(x: f64) -> f64 {
    let z = x / std::f64::consts::SQRT_2;
    if z < 0.0 {
        0.5 * erfc_nonneg(-z)
    } else {
        1.0 - 0.5 * erfc_nonneg(z)
    }
}

// ---------------------------------------------------------------------------------------------
// Distributions.

/// A distribution of one uncertain parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Distribution {
    /// Normal with `mean` and standard deviation `sigma`.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        sigma: f64,
    },
    /// Normal restricted to `[lower, upper]`.
    TruncatedNormal {
        /// Mean of the parent normal.
        mean: f64,
        /// Standard deviation of the parent normal.
        sigma: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// Uniform on `[lower, upper]`.
    Uniform {
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// `exp(N(ln median, sigma^2))`: `sigma` is the standard deviation of the logarithm.
    LogNormal {
        /// Median (the geometric mean).
        median: f64,
        /// Standard deviation of `ln x`.
        sigma: f64,
    },
}

impl Distribution {
    /// Checks the parameters; `place` names them in errors.
    pub fn validate(&self, place: &str) -> Result<()> {
        let bad = |what: String| Err(Error::input(place, what));
        let fin = |name: &str, v: f64| -> Result<()> {
            if v.is_finite() {
                Ok(())
            } else {
                Err(Error::input(
                    place,
                    format!("{name} must be a finite number, got {v}"),
                ))
            }
        };
        match *self {
            Distribution::Normal { mean, sigma } => {
                fin("mean", mean)?;
                fin("sigma", sigma)?;
                if sigma < 0.0 {
                    return bad(format!("sigma must be >= 0, got {sigma}"));
                }
            }
            Distribution::TruncatedNormal {
                mean,
                sigma,
                lower,
                upper,
            } => {
                for (n, v) in [
                    ("mean", mean),
                    ("sigma", sigma),
                    ("lower", lower),
                    ("upper", upper),
                ] {
                    fin(n, v)?;
                }
                if sigma <= 0.0 {
                    return bad(format!("sigma must be > 0, got {sigma}"));
                }
                if lower >= upper {
                    return bad(format!(
                        "lower bound {lower} must be below the upper bound {upper}"
                    ));
                }
                let (a, b) = ((lower - mean) / sigma, (upper - mean) / sigma);
                if a > 30.0 || b < -30.0 {
                    return bad(format!(
                        "[{lower}, {upper}] lies more than 30 sigma from the mean {mean}: no probability there"
                    ));
                }
            }
            Distribution::Uniform { lower, upper } => {
                fin("lower", lower)?;
                fin("upper", upper)?;
                if lower > upper {
                    return bad(format!(
                        "lower bound {lower} is above the upper bound {upper}"
                    ));
                }
            }
            Distribution::LogNormal { median, sigma } => {
                fin("median", median)?;
                fin("sigma", sigma)?;
                if median <= 0.0 {
                    return bad(format!("median must be > 0, got {median}"));
                }
                if sigma < 0.0 {
                    return bad(format!("sigma must be >= 0, got {sigma}"));
                }
            }
        }
        Ok(())
    }

    /// `(lo, hi)`: an interval holding all but about 1e-9 of the probability (the support
    /// where it is bounded); the definition checks parameters' domains against it.
    pub fn practical_range(&self) -> (f64, f64) {
        const K: f64 = 6.0;
        match *self {
            Distribution::Normal { mean, sigma } => (mean - K * sigma, mean + K * sigma),
            Distribution::TruncatedNormal { lower, upper, .. } => (lower, upper),
            Distribution::Uniform { lower, upper } => (lower, upper),
            Distribution::LogNormal { median, sigma } => {
                (median * (-K * sigma).exp(), median * (K * sigma).exp())
            }
        }
    }

    /// The quantile `F^-1(u)`, `0 < u < 1`.
    pub fn quantile(&self, u: f64) -> f64 {
        match *self {
            Distribution::Normal { mean, sigma } => mean + sigma * normal_quantile(u),
            Distribution::TruncatedNormal {
                mean,
                sigma,
                lower,
                upper,
            } => {
                let (a, b) = ((lower - mean) / sigma, (upper - mean) / sigma);
                // Work in the lower tail (where Phi has full relative precision): mirror an
                // interval that lies above the mean.
                let z = if a > 0.0 {
                    let (pa, pb) = (normal_cdf(-b), normal_cdf(-a));
                    -normal_quantile(pa + (1.0 - u) * (pb - pa))
                } else {
                    let (pa, pb) = (normal_cdf(a), normal_cdf(b));
                    normal_quantile(pa + u * (pb - pa))
                };
                (mean + sigma * z).clamp(lower, upper)
            }
            Distribution::Uniform { lower, upper } => lower + u * (upper - lower),
            Distribution::LogNormal { median, sigma } => {
                median * (sigma * normal_quantile(u)).exp()
            }
        }
    }

    /// The mean.
    pub fn mean(&self) -> f64 {
        match *self {
            Distribution::Normal { mean, .. } => mean,
            Distribution::TruncatedNormal {
                mean,
                sigma,
                lower,
                upper,
            } => {
                let (a, b) = ((lower - mean) / sigma, (upper - mean) / sigma);
                let pdf = |z: f64| (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
                let mass = if a > 0.0 {
                    normal_cdf(-a) - normal_cdf(-b)
                } else {
                    normal_cdf(b) - normal_cdf(a)
                };
                mean + sigma * (pdf(a) - pdf(b)) / mass
            }
            Distribution::Uniform { lower, upper } => 0.5 * (lower + upper),
            Distribution::LogNormal { median, sigma } => median * (0.5 * sigma * sigma).exp(),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Latin hypercube.

/// A keyed bijection of `0..n`: a 4-round Feistel network on the smallest even number of
/// bits that holds `n - 1`, cycle-walked back into range (fewer than 4 walks on average).
#[derive(Debug, Clone, Copy)]
pub struct Permutation {
    n: u64,
    half_bits: u32,
    key: u64,
}

impl Permutation {
    /// The permutation of `0..n` keyed by `key` (`n >= 1`).
    pub fn new(n: u64, key: u64) -> Self {
        let bits = 64 - (n.max(2) - 1).leading_zeros();
        let half_bits = bits.div_ceil(2).max(1);
        Permutation { n, half_bits, key }
    }

    fn feistel(&self, x: u64) -> u64 {
        let h = self.half_bits;
        let mask = (1u64 << h) - 1;
        let (mut l, mut r) = (x >> h, x & mask);
        for round in 0..4u64 {
            let f = mix64(r ^ mix64(self.key.wrapping_add(round))) & mask;
            (l, r) = (r, l ^ f);
        }
        (l << h) | r
    }

    /// The image of `i` (`i < n`).
    pub fn apply(&self, i: u64) -> u64 {
        let mut x = self.feistel(i);
        while x >= self.n {
            x = self.feistel(x);
        }
        x
    }
}

// ---------------------------------------------------------------------------------------------
// Sobol'.

/// Initial direction numbers `(degree s, coefficients a, m_1..m_s)` of Joe and Kuo's
/// `new-joe-kuo-6.21201` for dimensions 2..10 (dimension 1 is van der Corput).
const JOE_KUO: [(u32, u32, &[u32]); 9] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
];

/// Largest degree of primitive polynomial used: 3666 polynomials of degree 1..=15, so 3667
/// dimensions.
const MAX_DEGREE: u32 = 15;

/// Multiplies two polynomials over GF(2) modulo `p` of degree `s`.
fn gf2_mulmod(a: u64, b: u64, p: u64, s: u32) -> u64 {
    let mut r = 0u64;
    let mut a = a;
    let mut b = b;
    while b != 0 {
        if b & 1 == 1 {
            r ^= a;
        }
        b >>= 1;
        a <<= 1;
        if a >> s & 1 == 1 {
            a ^= p;
        }
    }
    r
}

fn gf2_powmod(mut e: u64, p: u64, s: u32) -> u64 {
    let mut base = 2u64; // the polynomial x
    if s == 1 {
        base = 2 ^ p; // x mod (x + 1) = 1
    }
    let mut r = 1u64;
    while e > 0 {
        if e & 1 == 1 {
            r = gf2_mulmod(r, base, p, s);
        }
        base = gf2_mulmod(base, base, p, s);
        e >>= 1;
    }
    r
}

/// Whether `p` (degree `s`, bit `k` = coefficient of `x^k`) is primitive: `x` has order
/// exactly `2^s - 1` modulo `p`.
fn is_primitive(p: u64, s: u32) -> bool {
    let order = (1u64 << s) - 1;
    if gf2_powmod(order, p, s) != 1 {
        return false;
    }
    let mut m = order;
    let mut q = 2;
    let mut primes = Vec::new();
    while q * q <= m {
        if m.is_multiple_of(q) {
            primes.push(q);
            while m.is_multiple_of(q) {
                m /= q;
            }
        }
        q += 1;
    }
    if m > 1 {
        primes.push(m);
    }
    primes.iter().all(|&q| gf2_powmod(order / q, p, s) != 1)
}

/// Sobol' direction numbers `v[d][k]` (32 bits, `k = 0..32`) for `dims` dimensions.
///
/// Dimension 0 is van der Corput; dimensions 1..=9 take Joe and Kuo's primitive polynomials
/// and initial numbers; dimension `d >= 10` takes the next primitive polynomial in Joe-Kuo
/// order (degree, then coefficients, ascending) and odd initial numbers `m_k < 2^k` drawn from
/// a fixed stream (the construction stays a Sobol' digital sequence: every 1-D projection of
/// the first `2^m` points is stratified; only the 2-D projections are not optimised as in
/// Joe-Kuo's table). At most 3667 dimensions.
#[derive(Debug, Clone)]
pub struct SobolDirections {
    v: Vec<[u32; 32]>,
}

impl SobolDirections {
    /// Largest number of dimensions.
    pub const MAX_DIMS: usize = 3667;

    /// Direction numbers for `dims` dimensions (`dims <= MAX_DIMS`).
    pub fn new(dims: usize) -> Result<Self> {
        if dims > Self::MAX_DIMS {
            return Err(Error::input(
                "study.monte_carlo.sampling",
                format!(
                    "Sobol' sampling supports up to {} dimensions, the study needs {dims}: use sampling = \"lhs\" or \"random\"",
                    Self::MAX_DIMS
                ),
            ));
        }
        let mut v = Vec::with_capacity(dims);
        let mut vdc = [0u32; 32];
        for (k, x) in vdc.iter_mut().enumerate() {
            *x = 1u32 << (31 - k);
        }
        v.push(vdc);
        // Primitive polynomials in order, skipping those Joe-Kuo's entries already use.
        let mut polys = Vec::new();
        'outer: for s in 1..=MAX_DEGREE {
            for a in 0..(1u64 << (s - 1)) {
                let p = (1u64 << s) | (a << 1) | 1;
                if is_primitive(p, s) {
                    polys.push((s, a as u32));
                    if polys.len() + 1 >= dims {
                        break 'outer;
                    }
                }
            }
        }
        let mut init = Stream::new(0, domain::SOBOL_INIT, 0);
        for d in 1..dims {
            let (s, a) = polys[d - 1];
            let m: Vec<u32> = if d <= JOE_KUO.len() {
                let (js, ja, jm) = JOE_KUO[d - 1];
                debug_assert_eq!((js, ja), (s, a));
                jm.to_vec()
            } else {
                (1..=s)
                    .map(|k| (init.below(1u64 << (k - 1)) as u32) * 2 + 1)
                    .collect()
            };
            let mut dir = [0u32; 32];
            let s = s as usize;
            for i in 0..32usize.min(s) {
                dir[i] = m[i] << (31 - i);
            }
            for i in s..32 {
                let mut x = dir[i - s] ^ (dir[i - s] >> s);
                for k in 1..s {
                    if (a >> (s - 1 - k)) & 1 == 1 {
                        x ^= dir[i - k];
                    }
                }
                dir[i] = x;
            }
            v.push(dir);
        }
        Ok(SobolDirections { v })
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.v.len()
    }

    /// The unscrambled point `i` in dimension `d` as 32 bits (Gray-code order: point `i` is
    /// the XOR of the direction numbers of the set bits of `i ^ (i >> 1)`).
    pub fn point_bits(&self, i: u32, d: usize) -> u32 {
        let mut g = i ^ (i >> 1);
        let mut x = 0u32;
        let mut k = 0;
        while g != 0 {
            if g & 1 == 1 {
                x ^= self.v[d][k];
            }
            g >>= 1;
            k += 1;
        }
        x
    }
}

/// Nested uniform scrambling of a 32-bit fraction: Burley's (2020) Laine-Karras hash on the
/// bit-reversed value. Each operation only lets a reversed bit depend on lower reversed bits
/// (`x ^= x * even`, `x += seed`, `x *= odd`), i.e. each digit of the fraction is permuted as a
/// function of the more significant digits: an Owen-type scramble, which keeps every
/// elementary interval's point count (the net property).
pub fn owen_scramble(x: u32, seed: u32) -> u32 {
    let mut v = x.reverse_bits();
    v ^= v.wrapping_mul(0x3d20_adea);
    v = v.wrapping_add(seed);
    v = v.wrapping_mul((seed >> 16) | 1);
    v ^= v.wrapping_mul(0x0552_6c56);
    v ^= v.wrapping_mul(0x53a2_2864);
    v.reverse_bits()
}

/// How design points are placed in the unit cube.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Independent uniform draws per point.
    Random,
    /// Latin hypercube: each dimension's `n` strata hold one point each.
    Lhs,
    /// Owen-scrambled Sobol' points (best with `n` a power of two).
    Sobol,
}

/// A design of `n` points in `dims` dimensions of the unit cube, each point computed on its own.
#[derive(Debug, Clone)]
pub struct Design {
    sampling: Sampling,
    n: u64,
    dims: usize,
    seed: u64,
    sobol: Option<SobolDirections>,
    perms: Vec<Permutation>,
    scrambles: Vec<u32>,
}

impl Design {
    /// The design.
    pub fn new(sampling: Sampling, n: u64, dims: usize, seed: u64) -> Result<Self> {
        let sobol = match sampling {
            Sampling::Sobol => Some(SobolDirections::new(dims)?),
            _ => None,
        };
        if sampling == Sampling::Sobol && n > u32::MAX as u64 {
            return Err(Error::input(
                "study.monte_carlo.n",
                "Sobol' sampling supports at most 2^32 - 1 points",
            ));
        }
        let perms = match sampling {
            Sampling::Lhs => (0..dims)
                .map(|d| Permutation::new(n, key(seed, domain::LHS_PERM, d as u64)))
                .collect(),
            _ => Vec::new(),
        };
        let scrambles = match sampling {
            Sampling::Sobol => (0..dims)
                .map(|d| key(seed, domain::SOBOL, d as u64) as u32)
                .collect(),
            _ => Vec::new(),
        };
        Ok(Design {
            sampling,
            n,
            dims,
            seed,
            sobol,
            perms,
            scrambles,
        })
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Point `j` (`j < n`): `dims` numbers in (0, 1).
    pub fn point(&self, j: u64) -> Vec<f64> {
        match self.sampling {
            Sampling::Random => {
                let mut s = Stream::new(self.seed, domain::DRAW, j);
                (0..self.dims).map(|_| s.uniform()).collect()
            }
            Sampling::Lhs => {
                let mut s = Stream::new(self.seed, domain::LHS_OFFSET, j);
                let n = self.n as f64;
                self.perms
                    .iter()
                    .map(|p| (p.apply(j) as f64 + s.uniform()) / n)
                    .collect()
            }
            Sampling::Sobol => {
                let sob = self.sobol.as_ref().expect("sobol directions");
                (0..self.dims)
                    .map(|d| {
                        let x = owen_scramble(sob.point_bits(j as u32, d), self.scrambles[d]);
                        (x as f64 + 0.5) / 4_294_967_296.0
                    })
                    .collect()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_the_reference_outputs() {
        // Reference values of SplitMix64 (Vigna's splitmix64.c; Java SplittableRandom) for
        // seed 1234567.
        let mut s = Stream::from_state(1_234_567);
        let want = [
            6_457_827_717_110_365_317u64,
            3_203_168_211_198_807_973,
            9_817_491_932_198_370_423,
            4_593_380_528_125_082_431,
            16_408_922_859_458_223_821,
        ];
        for w in want {
            assert_eq!(s.next_u64(), w);
        }
        let mut z = Stream::from_state(0);
        assert_eq!(z.next_u64(), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn uniforms_are_open_and_have_the_right_moments() {
        let mut s = Stream::new(42, domain::DRAW, 7);
        let n = 200_000;
        let (mut m1, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            let u = s.uniform();
            assert!(u > 0.0 && u < 1.0);
            m1 += u;
            m2 += u * u;
        }
        m1 /= n as f64;
        m2 /= n as f64;
        // Standard errors: 0.29/sqrt(n) = 6.5e-4 and 0.30/sqrt(n) = 6.7e-4; 5 sigma.
        assert!((m1 - 0.5).abs() < 3.3e-3, "{m1}");
        assert!((m2 - 1.0 / 3.0).abs() < 3.4e-3, "{m2}");
    }

    #[test]
    fn normal_quantile_matches_tabulated_values_and_inverts_the_cdf() {
        // R's qnorm / tables to 16 digits.
        for (p, z) in [
            (0.975, 1.959_963_984_540_054),
            (0.95, 1.644_853_626_951_472_2),
            (0.99, 2.326_347_874_040_840_8),
            (0.5, 0.0),
            (0.841_344_746_068_542_9, 1.0),
        ] {
            let got = normal_quantile(p);
            assert!((got - z).abs() < 1e-14, "p {p}: {got} vs {z}");
        }
        // Phi at tabulated points.
        for (x, p) in [
            (1.0, 0.841_344_746_068_542_9),
            (-3.0, 0.001_349_898_031_630_094_6),
            (2.0, 0.977_249_868_051_820_8),
            (-6.0, 9.865_876_450_376_98e-10),
        ] {
            let got = normal_cdf(x);
            assert!(((got - p) / p).abs() < 1e-12, "x {x}: {got} vs {p}");
        }
        // Round trip over the range, lower tail relative (both functions are accurate to
        // about 1e-15 relative; 1e-12 leaves room for the conditioning of Phi^-1 in the tail).
        let mut p = 1e-14;
        while p < 0.5 {
            let back = normal_cdf(normal_quantile(p));
            assert!(((back - p) / p).abs() < 1e-12, "p {p}: {back}");
            p *= 1.7;
        }
    }

    #[test]
    fn distributions_have_their_moments_and_bounds() {
        let n = 100_000;
        let moments = |d: &Distribution| {
            let (mut m1, mut m2) = (0.0, 0.0);
            for i in 0..n {
                // Midpoint rule in u: a deterministic quadrature of E[x], E[x^2].
                let x = d.quantile((i as f64 + 0.5) / n as f64);
                m1 += x;
                m2 += x * x;
            }
            let m1 = m1 / n as f64;
            (m1, (m2 / n as f64 - m1 * m1).sqrt())
        };
        // Normal: mean 1, sd 0.05. The midpoint rule misses the far tails: sd is low by
        // about 1e-4 relative at n = 1e5.
        let (m, s) = moments(&Distribution::Normal {
            mean: 1.0,
            sigma: 0.05,
        });
        assert!(
            (m - 1.0).abs() < 1e-12 && ((s - 0.05) / 0.05).abs() < 5e-4,
            "{m} {s}"
        );
        // Log-normal: mean median exp(s^2/2), sd mean sqrt(exp(s^2) - 1).
        let d = Distribution::LogNormal {
            median: 0.0015,
            sigma: 0.5,
        };
        let (m, s) = moments(&d);
        let want_m = 0.0015 * (0.125f64).exp();
        let want_s = want_m * ((0.25f64).exp() - 1.0).sqrt();
        assert!(((m - want_m) / want_m).abs() < 1e-4, "{m} {want_m}");
        assert!(((s - want_s) / want_s).abs() < 2e-3, "{s} {want_s}");
        assert!((d.mean() - want_m).abs() < 1e-18);
        // Truncated standard normal on [0, inf) cut at 8: mean sqrt(2/pi).
        let t = Distribution::TruncatedNormal {
            mean: 0.0,
            sigma: 1.0,
            lower: 0.0,
            upper: 8.0,
        };
        let (m, _) = moments(&t);
        let want = (2.0 / std::f64::consts::PI).sqrt();
        assert!((m - want).abs() < 1e-4, "{m} {want}");
        assert!((t.mean() - want).abs() < 1e-12);
        // Every quantile inside the bounds, also far in the upper tail.
        let far = Distribution::TruncatedNormal {
            mean: 0.0,
            sigma: 1.0,
            lower: 6.0,
            upper: 7.0,
        };
        for i in 0..1000 {
            let x = far.quantile((i as f64 + 0.5) / 1000.0);
            assert!((6.0..=7.0).contains(&x), "{x}");
        }
        // Median of the far tail: Phi(-x) = (Phi(-6) + Phi(-7)) / 2.
        let med = far.quantile(0.5);
        let target = 0.5 * (normal_cdf(-6.0) + normal_cdf(-7.0));
        assert!(((normal_cdf(-med) - target) / target).abs() < 1e-9);
        let u = Distribution::Uniform {
            lower: 2.0,
            upper: 4.0,
        };
        assert_eq!(u.quantile(0.25), 2.5);
    }

    #[test]
    fn impossible_distributions_are_rejected() {
        for d in [
            Distribution::Normal {
                mean: 1.0,
                sigma: -0.1,
            },
            Distribution::Uniform {
                lower: 2.0,
                upper: 1.0,
            },
            Distribution::TruncatedNormal {
                mean: 1.0,
                sigma: 0.1,
                lower: 2.0,
                upper: 1.0,
            },
            Distribution::LogNormal {
                median: 0.0,
                sigma: 0.1,
            },
            Distribution::LogNormal {
                median: 1.0,
                sigma: f64::NAN,
            },
        ] {
            let e = d.validate("here").unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().starts_with("here: "), "{e}");
        }
    }

    #[test]
    fn feistel_permutations_are_bijections() {
        for n in [1u64, 2, 3, 7, 64, 100, 1000, 4097] {
            let p = Permutation::new(n, 99 + n);
            let mut seen = vec![false; n as usize];
            for i in 0..n {
                let j = p.apply(i) as usize;
                assert!(!seen[j], "n {n}: {j} twice");
                seen[j] = true;
            }
        }
        // Not the identity.
        let p = Permutation::new(1000, 5);
        assert!((0..1000).filter(|&i| p.apply(i) != i).count() > 900);
    }

    #[test]
    fn latin_hypercube_fills_every_stratum_once() {
        let n = 97;
        let d = Design::new(Sampling::Lhs, n, 5, 11).unwrap();
        for dim in 0..5 {
            let mut seen = vec![false; n as usize];
            for j in 0..n {
                let u = d.point(j)[dim];
                let s = (u * n as f64).floor() as usize;
                assert!(!seen[s]);
                seen[s] = true;
            }
        }
    }

    #[test]
    fn sobol_matches_the_standard_sequence_and_primitive_polynomials_are_known() {
        // SciPy's Sobol(d=2, scramble=False): the first 8 points.
        let want = [
            [0.0, 0.0],
            [0.5, 0.5],
            [0.75, 0.25],
            [0.25, 0.75],
            [0.375, 0.375],
            [0.875, 0.875],
            [0.625, 0.125],
            [0.125, 0.625],
        ];
        let s = SobolDirections::new(2).unwrap();
        for (i, w) in want.iter().enumerate() {
            for (d, &wd) in w.iter().enumerate() {
                let x = s.point_bits(i as u32, d) as f64 / 4_294_967_296.0;
                assert_eq!(x, wd, "point {i} dim {d}");
            }
        }
        // Primitive polynomial counts phi(2^s - 1)/s (OEIS A011260) for s = 1..=15 sum to 3666.
        let counts = [1, 1, 2, 2, 6, 6, 18, 16, 48, 60, 176, 144, 630, 756, 1800];
        for (s, &c) in (1..=15u32).zip(counts.iter()) {
            let n = (0..(1u64 << (s - 1)))
                .filter(|a| is_primitive((1u64 << s) | (a << 1) | 1, s))
                .count();
            assert_eq!(n, c, "degree {s}");
        }
        // x^4 + x^3 + 1 is primitive, x^4 + x^3 + x^2 + x + 1 (order 5) is not.
        assert!(is_primitive(0b11001, 4));
        assert!(!is_primitive(0b11111, 4));
        assert!(SobolDirections::new(SobolDirections::MAX_DIMS).is_ok());
        assert!(SobolDirections::new(SobolDirections::MAX_DIMS + 1).is_err());
    }

    /// Counts per elementary interval of the first `2^m` points in dims (a, b), `k` bits of
    /// `a` and `m - k` of `b`: all ones for a (0, m, 2)-net.
    fn net_counts(pts: &[(u32, u32)], k: u32, m: u32) -> Vec<u32> {
        let mut c = vec![0u32; 1 << m];
        for &(x, y) in pts {
            let i = if k == 0 { 0 } else { (x >> (32 - k)) as usize };
            let j = if m - k == 0 {
                0
            } else {
                (y >> (32 - (m - k))) as usize
            };
            c[(i << (m - k)) | j] += 1;
        }
        c
    }

    #[test]
    fn scrambled_sobol_keeps_the_net_property() {
        let dims = 300;
        let s = SobolDirections::new(dims).unwrap();
        let m = 10;
        let n = 1u32 << m;
        // Every 1-D projection of the first 2^m points, scrambled or not, is stratified.
        for d in [0, 1, 5, 9, 10, 57, 299] {
            for seed in [None, Some(0x1234_5678u32)] {
                let mut seen = vec![false; n as usize];
                for i in 0..n {
                    let mut x = s.point_bits(i, d);
                    if let Some(sd) = seed {
                        x = owen_scramble(x, sd);
                    }
                    let cell = (x >> (32 - m)) as usize;
                    assert!(!seen[cell], "dim {d} seed {seed:?}: cell {cell} twice");
                    seen[cell] = true;
                }
            }
        }
        // Dims 0 and 1 form a (0, m, 2)-net, before and after independent scrambles.
        for (sa, sb) in [(None, None), (Some(7u32), Some(0xdead_beef_u32))] {
            let pts: Vec<(u32, u32)> = (0..n)
                .map(|i| {
                    let (mut x, mut y) = (s.point_bits(i, 0), s.point_bits(i, 1));
                    if let (Some(a), Some(b)) = (sa, sb) {
                        x = owen_scramble(x, a);
                        y = owen_scramble(y, b);
                    }
                    (x, y)
                })
                .collect();
            for k in 0..=m {
                assert!(net_counts(&pts, k, m).iter().all(|&c| c == 1), "k {k}");
            }
        }
        // The scramble changes the points.
        assert_ne!(owen_scramble(s.point_bits(3, 2), 1), s.point_bits(3, 2));
    }

    #[test]
    fn sobol_design_integrates_better_than_random() {
        // E[prod_d (1 + (u_d - 1/2))] = 1 in 4 dims; QMC error at n = 1024 is far below the
        // Monte Carlo standard error sqrt((13/12)^4 - 1)/32 = 0.0183.
        let f = |p: &[f64]| p.iter().map(|u| 1.0 + (u - 0.5)).product::<f64>();
        let n = 1024;
        let d = Design::new(Sampling::Sobol, n, 4, 3).unwrap();
        let est: f64 = (0..n).map(|j| f(&d.point(j))).sum::<f64>() / n as f64;
        assert!((est - 1.0).abs() < 2e-3, "{est}");
    }
}
