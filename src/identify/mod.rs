//! Modal identification from measured time histories (`mmcsim identify`): an identified
//! modal model (frequencies, damping, residues split into shapes at the measured DOFs) with
//! standard deviations, from an input record and an output record on one uniform grid.
//!
//! The method (docs/identification.md has the details and references):
//!
//! 1. [`markov`]: OKID (Juang, Phan, Horta and Longman 1993) turns the records into Markov
//!    parameters through an observer, so lightly damped modes need no long pulse response.
//! 2. [`era`]: ERA (Juang and Pappa 1985) realises them at every order `2, 4, ..` up to
//!    `--max-order`; `lambda = ln(z) / dt` maps each pole exactly to `omega, zeta`. Poles
//!    that repeat from one order to the next (within 1 % in frequency, 10 % in damping) are
//!    the candidates ([`stabilisation`], the diagram).
//! 3. [`modal`]: the candidates are refined by the output-error fit (residues linear, poles
//!    by Gauss-Newton), their covariance from its Gauss-Newton matrix; a candidate whose
//!    removal does not raise the residual by a statistically significant amount is dropped.
//! 4. Residues are split into shapes: `R_i = s u v^T` (its largest singular triple),
//!    `phi_out,i = sqrt(s) u`, `phi_in,i = sqrt(s) v` with the largest `|phi_in|` positive.
//!    Rigid-body motion (`omega = 0`) is one term with the exact double-integrator step when
//!    the band starts at 0 Hz; its residue matrix is split by its SVD into as many
//!    `omega = 0` modes as its rank.

pub mod era;
pub mod experiment;
pub mod markov;
pub mod modal;
pub mod records;
pub mod report;
pub mod stabilisation;

use nalgebra::DMatrix;

use crate::discretize::Hold;
use crate::error::{Error, Result};
use crate::model::{Dof, ModalModel};
use era::{Era, Pole};
use modal::{Data, Fit};
use records::Record;

/// Default largest ERA order (states): 15 modes.
pub const DEFAULT_MAX_ORDER: usize = 30;

/// Largest `--max-order` accepted (200 modes): beyond it the OKID regressor and the ERA
/// Hankel grow past what a workstation holds, and no measured record supports so many modes.
pub const MAX_ORDER_CAP: usize = 400;

/// Memory the OKID regressor copies and the ERA Hankel matrices may take, bytes (4 GiB):
/// [`plan`] refuses an order whose estimate (`memory_estimate`) exceeds it, before
/// anything is allocated.
pub const MEMORY_BUDGET: u64 = 4 << 30;

/// Fewest periods of the band's lower edge the record must hold.
pub const MIN_PERIODS: f64 = 2.0;

/// How to identify.
#[derive(Debug, Clone)]
pub struct Options {
    /// Frequency band of the modes sought, Hz (`None`: 0 to the Nyquist frequency).
    pub band_hz: Option<(f64, f64)>,
    /// Largest realisation order (number of states; a flexible mode takes two).
    pub max_order: usize,
    /// How the inputs were held between samples.
    pub hold: Hold,
    /// How the band and the order are named in errors (`--band-hz`, `--max-order`).
    pub places: (String, String),
    /// The input columns whose Markov parameters seed the poles (OKID and ERA); `None`: all.
    /// A closed-loop record names its external excitation here: the feedback inputs (the
    /// ACS wheel torques) are then a deterministic function of past outputs, which makes the
    /// OKID regression rank deficient when they are among its regressors. The output-error
    /// refinement always uses every input (the direct method), so the modes are the
    /// open-loop plant's ([`experiment`]).
    pub seed_inputs: Option<Vec<usize>>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            band_hz: None,
            max_order: DEFAULT_MAX_ORDER,
            hold: Hold::Zero,
            places: ("--band-hz".into(), "--max-order".into()),
            seed_inputs: None,
        }
    }
}

/// The sizes the records and options lead to.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Settings {
    /// Sample interval, s.
    pub dt: f64,
    /// Number of samples.
    pub samples: usize,
    /// Record duration, s.
    pub duration_s: f64,
    /// The band searched, Hz.
    pub band_hz: (f64, f64),
    /// Lowest flexible frequency accepted, Hz: the band's lower edge, and at least one
    /// period in the record.
    pub min_flexible_hz: f64,
    /// OKID observer order `p`.
    pub observer_order: usize,
    /// ERA Hankel block rows and columns.
    pub hankel_blocks: (usize, usize),
    /// Largest realisation order.
    pub max_order: usize,
}

