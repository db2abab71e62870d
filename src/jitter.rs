//! Sliding-window peak-to-peak jitter and windowed RMS, streaming.
//!
//! The report's jitter (short windows) and stability (long windows) measure is
//! the *sliding-window peak-to-peak*: for a window of `W` seconds,
//!
//! ```text
//! J(W) = max over every window [t, t + W] inside the record of (max - min) of the signal.
//! ```
//!
//! A window of `W` seconds at sample spacing `dt` spans
//! [`window_samples`]`(W, dt) = round(W / dt) + 1` samples (both ends count).
//! A record shorter than the window has one window only, the whole record; the
//! result then carries `clamped = true`.
//!
//! The second metric is the RMS about the window mean,
//! `sqrt(mean((x - mean(x))^2))` over the same windows, maximised the same way.
//!
//! Everything streams: [`PeakToPeak`] keeps two monotonic deques (O(1)
//! amortised per sample, at most `w` entries each), [`JitterMeter`] runs any
//! list of windows over one signal and keeps at most `max w + 1` samples for the
//! RMS, and [`JitterBank`] runs one meter per (case, channel) on the chunks
//! backends produce. [`brute_force_peak_to_peak`] and [`brute_force_rms`] are
//! the O(n w) references the tests compare against. See `docs/jitter.md`.
//!
//! ## Non-finite samples
//! A NaN or infinite sample *poisons* every window that contains it: the
//! peak-to-peak and RMS of such a window are NaN, and so is any maximum over
//! windows that includes it. Since every sample of a record lies in some full
//! window, one non-finite sample makes the whole result NaN; the history
//! ([`peak_to_peak_history`]) shows which windows were affected, and
//! [`JitterMeter::first_non_finite`] says where the first one was.

use std::collections::VecDeque;

use rayon::prelude::*;

use crate::error::{Error, Result};

/// The report's windows, seconds: 1 s jitter, 9 s, 60 s and 1000 s stability.
pub const DEFAULT_WINDOWS_S: [f64; 4] = [1.0, 9.0, 60.0, 1000.0];

/// Number of samples a window of `window_s` seconds spans at spacing `dt`,
/// counting both ends: `round(window_s / dt) + 1`.
///
/// The ratio is rounded to the nearest integer (halves away from zero), so a
/// ratio that float arithmetic leaves at `2.9999999999999996` (0.3 s at 0.1 s)
/// counts as 3 steps, 4 samples; a window that is not a whole number of steps is
/// taken as the nearest whole number. A window shorter than `dt / 2` is one
/// sample (peak-to-peak 0). Inputs are expected finite and positive
/// ([`JitterMeter::new`] checks them); a NaN ratio gives 1 and an enormous one
/// saturates at `usize::MAX`.
pub fn window_samples(window_s: f64, dt: f64) -> usize {
    let steps = (window_s / dt).round();
    // `as` saturates (NaN -> 0, too large -> usize::MAX), which is what we want here.
    (steps as usize).saturating_add(1)
}

/// Maximum that propagates NaN (`f64::max` would drop it).
fn nan_max(acc: f64, v: f64) -> f64 {
    if acc.is_nan() || v.is_nan() {
        f64::NAN
    } else {
        acc.max(v)
    }
}

/// Streaming sliding-window peak-to-peak over windows of `w` samples.
///
/// Each [`push`](Self::push) returns the peak-to-peak (max - min) of the window
/// of `w` samples ending at that sample; while fewer than `w` samples have been
/// seen, of all the samples so far. Two monotonic deques (a decreasing one for
/// the maximum, an increasing one for the minimum) give O(1) amortised time per
/// sample and hold at most `w` entries each: memory O(w), never O(record).
///
/// [`max_full`](Self::max_full) is the largest peak-to-peak over all *full*
/// windows (exactly `w` samples). If the record is shorter than the window
/// ([`clamped`](Self::clamped)), the whole record is the only window and
/// `max_full` is its peak-to-peak. Non-finite samples poison the windows that
/// contain them (module docs).
#[derive(Debug, Clone)]
pub struct PeakToPeak {
    w: usize,
    /// Samples seen.
    count: u64,
    /// (index, value), values strictly decreasing front to back: the front is the window maximum.
    max_q: VecDeque<(u64, f64)>,
    /// (index, value), values strictly increasing front to back: the front is the window minimum.
    min_q: VecDeque<(u64, f64)>,
    /// Index of the latest non-finite sample.
    last_bad: Option<u64>,
    /// Peak-to-peak of the latest window.
    latest: f64,
    /// Maximum over full windows so far (-inf before the first one, NaN once poisoned).
    best_full: f64,
}

impl PeakToPeak {
    /// A tracker for windows of `window_samples` samples (0 is taken as 1).
    pub fn new(window_samples: usize) -> Self {
        Self {
            w: window_samples.max(1),
            count: 0,
            max_q: VecDeque::new(),
            min_q: VecDeque::new(),
            last_bad: None,
            latest: f64::NAN,
            best_full: f64::NEG_INFINITY,
        }
    }

    /// The window length in samples.
    pub fn window_samples(&self) -> usize {
        self.w
    }