/// One identified mode.
#[derive(Debug, Clone)]
pub struct IdentifiedMode {
    /// Circular frequency, rad/s (0: rigid body).
    pub omega: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Standard deviation of `omega` (0 for the rigid body, whose frequency is fixed; `None`
    /// where the Gauss-Newton variance is not finite and positive: unavailable, warned).
    pub omega_std: Option<f64>,
    /// Standard deviation of `zeta` (`None`: unavailable, as for `omega_std`).
    pub zeta_std: Option<f64>,
    /// Residue matrix `phi_out phi_in^T`, `[output][input]`.
    pub residue: DMatrix<f64>,
    /// Share of the residue's squared norm in its largest singular direction (1 for a real
    /// normal mode; the complement is what the rank-one shapes cannot carry).
    pub rank_one_share: f64,
    /// Rise of the weighted residual (in noise variances) when the mode is left out.
    pub significance: f64,
    /// Share of the ERA orders, from the lowest one it appears at, that have a pole within
    /// 1 % (or 3 standard deviations) of this frequency (`None` for the rigid body).
    pub stabilisation: Option<f64>,
    /// Whether the record resolves the half-power bandwidth `2 zeta f` (`T >= 1 / (2 zeta f)`).
    pub bandwidth_resolved: bool,
}

/// The result of [`identify`].
#[derive(Debug, Clone)]
pub struct Identification {
    /// Sizes used.
    pub settings: Settings,
    /// Flexible modes by frequency, then the rigid-body term if any.
    pub modes: Vec<IdentifiedMode>,
    /// The stabilisation diagram: the poles of every order.
    pub diagram: Vec<stabilisation::Order>,
    /// RMS of the fit residual over the RMS of each output.
    pub fit_residual: Vec<f64>,
    /// Estimated noise standard deviation per output, in the output's unit.
    pub noise_sigma: Vec<f64>,
    /// Gauss-Newton iterations of the final refinement.
    pub iterations: usize,
    /// Why the final refinement stopped unconverged (`None`: converged); also warned.
    pub unconverged: Option<String>,
    /// What the user should know (record too short for a bandwidth, coloured residual).
    pub warnings: Vec<String>,
}

/// Checks the band and the order against the records and returns the sizes to use.
pub fn plan(inputs: &Record, outputs: &Record, opts: &Options) -> Result<Settings> {
    let (band_place, order_place) = (&opts.places.0, &opts.places.1);
    let (dt, n, duration) = (inputs.dt, inputs.len(), inputs.duration());
    let nyquist = 0.5 / dt;
    let (lo, hi) = opts.band_hz.unwrap_or((0.0, nyquist));
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo) {
        return Err(Error::input(
            band_place,
            format!("must be two frequencies 0 <= LO < HI, got {lo} {hi}"),
        ));
    }
    if hi > nyquist {
        return Err(Error::input(
            band_place,
            format!(
                "too few samples for the band: {hi} Hz is above the Nyquist frequency {nyquist} Hz of the records (dt = {dt} s)"
            ),
        ));
    }
    if lo > 0.0 && duration * lo < MIN_PERIODS {
        return Err(Error::input(
            band_place,
            format!(
                "too few samples for the band: the record ({duration} s, {n} samples) holds {:.3} periods of {lo} Hz, at least {MIN_PERIODS} are needed",
                duration * lo
            ),
        ));
    }
    let (m, l) = (inputs.names.len(), outputs.names.len());
    let max_order = opts.max_order;
    if !(2..=MAX_ORDER_CAP).contains(&max_order) {
        return Err(Error::input(
            order_place,
            format!("must be from 2 (one mode) to {MAX_ORDER_CAP}, got {max_order}"),
        ));
    }
    let sizes = Sizes::new(max_order, m, l).ok_or_else(|| {
        Error::input(
            order_place,
            format!("order {max_order} overflows the matrix sizes"),
        )
    })?;
    let (p, hankel, needed) = (sizes.p, sizes.hankel, sizes.needed);
    if n < needed {
        return Err(Error::input(
            order_place,
            format!(
                "order {max_order} is above what the data support: it needs at least {needed} samples ({m} inputs, {l} outputs), the records have {n}"
            ),
        ));
    }
    let bytes = memory_estimate(&sizes, n, m, l);
    if bytes.is_none_or(|b| b > MEMORY_BUDGET) {
        let fits = (2..max_order)
            .rev()
            .find(|&o| {
                Sizes::new(o, m, l)
                    .and_then(|s| memory_estimate(&s, n, m, l))
                    .is_some_and(|b| b <= MEMORY_BUDGET)
            })
            .map_or("none".to_string(), |o| o.to_string());
        let gib = bytes.map_or("more than 2^64 bytes".into(), |b| {
            format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64)
        });
        return Err(Error::input(
            order_place,
            format!(
                "order {max_order} needs {gib} for the OKID regressor and ERA Hankel ({n} samples, {m} inputs, {l} outputs), above the 4 GiB budget; the largest order that fits is {fits}"
            ),
        ));
    }
    Ok(Settings {
        dt,
        samples: n,
        duration_s: duration,
        band_hz: (lo, hi),
        min_flexible_hz: lo.max(1.0 / duration),
        observer_order: p,
        hankel_blocks: hankel,
        max_order,
    })
}

/// The matrix sizes an order leads to; `None` where they overflow `usize`.
struct Sizes {
    /// OKID observer order.
    p: usize,
    /// ERA Hankel block rows and columns.
    hankel: (usize, usize),
    /// Fewest samples the sizes need.
    needed: usize,
}

impl Sizes {
    fn new(max_order: usize, m: usize, l: usize) -> Option<Sizes> {
        let p = max_order.checked_mul(2)?.div_ceil(l);
        let three = max_order.checked_mul(3)?;
        let hankel = (three.div_ceil(l), three.div_ceil(m));
        let q = p.checked_mul(m.checked_add(l)?)?.checked_add(m)?;
        let rows_needed = q.checked_mul(2)?.checked_add(p)?;
        let markov_needed = p
            .checked_add(hankel.0)?
            .checked_add(hankel.1)?
            .checked_add(1)?;
        Some(Sizes {
            p,
            hankel,
            needed: rows_needed.max(markov_needed),
        })
    }
}

/// Bytes the largest matrices of an identification take (`None` past `u64`): the OKID
/// regressor `(n - p) x (m + p (m + l))` three times (it, the copy the least-squares solve
/// factors, and the SVD's `U`), and the ERA Hankel `r l x s m` four times (`H(0)`, `H(1)`
/// and the SVD's `U` and `V`).
fn memory_estimate(sizes: &Sizes, n: usize, m: usize, l: usize) -> Option<u64> {
    let q = markov::unknowns(sizes.p, m, l) as u64;
    let rows = n.saturating_sub(sizes.p) as u64;
    let regressor = rows.checked_mul(q)?.checked_mul(3)?;
    let (r, s) = (sizes.hankel.0 as u64, sizes.hankel.1 as u64);
    let hankel = r
        .checked_mul(l as u64)?
        .checked_mul(s.checked_mul(m as u64)?)?
        .checked_mul(4)?;
    regressor.checked_add(hankel)?.checked_mul(8)
}

/// Refuses a hand-built record the reader would not produce: no DOF column, a column count
/// that differs from the names, a column of another length than `t`, fewer than 3 samples.
fn check_shape(r: &Record) -> Result<()> {
    let n = r.t.len();
    if r.names.is_empty() {
        return Err(Error::input(&r.place, "has no DOF column"));
    }
    if r.columns.len() != r.names.len() {
        return Err(Error::input(
            &r.place,
            format!(
                "has {} columns for {} names",
                r.columns.len(),
                r.names.len()
            ),
        ));
    }
    if let Some(c) = r.columns.iter().position(|c| c.len() != n) {
        return Err(Error::input(
            format!("{}: {}", r.place, r.names[c]),
            format!("has {} samples, `t` has {n}", r.columns[c].len()),
        ));
    }
    if n < 3 || !(r.dt.is_finite() && r.dt > 0.0) {
        return Err(Error::input(
            &r.place,
            format!(
                "needs at least 3 samples and a positive interval, has {n} and dt = {}",
                r.dt
            ),
        ));
    }
    Ok(())
}