    /// Number of samples pushed so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds sample `x`; returns the peak-to-peak of the window ending at it
    /// (over all samples so far while the window is not yet full; NaN if the
    /// window holds a non-finite sample).
    pub fn push(&mut self, x: f64) -> f64 {
        let i = self.count;
        self.count += 1;
        // First index inside the window ending at i.
        let start = self.count.saturating_sub(self.w as u64);
        if x.is_finite() {
            // Equal values are popped too: the newer one outlives the older, so keeping it alone is enough.
            while self.max_q.back().is_some_and(|&(_, v)| v <= x) {
                self.max_q.pop_back();
            }
            self.max_q.push_back((i, x));
            while self.min_q.back().is_some_and(|&(_, v)| v >= x) {
                self.min_q.pop_back();
            }
            self.min_q.push_back((i, x));
        } else {
            // Kept out of the deques: comparisons with NaN would break their order.
            self.last_bad = Some(i);
        }
        while self.max_q.front().is_some_and(|&(j, _)| j < start) {
            self.max_q.pop_front();
        }
        while self.min_q.front().is_some_and(|&(j, _)| j < start) {
            self.min_q.pop_front();
        }
        let pp = match (self.last_bad, self.max_q.front(), self.min_q.front()) {
            (Some(b), _, _) if b >= start => f64::NAN,
            (_, Some(&(_, hi)), Some(&(_, lo))) => hi - lo,
            // Unreachable: a window without a bad sample holds at least one finite one.
            _ => f64::NAN,
        };
        self.latest = pp;
        if self.count >= self.w as u64 {
            self.best_full = nan_max(self.best_full, pp);
        }
        pp
    }

    /// Peak-to-peak of the latest window (NaN before the first sample).
    pub fn current(&self) -> f64 {
        self.latest
    }

    /// Whether the record so far is shorter than the window, so that the whole
    /// record is the only window (also true for an empty record).
    pub fn clamped(&self) -> bool {
        self.count < self.w as u64
    }

    /// The maximum peak-to-peak over all full windows; if the record is shorter
    /// than the window ([`clamped`](Self::clamped)), the peak-to-peak of the
    /// whole record. NaN for an empty record or one with a non-finite sample.
    pub fn max_full(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else if self.clamped() {
            // Nothing has left the window yet, so the latest window is the whole record.
            self.latest
        } else {
            self.best_full
        }
    }
}

/// The jitter of one signal over one window.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WindowJitter {
    /// The window, seconds, as asked for.
    pub window_s: f64,
    /// Maximum peak-to-peak over all full windows (whole record if clamped), signal units.
    pub peak_to_peak: f64,
    /// Maximum RMS about the window mean over all full windows (whole record if clamped).
    pub rms: f64,
    /// True when the record is shorter than the window: the whole record was the only window.
    pub clamped: bool,
}

/// Sliding mean and sum of squared deviations of one window: Welford add/remove
/// on shifted values.
///
/// Running sums `sum x`, `sum x^2` lose everything to cancellation on a signal
/// with a large offset. Two things prevent that here:
/// * every sample enters as `y = x - shift`, with `shift` a recent window mean
///   (or the first sample), so `y` is of the size of the signal's *variation*
///   and exact when the offset dominates (Sterbenz); the stored mean is then
///   of that size too and keeps full relative precision;
/// * Welford's update works with deviations from the running mean, and the
///   moments are recomputed exactly (shifted two-pass over the window) every `w`
///   samples, so the slow error build-up of removal spans at most `2 w` updates.
///
/// Recomputation costs O(w) every w samples: O(1) amortised.
#[derive(Debug, Clone)]
struct SlidingMoments {
    w: usize,
    /// Finite samples in the accumulators.
    n: usize,
    /// Reference subtracted from every sample.
    shift: f64,
    /// Mean of `x - shift` over the finite samples of the window.
    mean: f64,
    /// Sum of squared deviations from the mean.
    m2: f64,
    since_recompute: usize,
    latest: f64,
    best_full: f64,
}

impl SlidingMoments {
    fn new(w: usize) -> Self {
        Self {
            w,
            n: 0,
            shift: 0.0,
            mean: 0.0,
            m2: 0.0,
            since_recompute: 0,
            latest: f64::NAN,
            best_full: f64::NEG_INFINITY,
        }
    }

    fn add(&mut self, x: f64) {
        if self.n == 0 {
            // Nothing depends on the old shift: start from this sample.
            self.shift = x;
            self.mean = 0.0;
            self.m2 = 0.0;
        }
        let y = x - self.shift;
        self.n += 1;
        let d = y - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (y - self.mean);
    }

    /// Inverse of `add`: mean_old = mean + (mean - y) / (n - 1), m2_old = m2 - (y - mean_old)(y - mean).
    fn remove(&mut self, x: f64) {
        if self.n <= 1 {
            self.n = 0;
            self.mean = 0.0;
            self.m2 = 0.0;
            return;
        }
        let y = x - self.shift;
        self.n -= 1;
        let d = y - self.mean;
        self.mean -= d / self.n as f64;
        self.m2 -= d * (y - self.mean);
    }

    /// Exact moments of the finite values of `window` (two passes about the
    /// current shift), then re-centres the shift on the window mean.
    fn recompute(&mut self, window: impl Iterator<Item = f64> + Clone) {
        let shift = self.shift;
        let finite = window.filter(|x| x.is_finite()).map(move |x| x - shift);
        let (n, sum) = finite
            .clone()
            .fold((0usize, 0.0), |(n, s), y| (n + 1, s + y));
        if n == 0 {
            (self.n, self.mean, self.m2) = (0, 0.0, 0.0);
        } else {
            let mean = sum / n as f64;
            self.m2 = finite.map(|y| (y - mean) * (y - mean)).sum();
            self.n = n;
            // The moments are now about the new shift, whose mean is 0 by construction
            // (up to the rounding of shift + mean, which only moves the reference point).
            let new_shift = shift + mean;
            self.mean = mean - (new_shift - shift);
            self.shift = new_shift;
        }
        self.since_recompute = 0;
    }
}