/// Identifies a modal model from `inputs` (the known excitation) and `outputs` (the
/// measured response) on the same time grid.
pub fn identify(inputs: &Record, outputs: &Record, opts: &Options) -> Result<Identification> {
    let data = checked_data(inputs, outputs, opts)?;
    let settings = plan(inputs, outputs, opts)?;
    let seeded = seed_record(inputs, opts)?;
    let seed = match &seeded {
        Some(rec) => Some((to_matrix(rec), plan(rec, outputs, opts)?)),
        None => None,
    };
    let (seed_u, seed_settings) = match &seed {
        Some((u, s)) => (u, s),
        None => (&data.u, &settings),
    };
    let (r, s) = seed_settings.hankel_blocks;
    let markov = markov::okid(seed_u, &data.y, seed_settings.observer_order, r + s + 2)?;
    let era = Era::new(&markov, r, s, settings.max_order);
    let diagram = stabilisation::diagram(&era, seed_settings);
    let candidates = stabilisation::candidates(&diagram, seed_settings);
    let rigid = settings.band_hz.0 == 0.0;
    let (flex, rigid) = select(&data, candidates, rigid)?;
    let (flex, _, refined, sig) = refine_significant(&data, flex, rigid)?;
    let modes = mode_results(&refined, &sig, flex.len(), &diagram, &settings);
    let fit_residual = (0..data.y.ncols())
        .map(|o| {
            (refined.fit.rss[o] / data.y.column(o).norm_squared().max(f64::MIN_POSITIVE)).sqrt()
        })
        .collect::<Vec<_>>();
    let mut warnings = warnings(&data, &refined.fit, &modes, &settings, &outputs.names)?;
    if let Some(why) = &refined.unconverged {
        warnings.push(format!(
            "the modal refinement stopped unconverged ({why}): the poles and their standard deviations are those of the last accepted step"
        ));
    }
    Ok(Identification {
        settings,
        modes,
        diagram,
        fit_residual,
        noise_sigma: refined.sigma,
        iterations: refined.iterations,
        unconverged: refined.unconverged,
        warnings,
    })
}

/// The fit's data from an input and an output record, after checking their shapes and that
/// they share one time grid.
fn checked_data(inputs: &Record, outputs: &Record, opts: &Options) -> Result<Data> {
    check_shape(inputs)?;
    check_shape(outputs)?;
    inputs.check_same_times(outputs)?;
    Ok(Data {
        u: to_matrix(inputs),
        y: to_matrix(outputs),
        dt: inputs.dt,
        hold: opts.hold,
    })
}

/// A record's columns as a `[sample][column]` matrix.
fn to_matrix(r: &Record) -> DMatrix<f64> {
    DMatrix::from_fn(r.len(), r.names.len(), |k, c| r.columns[c][k])
}

/// The residues of `modes` (their poles held) refitted by least squares to the records, in
/// their order: the linear step of the output-error fit ([`modal::linear_fit`]) at those
/// poles alone. For a model that flies fewer modes than were identified (the MMC predictor,
/// [`crate::mmc::pipeline`]): terms left out no longer stand in for part of the kept ones'
/// response, and the terms kept no longer cancel part of the ones left out (two heavily damped
/// computational terms can carry large residues of opposite sign).
pub fn refit_residues(
    inputs: &Record,
    outputs: &Record,
    opts: &Options,
    modes: &[IdentifiedMode],
) -> Result<Vec<DMatrix<f64>>> {
    let data = checked_data(inputs, outputs, opts)?;
    let omega: Vec<f64> = modes.iter().map(|m| m.omega).collect();
    let zeta: Vec<f64> = modes.iter().map(|m| m.zeta).collect();
    Ok(modal::linear_fit(&data, &omega, &zeta)?.0.residues)
}