/// One window of a [`JitterMeter`].
#[derive(Debug, Clone)]
struct MeterWindow {
    window_s: f64,
    pp: PeakToPeak,
    moments: SlidingMoments,
}

/// Jitter of one signal over many windows at once, streaming.
///
/// Push samples one at a time or in slices of any size (the results do not
/// depend on how the record is split), then [`finish`](Self::finish). Memory is
/// O(max window) (a ring of the last `max w + 1` samples, grown only as the
/// record does, plus the deques of each window), time O(1) amortised per
/// sample and window.
#[derive(Debug, Clone)]
pub struct JitterMeter {
    dt: f64,
    windows: Vec<MeterWindow>,
    /// The last `cap` samples, sample `i` at `i % cap`; grows up to `cap` as samples arrive.
    ring: Vec<f64>,
    cap: usize,
    count: u64,
    first_bad: Option<u64>,
    last_bad: Option<u64>,
}

impl JitterMeter {
    /// A meter for sample spacing `dt` seconds and windows `windows_s` seconds
    /// (duplicates allowed, order kept in [`finish`](Self::finish)).
    ///
    /// Errors (place `windows`) if the list is empty, a window is not a finite
    /// positive number, or `dt` is not.
    pub fn new(dt: f64, windows_s: &[f64]) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::input(
                "windows",
                format!("sample spacing dt must be a positive number of seconds, got {dt}"),
            ));
        }
        if windows_s.is_empty() {
            return Err(Error::input("windows", "need at least one window"));
        }
        if let Some(&bad) = windows_s.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
            return Err(Error::input(
                "windows",
                format!("a window must be a positive number of seconds, got {bad}"),
            ));
        }
        let windows: Vec<MeterWindow> = windows_s
            .iter()
            .map(|&window_s| {
                let w = window_samples(window_s, dt);
                MeterWindow {
                    window_s,
                    pp: PeakToPeak::new(w),
                    moments: SlidingMoments::new(w),
                }
            })
            .collect();
        let max_w = windows
            .iter()
            .map(|m| m.pp.window_samples())
            .max()
            .unwrap_or(1);
        Ok(Self {
            dt,
            windows,
            ring: Vec::new(),
            cap: max_w.saturating_add(1),
            count: 0,
            first_bad: None,
            last_bad: None,
        })
    }

    /// Sample spacing, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The windows, seconds, in the order given.
    pub fn windows_s(&self) -> Vec<f64> {
        self.windows.iter().map(|m| m.window_s).collect()
    }

    /// The window lengths in samples ([`window_samples`] of each window).
    pub fn window_lengths(&self) -> Vec<usize> {
        self.windows.iter().map(|m| m.pp.window_samples()).collect()
    }

    /// Number of samples pushed so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Index of the first non-finite sample, if any (it makes every result NaN).
    pub fn first_non_finite(&self) -> Option<u64> {
        self.first_bad
    }

    fn ring_at(&self, i: u64) -> f64 {
        self.ring[(i % self.cap as u64) as usize]
    }

    /// Adds one sample.
    pub fn push(&mut self, x: f64) {
        let i = self.count;
        if !x.is_finite() {
            self.first_bad.get_or_insert(i);
            self.last_bad = Some(i);
        }
        // Take the leaving samples before `x` overwrites the oldest slot (cap > every w keeps them all).
        for k in 0..self.windows.len() {
            let w = self.windows[k].moments.w as u64;
            let leaving = (i >= w).then(|| self.ring_at(i - w));
            let m = &mut self.windows[k].moments;
            if let Some(y) = leaving.filter(|y| y.is_finite()) {
                m.remove(y);
            }
            if x.is_finite() {
                m.add(x);
            }
            m.since_recompute += 1;
        }
        let slot = (i % self.cap as u64) as usize;
        if slot == self.ring.len() {
            if self.ring.len() == self.ring.capacity() {
                // Grow geometrically but never past `cap`.
                let extra = self.ring.len().max(16).min(self.cap - self.ring.len());
                self.ring.reserve_exact(extra);
            }
            self.ring.push(x);
        } else {
            self.ring[slot] = x;
        }
        self.count += 1;
        let count = self.count;
        let (ring, cap, last_bad) = (&self.ring, self.cap as u64, self.last_bad);
        for mw in &mut self.windows {
            let w = mw.moments.w;
            let start = count.saturating_sub(w as u64);
            if mw.moments.since_recompute >= w {
                mw.moments
                    .recompute((start..count).map(|j| ring[(j % cap) as usize]));
            }
            mw.pp.push(x);
            let m = &mut mw.moments;
            let rms = if last_bad.is_some_and(|b| b >= start) {
                f64::NAN
            } else {
                // Rounding can leave a tiny negative m2 where the true value is 0.
                (m.m2.max(0.0) / m.n as f64).sqrt()
            };
            m.latest = rms;
            if count >= w as u64 {
                m.best_full = nan_max(m.best_full, rms);
            }
        }
    }

    /// Adds samples in order; the same as pushing them one by one.
    pub fn push_slice(&mut self, xs: &[f64]) {
        for &x in xs {
            self.push(x);
        }
    }

    /// The results so far, one per window in the order given to [`new`](Self::new).
    /// An empty record gives NaN values with `clamped = true`.
    pub fn finish(&self) -> Vec<WindowJitter> {
        self.windows
            .iter()
            .map(|mw| {
                let clamped = mw.pp.clamped();
                let rms = if self.count == 0 {
                    f64::NAN
                } else if clamped {
                    mw.moments.latest
                } else {
                    mw.moments.best_full
                };
                WindowJitter {
                    window_s: mw.window_s,
                    peak_to_peak: mw.pp.max_full(),
                    rms,
                    clamped,
                }
            })
            .collect()
    }
}

/// Peak-to-peak of the window of `window_samples` samples ending at each sample
/// (shorter windows, over all samples so far, for the first `window_samples - 1`),
/// for plots. Same length as `signal`; NaN where the window holds a non-finite sample.
pub fn peak_to_peak_history(signal: &[f64], window_samples: usize) -> Vec<f64> {
    let mut t = PeakToPeak::new(window_samples);
    signal.iter().map(|&x| t.push(x)).collect()
}

/// The windows the brute-force references visit: every full window, or the whole record if shorter.
fn brute_windows(signal: &[f64], window_samples: usize) -> impl Iterator<Item = &[f64]> {
    let w = window_samples.max(1).min(signal.len().max(1));
    signal.windows(w)
}

/// Reference for tests, O(n w): the maximum over every full window of
/// `window_samples` samples of (max - min), by scanning each window; the whole
/// record if it is shorter than the window. NaN for an empty signal or if any
/// window holds a non-finite sample.
pub fn brute_force_peak_to_peak(signal: &[f64], window_samples: usize) -> f64 {
    if signal.is_empty() {
        return f64::NAN;
    }
    brute_windows(signal, window_samples).fold(f64::NEG_INFINITY, |acc, win| {
        let pp = if win.iter().all(|x| x.is_finite()) {
            let hi = win.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lo = win.iter().copied().fold(f64::INFINITY, f64::min);
            hi - lo
        } else {
            f64::NAN
        };
        nan_max(acc, pp)
    })
}

/// Reference for tests, O(n w): the maximum over every full window of
/// `window_samples` samples of the RMS about the window mean,
/// `sqrt(sum((x - mean)^2) / w)`, two passes per window about its first
/// sample (so an offset cancels before any sum); the whole record if
/// it is shorter than the window. NaN for an empty signal or if any window
/// holds a non-finite sample.
pub fn brute_force_rms(signal: &[f64], window_samples: usize) -> f64 {
    if signal.is_empty() {
        return f64::NAN;
    }
    brute_windows(signal, window_samples).fold(f64::NEG_INFINITY, |acc, win| {
        // Shifted by the window's first sample so that a large offset cancels exactly first.
        let n = win.len() as f64;
        let x0 = win[0];
        let mean = win.iter().map(|x| x - x0).sum::<f64>() / n;
        let ss: f64 = win.iter().map(|x| (x - x0 - mean) * (x - x0 - mean)).sum();
        nan_max(acc, (ss / n).sqrt())
    })
}

/// Below this many samples in a chunk, [`JitterBank::push_chunk`] stays on one thread
/// (rayon's per-task overhead of a few microseconds would dominate).
const PAR_MIN_SAMPLES: usize = 1 << 14;

/// One [`JitterMeter`] per (case, channel), fed with the backends' output chunks.
///
/// Results are deterministic: each meter sees its own samples in order on one
/// thread, whatever the thread count or chunk sizes.
#[derive(Debug, Clone)]
pub struct JitterBank {
    n_cases: usize,
    n_channels: usize,
    /// `[case][channel]`.
    meters: Vec<JitterMeter>,
}

impl JitterBank {
    /// A bank of `n_cases x n_channels` meters, all with spacing `dt` and windows `windows_s`.
    /// Errors as [`JitterMeter::new`], or (place `jitter bank`) for zero cases or channels.
    pub fn new(n_cases: usize, n_channels: usize, dt: f64, windows_s: &[f64]) -> Result<Self> {
        if n_cases == 0 || n_channels == 0 {
            return Err(Error::input(
                "jitter bank",
                format!("need at least one case and one channel, got {n_cases} x {n_channels}"),
            ));
        }
        let meter = JitterMeter::new(dt, windows_s)?;
        Ok(Self {
            n_cases,
            n_channels,
            meters: vec![meter; n_cases * n_channels],
        })
    }

    /// Number of cases.
    pub fn n_cases(&self) -> usize {
        self.n_cases
    }

    /// Number of channels per case.
    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    /// Feeds `steps` samples of every case and channel, laid out
    /// `[case][step][channel]` as backends write their outputs.
    /// Errors (place `jitter bank: chunk`) if `data` is not `n_cases * steps * n_channels` long.
    pub fn push_chunk(&mut self, data: &[f64], steps: usize) -> Result<()> {
        let (b, p) = (self.n_cases, self.n_channels);
        let want = b * steps * p;
        if data.len() != want {
            return Err(Error::input(
                "jitter bank: chunk",
                format!(
                    "has {} values, expected {want} ({b} cases x {steps} steps x {p} channels)",
                    data.len()
                ),
            ));
        }
        if steps == 0 {
            return Ok(());
        }
        let feed = |(meters, case_data): (&mut [JitterMeter], &[f64])| {
            // Channel-outer keeps one meter's state hot in cache while it walks its strided samples.
            for (ch, meter) in meters.iter_mut().enumerate() {
                for s in 0..steps {
                    meter.push(case_data[s * p + ch]);
                }
            }
        };
        if b > 1 && data.len() >= PAR_MIN_SAMPLES {
            self.meters
                .par_chunks_mut(p)
                .zip(data.par_chunks(steps * p))
                .for_each(feed);
        } else {
            self.meters
                .chunks_mut(p)
                .zip(data.chunks(steps * p))
                .for_each(feed);
        }
        Ok(())
    }