/// The record of the seed inputs ([`Options::seed_inputs`]), `None` when every input seeds.
fn seed_record(inputs: &Record, opts: &Options) -> Result<Option<Record>> {
    let Some(cols) = &opts.seed_inputs else {
        return Ok(None);
    };
    if cols.is_empty() || cols.iter().any(|&c| c >= inputs.names.len()) {
        return Err(Error::input(
            &inputs.place,
            format!(
                "seed inputs {cols:?} must be a non-empty list of its {} columns",
                inputs.names.len()
            ),
        ));
    }
    Ok(Some(Record {
        names: cols.iter().map(|&c| inputs.names[c].clone()).collect(),
        columns: cols.iter().map(|&c| inputs.columns[c].clone()).collect(),
        ..inputs.clone()
    }))
}

/// The identified modes of a refined fit (`n_flex` flexible ones first, then the rigid term).
fn mode_results(
    refined: &modal::Refined,
    sig: &[f64],
    n_flex: usize,
    diagram: &[stabilisation::Order],
    settings: &Settings,
) -> Vec<IdentifiedMode> {
    let fit = &refined.fit;
    let cov = &refined.covariance;
    sig.iter()
        .enumerate()
        .map(|(i, &significance)| {
            let is_rigid = i >= n_flex;
            let std = std_dev;
            let (ws, zs) = if is_rigid {
                (Some(0.0), Some(0.0))
            } else {
                (std(cov[(2 * i, 2 * i)]), std(cov[(2 * i + 1, 2 * i + 1)]))
            };
            let (omega, zeta) = (fit.omega[i], fit.zeta[i]);
            let residue = fit.residues[i].clone();
            let sv = residue.singular_values();
            let total: f64 = sv.iter().map(|v| v * v).sum();
            let hz = omega / (2.0 * std::f64::consts::PI);
            IdentifiedMode {
                omega,
                zeta,
                omega_std: ws,
                zeta_std: zs,
                rank_one_share: if total > 0.0 {
                    sv.max().powi(2) / total
                } else {
                    1.0
                },
                residue,
                significance,
                stabilisation: (!is_rigid)
                    .then(|| stabilisation::consistency(diagram, omega, ws.unwrap_or(0.0))),
                bandwidth_resolved: is_rigid || settings.duration_s * 2.0 * zeta * hz >= 1.0,
            }
        })
        .collect()
}

/// The standard deviation of a Gauss-Newton variance; `None` (unavailable) for one that is
/// not finite and positive: a singular or ill-conditioned matrix, whose clamped root
/// would report a falsely exact parameter.
fn std_dev(variance: f64) -> Option<f64> {
    (variance.is_finite() && variance > 0.0).then(|| variance.sqrt())
}

/// One warning per mode whose standard deviations are unavailable.
fn std_warnings(modes: &[IdentifiedMode]) -> Vec<String> {
    modes
        .iter()
        .filter(|m| m.omega_std.is_none() || m.zeta_std.is_none())
        .map(|m| {
            format!(
                "mode at {:.6} Hz: the Gauss-Newton matrix does not determine its {} (variance not finite and positive); its standard deviations are unavailable (null)",
                m.omega / (2.0 * std::f64::consts::PI),
                match (m.omega_std, m.zeta_std) {
                    (None, None) => "frequency and damping",
                    (None, _) => "frequency",
                    _ => "damping",
                }
            )
        })
        .collect()
}

/// Threshold of significance for a mode with `dof` parameters: far out in the chi-square
/// tail (`dof + 8 sqrt(2 dof) + 16`, beyond 6 standard deviations), so that a mode kept is
/// in the data, not in the noise.
fn threshold(dof: usize) -> f64 {
    let d = dof as f64;
    d + 8.0 * (2.0 * d).sqrt() + 16.0
}

/// The weighted residual rise when each mode (flexible ones, then the rigid term) is left out.
fn significance(
    data: &Data,
    fit: &Fit,
    sigma: &[f64],
    n_flex: usize,
    rigid: bool,
) -> Result<Vec<f64>> {
    let base = modal::weighted_cost(fit, sigma);
    let total = n_flex + usize::from(rigid);
    let mut out = Vec::with_capacity(total);
    for i in 0..total {
        let keep: Vec<usize> = (0..total).filter(|&k| k != i).collect();
        let w: Vec<f64> = keep.iter().map(|&k| fit.omega[k]).collect();
        let z: Vec<f64> = keep.iter().map(|&k| fit.zeta[k]).collect();
        let (without, _) = modal::linear_fit(data, &w, &z)?;
        out.push(modal::weighted_cost(&without, sigma) - base);
    }
    Ok(out)
}