    /// Feeds `steps` samples of every case from rows of `stride` values laid out
    /// `[case][step][stride]` (a backend's whole output chunk): the bank's channel `ch`
    /// reads column `ch` of each row, the columns from `n_channels` on are skipped, so no
    /// copy of the wanted columns is needed.
    ///
    /// Unlike [`push_chunk`](Self::push_chunk), the cases go to the current rayon pool
    /// whatever the chunk size (callers that already run in a pool of their choice,
    /// with a few hundred samples per case, gain from it). Each meter still sees its
    /// own samples in order on one thread: the results are those of `push_chunk` on the
    /// extracted columns, bit for bit, for any thread count.
    ///
    /// Errors (place `jitter bank: chunk`) if `stride < n_channels` or `data` is not
    /// `n_cases * steps * stride` long.
    pub fn push_rows_parallel(&mut self, data: &[f64], steps: usize, stride: usize) -> Result<()> {
        let (b, p) = (self.n_cases, self.n_channels);
        let want = b * steps * stride;
        if stride < p || data.len() != want {
            return Err(Error::input(
                "jitter bank: chunk",
                format!(
                    "has {} values in rows of {stride}, expected {b} cases x {steps} steps x rows of at least {p} channels",
                    data.len()
                ),
            ));
        }
        if steps == 0 {
            return Ok(());
        }
        self.meters
            .par_chunks_mut(p)
            .zip(data.par_chunks(steps * stride))
            .for_each(|(meters, case_data)| {
                for (ch, meter) in meters.iter_mut().enumerate() {
                    for row in case_data.chunks_exact(stride) {
                        meter.push(row[ch]);
                    }
                }
            });
        Ok(())
    }

    /// The meter of `case`, `channel`, if both are in range.
    pub fn meter(&self, case: usize, channel: usize) -> Option<&JitterMeter> {
        (case < self.n_cases && channel < self.n_channels)
            .then(|| &self.meters[case * self.n_channels + channel])
    }