/// Backward elimination at the ERA poles: drops the least significant candidate until every
/// one left is significant ([`threshold`]); the rigid term takes part as one more mode.
fn select(data: &Data, mut flex: Vec<Pole>, mut rigid: bool) -> Result<(Vec<Pole>, bool)> {
    let (m, l) = (data.u.ncols(), data.y.ncols());
    loop {
        let mut w: Vec<f64> = flex.iter().map(|p| p.omega).collect();
        let mut z: Vec<f64> = flex.iter().map(|p| p.zeta).collect();
        if rigid {
            w.push(0.0);
            z.push(0.0);
        }
        if w.is_empty() {
            return Err(Error::input(
                "identify",
                "no mode in the band is supported by the data (check the band, the excitation and the order)",
            ));
        }
        let (fit, _) = modal::linear_fit(data, &w, &z)?;
        let sigma = modal::noise_sigma(data, &fit, w.len() * (m + 2));
        let sig = significance(data, &fit, &sigma, flex.len(), rigid)?;
        let (worst, &value) = sig
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .expect("at least one mode");
        let dof = l * (m + 2) + if worst < flex.len() { 2 } else { 0 };
        if value >= threshold(dof) {
            return Ok((flex, rigid));
        }
        if worst < flex.len() {
            flex.remove(worst);
        } else {
            rigid = false;
        }
    }
}

/// Refines the selected poles and drops, one at a time, a mode that the refined fit finds
/// insignificant (the refinement can merge two candidates into one mode), refining again.
fn refine_significant(
    data: &Data,
    mut flex: Vec<Pole>,
    mut rigid: bool,
) -> Result<(Vec<Pole>, bool, modal::Refined, Vec<f64>)> {
    let (m, l) = (data.u.ncols(), data.y.ncols());
    loop {
        let w: Vec<f64> = flex.iter().map(|p| p.omega).collect();
        let z: Vec<f64> = flex.iter().map(|p| p.zeta).collect();
        let refined = modal::refine(data, &w, &z, rigid)?;
        let sig = significance(data, &refined.fit, &refined.sigma, flex.len(), rigid)?;
        let worst = sig
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, &v)| (i, v));
        let keep_all = match worst {
            None => true,
            Some((i, v)) => {
                let dof = l * (m + 2) + if i < flex.len() { 2 } else { 0 };
                v >= threshold(dof) || sig.len() == 1
            }
        };
        if keep_all {
            // Carry the refined poles (the fit's, flexible first) into the result.
            for (i, p) in flex.iter_mut().enumerate() {
                p.omega = refined.fit.omega[i];
                p.zeta = refined.fit.zeta[i];
            }
            return Ok((flex, rigid, refined, sig));
        }
        match worst {
            Some((i, _)) if i < flex.len() => {
                flex.remove(i);
            }
            _ => rigid = false,
        }
    }
}

/// Honest notes: modes whose half-power bandwidth the record does not resolve, and outputs
/// whose residual is visibly coloured (the standard deviations assume white noise).
fn warnings(
    data: &Data,
    fit: &Fit,
    modes: &[IdentifiedMode],
    settings: &Settings,
    names: &[String],
) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for m in modes.iter().filter(|m| !m.bandwidth_resolved) {
        let f = m.omega / (2.0 * std::f64::consts::PI);
        out.push(format!(
            "mode at {f:.6} Hz (damping {:.3e}): the record ({:.1} s) is shorter than 1/(2 zeta f) = {:.1} s, its half-power bandwidth is not resolved; its damping rests on the fit's model structure (std dev {:.2e})",
            m.zeta,
            settings.duration_s,
            1.0 / (2.0 * m.zeta * f),
            m.zeta_std.unwrap_or(f64::NAN)
        ));
    }
    out.extend(std_warnings(modes));
    let w: Vec<f64> = fit.omega.clone();
    let (_, resid) = modal::linear_fit(data, &w, &fit.zeta)?;
    let n = resid.nrows();
    for (o, name) in names.iter().enumerate() {
        let c = resid.column(o);
        let e0 = c.norm_squared();
        let yn = data.y.column(o).norm_squared();
        if e0 <= 1e-18 * yn || n < 3 {
            continue; // noise-free: the residual is rounding
        }
        let e1: f64 = (1..n).map(|k| c[k] * c[k - 1]).sum();
        let rho = e1 / e0;
        if rho.abs() > 5.0 / (n as f64).sqrt() + 0.05 {
            out.push(format!(
                "output `{name}`: the fit residual is not white (lag-1 autocorrelation {rho:.3}): unmodelled dynamics or coloured noise; the standard deviations assume white noise and are then optimistic"
            ));
        }
    }
    Ok(out)
}