    /// The results of `case`, `channel` ([`JitterMeter::finish`]).
    /// Errors (place `jitter bank`) if either is out of range.
    pub fn results(&self, case: usize, channel: usize) -> Result<Vec<WindowJitter>> {
        self.meter(case, channel)
            .map(JitterMeter::finish)
            .ok_or_else(|| {
                Error::input(
                    "jitter bank",
                    format!(
                        "no case {case} channel {channel} (the bank has {} cases x {} channels)",
                        self.n_cases, self.n_channels
                    ),
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    /// Relative-to-range tolerance on RMS^2 for moderate signals: Welford's
    /// updates each err by a few eps * range^2 and the moments are recomputed
    /// every w samples, so m2 / w errs by about 10 eps range^2 ~ 2e-15 range^2;
    /// 1e-12 leaves a wide margin and is still far below any real discrepancy.
    const RMS_SQ_TOL: f64 = 1e-12;

    fn range(xs: &[f64]) -> f64 {
        let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
        hi - lo
    }

    fn assert_rms_close(got: f64, want: f64, scale: f64) {
        let tol = RMS_SQ_TOL * scale * scale + 1e-300;
        assert!(
            (got * got - want * want).abs() <= tol,
            "rms {got} vs brute force {want} (scale {scale})"
        );
    }

    /// Simple deterministic generator so the non-proptest tests need no seed handling.
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn window_sample_counts() {
        assert_eq!(window_samples(1.0, 0.1), 11);
        // 0.3 / 0.1 = 2.9999999999999996 in f64: must count as 3 steps.
        assert_eq!(window_samples(0.3, 0.1), 4);
        assert_eq!(window_samples(0.7, 0.1), 8);
        assert_eq!(window_samples(9.0, 1e-3), 9001);
        assert_eq!(window_samples(1000.0, 0.005), 200_001);
        assert_eq!(window_samples(0.04, 0.1), 1);
        assert_eq!(window_samples(0.25, 0.1), 4); // 2.5 steps: half rounds up
        assert_eq!(window_samples(1e300, 1e-300), usize::MAX);
        for k in 1..2000u32 {
            let dt = 1e-3;
            assert_eq!(window_samples(k as f64 * dt, dt), k as usize + 1, "k = {k}");
        }
    }

    #[test]
    fn meter_rejects_bad_input() {
        for (dt, ws) in [
            (0.0, vec![1.0]),
            (-1.0, vec![1.0]),
            (f64::NAN, vec![1.0]),
            (f64::INFINITY, vec![1.0]),
            (0.01, vec![]),
            (0.01, vec![1.0, 0.0]),
            (0.01, vec![-2.0]),
            (0.01, vec![f64::NAN]),
            (0.01, vec![f64::INFINITY]),
        ] {
            match JitterMeter::new(dt, &ws) {
                Err(Error::Input { place, .. }) => assert_eq!(place, "windows"),
                other => panic!("dt {dt} windows {ws:?}: expected an input error, got {other:?}"),
            }
        }
        assert!(JitterMeter::new(0.01, &DEFAULT_WINDOWS_S).is_ok());
        assert!(JitterBank::new(0, 1, 0.01, &[1.0]).is_err());
        assert!(JitterBank::new(1, 0, 0.01, &[1.0]).is_err());
    }

    #[test]
    fn small_hand_example() {
        let x = [0.0, 3.0, 1.0, -2.0, 5.0, 5.0, 4.0];
        // Windows of 3: [0,3,1]=3 [3,1,-2]=5 [1,-2,5]=7 [-2,5,5]=7 [5,5,4]=1.
        let h = peak_to_peak_history(&x, 3);
        assert_eq!(h, vec![0.0, 3.0, 3.0, 5.0, 7.0, 7.0, 1.0]);
        let mut t = PeakToPeak::new(3);
        for &v in &x {
            t.push(v);
        }
        assert_eq!(t.max_full(), 7.0);
        assert!(!t.clamped());
        assert_eq!(brute_force_peak_to_peak(&x, 3), 7.0);
        // Largest RMS is that of [-2,5,5] about its mean 8/3: sqrt((14^2 + 7^2 + 7^2) / 9 / 3) = sqrt(294/27).
        let want = (294.0f64 / 27.0).sqrt();
        assert!((brute_force_rms(&x, 3) - want).abs() < 1e-14);
        let mut m = JitterMeter::new(1.0, &[2.0]).unwrap();
        m.push_slice(&x);
        let r = &m.finish()[0];
        assert_eq!(r.peak_to_peak, 7.0);
        assert!((r.rms - want).abs() < 1e-14, "{}", r.rms);
    }

    #[test]
    fn clamped_record_shorter_than_window() {
        let mut seed = 7;
        let x: Vec<f64> = (0..50).map(|_| lcg(&mut seed) * 4.0 - 1.0).collect();
        let mut t = PeakToPeak::new(100);
        assert!(t.clamped() && t.max_full().is_nan(), "empty record");
        for &v in &x {
            t.push(v);
        }
        assert!(t.clamped());
        assert_eq!(t.max_full(), range(&x));
        // 50 samples at 0.1 s span 4.9 s: a 10 s window is clamped, a 4.9 s one (50 samples) is not.
        let mut m = JitterMeter::new(0.1, &[10.0, 4.9, 1.0]).unwrap();
        m.push_slice(&x);
        let r = m.finish();
        assert!(r[0].clamped && !r[1].clamped && !r[2].clamped);
        assert_eq!(r[0].peak_to_peak, range(&x));
        assert_eq!(r[1].peak_to_peak, range(&x));
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert_rms_close(r[0].rms, rms, range(&x));
        assert_rms_close(r[1].rms, rms, range(&x));
        assert_eq!(r[0].window_s, 10.0);
        let empty = JitterMeter::new(0.1, &[1.0]).unwrap().finish();
        assert!(empty[0].clamped && empty[0].peak_to_peak.is_nan() && empty[0].rms.is_nan());
    }

    #[test]
    fn non_finite_poisons_its_windows() {
        let mut x: Vec<f64> = (0..30).map(|i| (i as f64 * 0.7).sin()).collect();
        x[10] = f64::NAN;
        let h = peak_to_peak_history(&x, 5);
        for (i, v) in h.iter().enumerate() {
            // Window ending at i covers i-4..=i: poisoned exactly for i in 10..=14.
            assert_eq!(v.is_nan(), (10..=14).contains(&i), "sample {i}: {v}");
        }
        assert!(brute_force_peak_to_peak(&x, 5).is_nan());
        let mut m = JitterMeter::new(1.0, &[4.0, 100.0]).unwrap();
        x[20] = f64::INFINITY;
        m.push_slice(&x);
        assert_eq!(m.first_non_finite(), Some(10));
        assert!(m
            .finish()
            .iter()
            .all(|r| r.peak_to_peak.is_nan() && r.rms.is_nan()));
    }

    #[test]
    fn sinusoid_closed_form() {
        let (a, f, dt) = (2.0, 0.5, 1e-3);
        let phase = 0.37;
        let x: Vec<f64> = (0..20_000)
            .map(|k| a * (2.0 * PI * f * k as f64 * dt + phase).sin())
            .collect();
        // Sampling tolerance: the best sample is within dt/2 of the true extremum
        // (or of the optimal window centre), which costs at most a factor
        // cos(pi f dt) ~ 1 - (pi f dt)^2 / 2 on each extreme, i.e. 2A (pi f dt)^2 / 2 in p-p.
        let samp = a * (PI * f * dt).powi(2);
        // A window longer than a period (2 s) sees both extremes: 2A.
        for w_s in [2.5, 5.0, 9.0] {
            let pp = brute_force_peak_to_peak(&x, window_samples(w_s, dt));
            let mut m = JitterMeter::new(dt, &[w_s]).unwrap();
            m.push_slice(&x);
            let r = &m.finish()[0];
            assert_eq!(r.peak_to_peak, pp);
            assert!(
                pp <= 2.0 * a + 1e-12 && pp >= 2.0 * a - samp - 1e-12,
                "W {w_s}: {pp}"
            );
        }
        // A window shorter than half a period, centred on a zero crossing: 2A sin(pi f W).
        // Its centre falls within dt/2 of a crossing, so the same cos(pi f dt) factor bounds the loss.
        for w_s in [0.1, 0.4, 0.9] {
            let want = 2.0 * a * (PI * f * w_s).sin();
            let mut t = PeakToPeak::new(window_samples(w_s, dt));
            for &v in &x {
                t.push(v);
            }
            let pp = t.max_full();
            let tol = want * (PI * f * dt).powi(2) / 2.0 + 1e-12;
            assert!(
                pp <= want + 1e-12 && pp >= want - tol,
                "W {w_s}: {pp} vs {want} (tol {tol})"
            );
        }
        // RMS over 5 whole periods (10 s = 10000 steps, w = 10001 samples). Over any 10000
        // consecutive samples (2000 per period) sum x = 0 and sum x^2 = 5000 A^2 exactly, so
        // with x_e the extra sample, rms^2 - A^2/2 = (x_e^2 (1 - 1/w) - A^2/2) / w, in
        // [-A^2/(2w), A^2/(2w)]; dividing by rms + A/sqrt2 >= A/sqrt2 gives |rms - A/sqrt2| <= A/(sqrt2 w).
        let w = window_samples(10.0, dt);
        let mut m = JitterMeter::new(dt, &[10.0]).unwrap();
        m.push_slice(&x);
        let rms = m.finish()[0].rms;
        let tol = a / (2f64.sqrt() * w as f64);
        assert!((rms - a / 2f64.sqrt()).abs() <= tol, "rms {rms} tol {tol}");
    }

    #[test]
    fn rms_with_large_dc_offset() {
        // 1e8 offset with a 1e-3 signal. Naive sliding sums of x and x^2 lose everything:
        // sum x^2 ~ 1e16 w, whose rounding (~ w) dwarfs the true sum of squared deviations
        // (~ 5e-8 w). Here x - shift is exact (Sterbenz) and the moments are about 1e-3 in size,
        // so they keep nearly full relative precision; the reference is shifted the same way.
        // Tolerance 1e-12 relative: measured <= 5e-16, and the naive scheme is off by > 100 %.
        let mut seed = 42;
        let offset = 1e8;
        let x: Vec<f64> = (0..20_000)
            .map(|k| offset + 1e-3 * ((k as f64 * 0.013).sin() + 0.5 * (lcg(&mut seed) - 0.5)))
            .collect();
        for w in [2usize, 17, 200, 1500] {
            let want = brute_force_rms(&x, w);
            let mut m = JitterMeter::new(1.0, &[(w - 1) as f64]).unwrap();
            m.push_slice(&x);
            let got = m.finish()[0].rms;
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "w {w}: {got} vs {want}"
            );
            // The test can fail: the naive running-sum scheme is nowhere near.
            let mut s1 = 0.0;
            let mut s2 = 0.0;
            let mut naive = f64::NEG_INFINITY;
            for (i, &v) in x.iter().enumerate() {
                s1 += v;
                s2 += v * v;
                if i >= w {
                    s1 -= x[i - w];
                    s2 -= x[i - w] * x[i - w];
                }
                if i + 1 >= w {
                    let n = w as f64;
                    naive = naive.max(((s2 - s1 * s1 / n) / n).max(0.0).sqrt());
                }
            }
            assert!(
                ((naive - want) / want).abs() > 1.0,
                "naive {naive} unexpectedly close to {want}"
            );
        }
    }

    #[test]
    fn rms_stays_accurate_over_a_long_decaying_record() {
        // A loud start then a quiet tail: error from removing the loud samples must not leak
        // into the quiet windows (the periodic recompute bounds it). Compare every window's
        // final value via a meter fed only the tail as well.
        let dt = 1e-2;
        let x: Vec<f64> = (0..60_000)
            .map(|k| {
                let t = k as f64 * dt;
                1e3 * (-t / 20.0).exp() * (2.0 * PI * 0.2 * t).sin() + 3.0 + 1e-4 * (7.1 * t).sin()
            })
            .collect();
        let w = window_samples(1.0, dt);
        let mut m = JitterMeter::new(dt, &[1.0]).unwrap();
        m.push_slice(&x);
        assert_rms_close(m.finish()[0].rms, brute_force_rms(&x, w), range(&x));
        // The current window's moments at the end must match a fresh two-pass over that window.
        let tail = &x[x.len() - w..];
        let mean = tail.iter().sum::<f64>() / w as f64;
        let want = (tail.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / w as f64).sqrt();
        let got = m.windows[0].moments.latest;
        assert!(
            ((got - want) / want).abs() < 1e-6,
            "tail rms {got} vs {want}"
        );
    }

    #[test]
    fn bank_matches_independent_meters() {
        let (b, p, dt) = (5, 3, 0.01);
        let windows = [0.05, 0.3, 2.0];
        let total = 1300;
        let mut seed = 3;
        // [case][step][channel] over the whole record.
        let all: Vec<f64> = (0..b * total * p).map(|_| lcg(&mut seed) - 0.5).collect();
        let sample = |c: usize, s: usize, ch: usize| all[(c * total + s) * p + ch];
        let mut bank = JitterBank::new(b, p, dt, &windows).unwrap();
        // Uneven chunks, one big enough to take the parallel path.
        let mut s0 = 0;
        for steps in [1, 0, 37, 5, 1200, 57] {
            let chunk: Vec<f64> = (0..b)
                .flat_map(|c| (s0..s0 + steps).flat_map(move |s| (0..p).map(move |ch| (c, s, ch))))
                .map(|(c, s, ch)| sample(c, s, ch))
                .collect();
            bank.push_chunk(&chunk, steps).unwrap();
            s0 += steps;
        }
        assert_eq!(s0, total);
        for c in 0..b {
            for ch in 0..p {
                let sig: Vec<f64> = (0..total).map(|s| sample(c, s, ch)).collect();
                let mut m = JitterMeter::new(dt, &windows).unwrap();
                m.push_slice(&sig);
                assert_eq!(
                    bank.results(c, ch).unwrap(),
                    m.finish(),
                    "case {c} channel {ch}"
                );
            }
        }
        assert!(bank.results(b, 0).is_err() && bank.results(0, p).is_err());
        assert!(matches!(
            bank.push_chunk(&[0.0; 4], 1),
            Err(Error::Input { .. })
        ));
    }

    #[test]
    fn parallel_row_push_matches_push_chunk_for_any_thread_count() {
        // Rows of 4 values, of which the bank (2 channels) reads the first 2; uneven chunks.
        let (b, p, stride, dt) = (7, 2, 4, 0.01);
        let windows = [0.05, 0.3];
        let mut seed = 11;
        let chunks: Vec<(usize, Vec<f64>)> = [3, 0, 100, 1, 250]
            .iter()
            .map(|&steps| {
                let rows: Vec<f64> = (0..b * steps * stride)
                    .map(|_| lcg(&mut seed) - 0.5)
                    .collect();
                (steps, rows)
            })
            .collect();
        let mut want = JitterBank::new(b, p, dt, &windows).unwrap();
        for (steps, rows) in &chunks {
            let cols: Vec<f64> = rows
                .chunks_exact(stride)
                .flat_map(|r| r[..p].to_vec())
                .collect();
            want.push_chunk(&cols, *steps).unwrap();
        }
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut got = JitterBank::new(b, p, dt, &windows).unwrap();
            pool.install(|| {
                for (steps, rows) in &chunks {
                    got.push_rows_parallel(rows, *steps, stride).unwrap();
                }
            });
            for c in 0..b {
                for ch in 0..p {
                    let (g, w) = (got.results(c, ch).unwrap(), want.results(c, ch).unwrap());
                    for (g, w) in g.iter().zip(&w) {
                        assert_eq!(g.peak_to_peak.to_bits(), w.peak_to_peak.to_bits());
                        assert_eq!(g.rms.to_bits(), w.rms.to_bits());
                    }
                    assert_eq!(g, w, "{threads} threads, case {c} channel {ch}");
                }
            }
        }
        let mut bank = JitterBank::new(b, p, dt, &windows).unwrap();
        assert!(matches!(
            bank.push_rows_parallel(&[0.0; 7], 1, 1),
            Err(Error::Input { .. })
        ));
        assert!(matches!(
            bank.push_rows_parallel(&[0.0; 27], 1, 4),
            Err(Error::Input { .. })
        ));
    }

    fn signal_strategy() -> impl Strategy<Value = Vec<f64>> {
        let random = prop::collection::vec(-1e3..1e3f64, 1..2000);
        // Few distinct levels: long runs of repeated equal values.
        let levels =
            prop::collection::vec(prop::sample::select(vec![-1.0, 0.0, 0.5, 2.0]), 1..2000);
        let constant = (-1e3..1e3f64, 1..2000usize).prop_map(|(c, n)| vec![c; n]);
        let monotone = (prop::collection::vec(0.0..10.0f64, 1..2000), any::<bool>()).prop_map(
            |(steps, up)| {
                let mut acc = 0.0;
                steps
                    .iter()
                    .map(|s| {
                        acc += if up { *s } else { -*s };
                        acc
                    })
                    .collect()
            },
        );
        prop_oneof![random, levels, constant, monotone]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn streaming_matches_brute_force(x in signal_strategy(), w in 1usize..200) {
            // p-p: the deques pick the same extreme samples as the scan, and the single
            // subtraction rounds the same way, so the results are bitwise equal.
            let mut t = PeakToPeak::new(w);
            let hist: Vec<f64> = x.iter().map(|&v| t.push(v)).collect();
            prop_assert_eq!(t.max_full(), brute_force_peak_to_peak(&x, w));
            prop_assert_eq!(t.clamped(), x.len() < w);
            prop_assert_eq!(&hist, &peak_to_peak_history(&x, w));
            // The history at a few positions against a direct scan of that window.
            for i in [0, x.len() / 3, x.len() / 2, x.len() - 1] {
                let lo = (i + 1).saturating_sub(w);
                prop_assert_eq!(hist[i], range(&x[lo..=i]));
            }
            // Window of w samples at dt = 1 s is W = w - 1 seconds; add a second window.
            let mut m = JitterMeter::new(1.0, &[(w - 1).max(1) as f64, w as f64 / 2.0 + 0.1]).unwrap();
            m.push_slice(&x);
            let r = m.finish();
            let lens = m.window_lengths();
            let scale = range(&x).max(f64::MIN_POSITIVE);
            for (ri, &wl) in r.iter().zip(&lens) {
                prop_assert_eq!(ri.peak_to_peak, brute_force_peak_to_peak(&x, wl));
                prop_assert_eq!(ri.clamped, x.len() < wl);
                let want = brute_force_rms(&x, wl);
                prop_assert!((ri.rms * ri.rms - want * want).abs() <= RMS_SQ_TOL * scale * scale,
                    "rms {} vs {} (w {}, n {})", ri.rms, want, wl, x.len());
            }
        }

        #[test]
        fn chunk_splits_do_not_matter(x in prop::collection::vec(-5.0..5.0f64, 1..1500),
                                      cuts in prop::collection::vec(0usize..1500, 0..8)) {
            let windows = [0.01, 0.07, 0.5, 3.0];
            let mut whole = JitterMeter::new(0.01, &windows).unwrap();
            whole.push_slice(&x);
            let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c % (x.len() + 1)).collect();
            cuts.sort_unstable();
            let mut parts = JitterMeter::new(0.01, &windows).unwrap();
            let mut prev = 0;
            for c in cuts.into_iter().chain([x.len()]) {
                parts.push_slice(&x[prev..c]);
                prev = c;
            }
            prop_assert_eq!(whole.finish(), parts.finish());
        }
    }
}