/// The identified modal model: one mode per flexible mode (rank-one shapes), and as many
/// `omega = 0` modes as the rigid-body residue's rank. `inputs` and `outputs` are the DOFs
/// of the records' columns, in order.
pub fn to_model(
    ident: &Identification,
    name: &str,
    inputs: Vec<Dof>,
    outputs: Vec<Dof>,
) -> ModalModel {
    let (m, l) = (inputs.len(), outputs.len());
    let mut cols_in: Vec<Vec<f64>> = Vec::new();
    let mut cols_out: Vec<Vec<f64>> = Vec::new();
    let (mut omega, mut zeta) = (Vec::new(), Vec::new());
    for mode in &ident.modes {
        let svd = mode.residue.clone().svd(true, true);
        let (u, vt) = (svd.u.expect("computed"), svd.v_t.expect("computed"));
        let smax = svd.singular_values.max();
        let rank = if mode.omega == 0.0 {
            svd.singular_values
                .iter()
                .filter(|&&s| s > 1e-8 * smax && s > 0.0)
                .count()
        } else {
            1
        };
        for k in 0..rank {
            let s = svd.singular_values[k].sqrt();
            let mut pin: Vec<f64> = (0..m).map(|j| s * vt[(k, j)]).collect();
            let mut pout: Vec<f64> = (0..l).map(|o| s * u[(o, k)]).collect();
            let big = pin
                .iter()
                .copied()
                .fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
            if big < 0.0 {
                pin.iter_mut().for_each(|v| *v = -*v);
                pout.iter_mut().for_each(|v| *v = -*v);
            }
            cols_in.push(pin);
            cols_out.push(pout);
            omega.push(mode.omega);
            zeta.push(mode.zeta);
        }
    }
    let n = omega.len();
    ModalModel {
        name: name.to_string(),
        omega,
        zeta,
        phi_in: DMatrix::from_fn(m, n, |j, i| cols_in[i][j]),
        phi_out: DMatrix::from_fn(l, n, |o, i| cols_out[i][o]),
        inputs,
        outputs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A variance that is negative, zero, NaN or infinite has no standard deviation (the
    /// old `max(0).sqrt()` reported 0, a falsely exact parameter), and is warned.
    #[test]
    fn variances_not_finite_and_positive_are_unavailable_and_warned() {
        assert_eq!(std_dev(4.0), Some(2.0));
        for v in [-1e-30, 0.0, f64::NAN, f64::INFINITY, -f64::INFINITY] {
            assert_eq!(std_dev(v), None, "{v}");
        }
        let mode = |omega_std, zeta_std| IdentifiedMode {
            omega: std::f64::consts::TAU,
            zeta: 0.01,
            omega_std,
            zeta_std,
            residue: DMatrix::from_element(1, 1, 1.0),
            rank_one_share: 1.0,
            significance: 100.0,
            stabilisation: Some(1.0),
            bandwidth_resolved: true,
        };
        let w = std_warnings(&[mode(Some(1e-3), Some(1e-4)), mode(Some(1e-3), None)]);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with("mode at 1.000000 Hz") && w[0].contains("its damping"));
        let json = report::mode_json_for_test(&mode(None, Some(1e-4)));
        assert!(json["frequency_std_hz"].is_null(), "{json}");
        assert!(json["damping_std"].is_number(), "{json}");
    }
}
