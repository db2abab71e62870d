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
//! Everything streams, in memory that does not grow with the record and only
//! up to a cap with the window: [`PeakToPeak`] keeps, for a window shorter than
//! [`DEQUE_CAP`], van Herk / Gil-Werman blocks (exact, O(1) amortised per sample,
//! whatever the signal), up to [`RING_FACTOR`] times the cap two monotonic deques of
//! slots in a ring of the window's samples (exact, a fixed `12 w` bytes), and for a longer
//! one two monotonic deques (O(1) amortised per sample, at most
//! [`DEQUE_CAP`] + 1 entries each, exact while no deque needed more, a rigorous
//! bracket after), [`JitterMeter`] runs any list
//! of windows over one signal (exact RMS from a ring of samples up to
//! [`EXACT_RMS_MAX_SAMPLES`], bracketed RMS from [`RMS_BLOCKS`] block moments
//! beyond), and [`JitterBank`] runs one meter per (case, channel) on the chunks
//! backends produce. [`WindowJitter`] says which values are exact and bounds the
//! others; docs/jitter.md states every bound. [`brute_force_peak_to_peak`] and [`brute_force_rms`] are
//! the O(n w) references the tests compare against.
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

/// Default cap `K` on the entries of each monotonic deque of a [`PeakToPeak`].
///
/// Windows shorter than `K` run on blocks instead (exact, `16 w` bytes).
/// A deque never holds more than `K + 1` entries; while none has needed more
/// than `K`, the peak-to-peak is exact. Real oscillating signals keep the
/// deques short; slow drifts do not (docs/jitter.md has the lengths measured
/// on the EOS A-1 scenarios, which chose this value).
pub const DEQUE_CAP: usize = 2048;

/// Windows from the deque cap `K` up to `RING_FACTOR x K` samples run exactly on
/// monotonic deques of positions in a ring of the window's samples ([`PeakToPeak`]):
/// `12 w` bytes, fixed from the start, no more than the capped deques may hold
/// (`2 x 2 x (K + 1) x 16` bytes, `12 w` at most that for `w <= 5.33 (K + 1)`). At
/// 1 ms that is every window from 2.047 s up to 10.239 s, the report's 9 s one included.
pub const RING_FACTOR: usize = 5;

/// Longest window, in samples, whose RMS is computed exactly (sliding Welford
/// over a ring of the window's samples: 8 bytes a sample). Longer windows use
/// [`RMS_BLOCKS`] block moments and report a rigorous bracket.
pub const EXACT_RMS_MAX_SAMPLES: usize = 4096;

/// Number of blocks `NB` the RMS of a window longer than
/// [`EXACT_RMS_MAX_SAMPLES`] is built from: blocks of `B = ceil(w / NB)` samples.
pub const RMS_BLOCKS: usize = 512;

/// One deque entry: (sample index, value).
type Entry = (u64, f64);

/// Bytes of one deque entry.
const ENTRY_BYTES: usize = std::mem::size_of::<Entry>();

/// Maximum that propagates NaN (`f64::max` would drop it).
fn nan_max(acc: f64, v: f64) -> f64 {
    if acc.is_nan() || v.is_nan() {
        f64::NAN
    } else {
        acc.max(v)
    }
}

/// Appends `(i, x)` to a deque whose values strictly decrease front to back,
/// first popping the entries `x` dominates (equal ones too: the newer sample
/// outlives the older, so keeping it alone is enough). The allocation grows
/// geometrically but never past `max_len` entries; callers keep `len < max_len`
/// before the call.
fn push_decreasing(q: &mut VecDeque<(u64, f64)>, i: u64, x: f64, max_len: usize) {
    while q.back().is_some_and(|&(_, v)| v <= x) {
        q.pop_back();
    }
    if q.len() == q.capacity() {
        debug_assert!(q.len() < max_len, "deque at its bound before a push");
        let extra = q.len().max(8).min(max_len.saturating_sub(q.len())).max(1);
        q.reserve_exact(extra);
    }
    q.push_back((i, x));
}

/// Shortens a decreasing deque in place by merging adjacent pairs of entries
/// `(a, b)` into `pick(a, b)`, preferring pairs close in value: scanning from
/// the front, a pair is merged when its value gap is at most twice the mean gap
/// of the deque (the newest, back entry is left alone, so the sample just pushed
/// stays). Fewer than half the gaps exceed twice the mean, and a left-to-right
/// greedy pairing takes at least a third of the eligible ones, so each call
/// removes at least about a sixth of the entries: O(len) work per `len / 6`
/// pushes, O(1) amortised. Small gaps first keeps the bracket tight where the
/// staircase is dense (a slow drift) and exact where values are far apart.
fn compress(q: &mut VecDeque<Entry>, pick: fn(Entry, Entry) -> Entry) {
    let s = q.make_contiguous();
    // Entries 0..n may be paired; s[n] is the back.
    let n = s.len().saturating_sub(1);
    let threshold = if n >= 3 {
        2.0 * (s[0].1 - s[n - 1].1) / (n - 1) as f64
    } else {
        f64::INFINITY
    };
    let (mut out, mut k) = (0, 0);
    while k + 1 < n {
        if s[k].1 - s[k + 1].1 <= threshold {
            s[out] = pick(s[k], s[k + 1]);
            k += 2;
        } else {
            s[out] = s[k];
            k += 1;
        }
        out += 1;
    }
    while k < s.len() {
        s[out] = s[k];
        out += 1;
        k += 1;
    }
    q.truncate(out);
}

/// Upper compression: `(j1, v1), (j2, v2)` (j1 < j2, v1 > v2) becomes `(j2, v1)`.
///
/// Invariant kept (the *cover*): every finite sample `k` of the window has an
/// entry `(j, v)` with `j >= k` and `v >= x_k`. The merged entry covers what
/// both did (`j2 >= j1`, `v1 > v2`), values still strictly decrease and indices
/// increase, and it expires no earlier than `j2` did. With the cover, the front
/// (the largest value, all entries being in the window after expiry) is `>=`
/// every sample of the window: an upper bound on the window maximum.
fn merge_up(a: Entry, b: Entry) -> Entry {
    (b.0, a.1)
}

/// Lower compression: drops the older entry of the pair. Every entry left is a
/// real sample of the record, so once the expired ones are gone the front is a
/// sample of the window: a lower bound on the window maximum.
fn drop_older(_a: Entry, b: Entry) -> Entry {
    b
}

/// Sliding maximum of one side of a [`PeakToPeak`] (the minimum side is fed
/// `-x`), exact until a deque would pass the cap, bracketed from then on.
#[derive(Debug, Clone)]
struct SlidingMax {
    /// While `lower` is `None`, the exact monotonic deque (values strictly
    /// decreasing front to back, indices increasing: the front is the window
    /// maximum). After the first compression, the upper deque ([`merge_up`]).
    upper: VecDeque<(u64, f64)>,
    /// From the first compression on, the lower deque ([`drop_older`]).
    lower: Option<VecDeque<(u64, f64)>>,
}

impl SlidingMax {
    fn new() -> Self {
        Self {
            upper: VecDeque::new(),
            lower: None,
        }
    }

    /// Adds finite sample `x` at index `i`. A deque left with more than `cap`
    /// entries is compressed, which keeps every length `<= cap + 1 <= max_len`.
    fn push(&mut self, i: u64, x: f64, cap: usize, max_len: usize) {
        push_decreasing(&mut self.upper, i, x, max_len);
        if let Some(lower) = &mut self.lower {
            push_decreasing(lower, i, x, max_len);
            if lower.len() > cap {
                compress(lower, drop_older);
            }
        }
        if self.upper.len() > cap {
            if self.lower.is_none() {
                // Both bounds start from the exact deque, so they agree up to here.
                let mut lower = self.upper.clone();
                compress(&mut lower, drop_older);
                self.lower = Some(lower);
            }
            compress(&mut self.upper, merge_up);
        }
    }

    /// Drops the entries whose index is before `start`, the window's first.
    fn expire(&mut self, start: u64) {
        while self.upper.front().is_some_and(|&(j, _)| j < start) {
            self.upper.pop_front();
        }
        if let Some(lower) = &mut self.lower {
            while lower.front().is_some_and(|&(j, _)| j < start) {
                lower.pop_front();
            }
        }
    }

    /// `(upper, lower)` bounds on the window maximum (equal while exact); `None`
    /// if the window holds no finite sample.
    fn fronts(&self) -> Option<(f64, f64)> {
        let hi = self.upper.front()?.1;
        let lo = match &self.lower {
            Some(lower) => lower.front()?.1,
            None => hi,
        };
        Some((hi, lo))
    }

    fn compressed(&self) -> bool {
        self.lower.is_some()
    }

    fn heap_bytes(&self) -> usize {
        let lower = self.lower.as_ref().map_or(0, VecDeque::capacity);
        (self.upper.capacity() + lower) * ENTRY_BYTES
    }
}

/// Writes `x` at `slot` of a buffer filled in order up to `bound` entries: overwrites a slot
/// already there, or appends the next one, growing the allocation geometrically but never
/// past `bound` (so a short record holds only what it has seen, and the memory bounds hold).
fn store_bounded<T>(buf: &mut Vec<T>, slot: usize, x: T, bound: usize) {
    if slot < buf.len() {
        buf[slot] = x;
        return;
    }
    debug_assert_eq!(slot, buf.len(), "slots are filled in order");
    if buf.len() == buf.capacity() {
        let extra = buf.len().max(16).min(bound - buf.len());
        buf.reserve_exact(extra);
    }
    buf.push(x);
}

/// `newer` if it is at least `older`, else `older`: the maximum of two samples that, on a
/// tie, keeps the newer one, as a monotonic deque does (it pops the equal older entry).
/// Only the sign of a zero can tell them apart, and this keeps it the deque's.
#[inline(always)]
fn newest_max(older: f64, newer: f64) -> f64 {
    if newer >= older {
        newer
    } else {
        older
    }
}

/// The pair `[x, -x]` a finite sample adds to the two sliding maxima; a non-finite one
/// adds `-inf`, which never wins over a finite sample (its windows are poisoned anyway).
#[inline(always)]
fn extremes_of(x: f64) -> [f64; 2] {
    if x.is_finite() {
        [x, -x]
    } else {
        [f64::NEG_INFINITY; 2]
    }
}

/// Exact sliding maxima of `x` and `-x` over windows of `w` samples, by van Herk and
/// Gil-Werman blocks: the record is cut into blocks of `w`, and the window ending at
/// position `r` of a block is positions `r + 1..w` of the block before (their *suffix*
/// maxima, computed backward once that block is complete) and positions `0..=r` of its own
/// (the running *prefix* maxima). Three comparisons a sample and side, no data-dependent
/// branch, against the deques' pops whose count follows the signal (mispredicted on every
/// turn of an oscillation): on the AMD EPYC of docs/benchmarks.md the two trackers of a
/// 0.1 s + 1 s meter took 50-53 ns a sample on deques, 18-22 on blocks (`cargo bench
/// --bench jitter_meter`). O(w) work at each block's end: O(1) amortised, whatever the
/// signal.
///
/// The result is the deques' bit for bit: both give the value of the newest finite sample
/// that attains the window's maximum ([`newest_max`] on every tie), and the maximum of a set
/// is one of its elements.
///
/// One array of `w` slots serves both blocks: sample `r` of the current block is read from
/// slot `r + 1`'s suffix (the previous block's) and then written into slot `r`, whose suffix
/// was last read one sample earlier; when the block is complete its slots turn into its
/// suffix maxima in place. Memory: 16 bytes a sample of window, half the one deque a side
/// of [`PeakToPeak::heap_bound_bytes`].
#[derive(Debug, Clone)]
struct BlockExtremes {
    w: usize,
    /// Slots `0..r`: `[x, -x]` of the current block's samples so far; slots `r + 1..`: the
    /// previous block's suffix maxima. During the first block there are only `r` slots, so
    /// no suffix is read before a block is complete.
    slots: Vec<[f64; 2]>,
    /// Position of the next sample in its block.
    r: usize,
    /// Maxima of `[x, -x]` over the current block so far.
    prefix: [f64; 2],
}

impl BlockExtremes {
    fn new(w: usize) -> Self {
        Self {
            w,
            slots: Vec::new(),
            r: 0,
            prefix: [f64::NEG_INFINITY; 2],
        }
    }

    /// Adds sample `x`; returns the maxima of `[x, -x]` over the window ending at it (all
    /// the samples so far while fewer than `w` have come; `-inf` for a side with no finite
    /// sample in the window).
    fn push(&mut self, x: f64) -> [f64; 2] {
        let (r, v) = (self.r, extremes_of(x));
        self.prefix = [
            newest_max(self.prefix[0], v[0]),
            newest_max(self.prefix[1], v[1]),
        ];
        // The window ending at position r takes positions r + 1.. of the previous block.
        let out = match self.slots.get(r + 1) {
            Some(older) => [
                newest_max(older[0], self.prefix[0]),
                newest_max(older[1], self.prefix[1]),
            ],
            _ => self.prefix,
        };
        store_bounded(&mut self.slots, r, v, self.w);
        self.r += 1;
        if self.r == self.w {
            self.finish_block();
        }
        out
    }

    /// Turns the block just completed into its suffix maxima, newest first; starts the next.
    fn finish_block(&mut self) {
        let mut acc = [f64::NEG_INFINITY; 2];
        for s in self.slots.iter_mut().rev() {
            acc = [newest_max(s[0], acc[0]), newest_max(s[1], acc[1])];
            *s = acc;
        }
        self.r = 0;
        self.prefix = [f64::NEG_INFINITY; 2];
    }

    fn heap_bytes(&self) -> usize {
        self.slots.capacity() * std::mem::size_of::<[f64; 2]>()
    }
}

/// Most slots a [`RingExtremes`] may have: slots are `u16` (a larger custom deque cap keeps
/// longer windows on the capped deques).
const RING_MAX_SLOTS: usize = 1 << 16;

/// Exact sliding maxima of `x` and `-x` over windows of `w` samples, for windows from the
/// deque cap `K` to [`RING_FACTOR`] `K`: the plain monotonic deques (a decreasing one for
/// the maximum, one decreasing in `-x` for the minimum), whose entries are the ring slots
/// (`u16`) of samples a ring of the latest `w` keeps, instead of `(index, value)` pairs.
///
/// Sample `i` goes to slot `i % w`, and the sample it replaces, `i - w`, is the one that
/// leaves the window: if a deque still holds it, it is that deque's front (entries are in
/// sample order, and none is older than `i - w`), so a front equal to the slot expires.
/// A deque never holds more than the `w` samples of a window, so both are allocated once, at
/// construction, `w` slots each, and never grow or compress: **exact for every signal**, in a fixed
/// `12 w` bytes (8 a sample of ring, 2 a slot of each deque) from construction on, whatever the
/// record (the capped deques reach their bound only on slow drifts, and so later in a
/// longer record). The pops and the ties are the deques' (`<=`: the newest of equal samples
/// stays, on the minimum side compared as `-x`), so the result is theirs **bit for bit**.
/// Non-finite samples are written to the ring but kept out of the deques, as there.
#[derive(Debug, Clone)]
struct RingExtremes {
    /// The latest `w` samples, sample `i` in slot `i % w`, allocated at once.
    samples: SampleRing,
    /// Slots of the maximum's deque, oldest first (values strictly decreasing).
    max_q: VecDeque<u16>,
    /// Slots of the minimum's deque, oldest first (values strictly increasing).
    min_q: VecDeque<u16>,
}

impl RingExtremes {
    /// A tracker for windows of `w` samples, `1 <= w <= RING_MAX_SLOTS`.
    fn new(w: usize) -> Self {
        assert!(
            (1..=RING_MAX_SLOTS).contains(&w),
            "ring slots of a {w}-sample window do not fit u16"
        );
        Self {
            samples: SampleRing::allocated(w),
            max_q: VecDeque::with_capacity(w),
            min_q: VecDeque::with_capacity(w),
        }
    }

    /// Adds sample `x`; returns the maxima of `[x, -x]` over the window ending at it (all the
    /// samples so far while fewer than `w` have come; `-inf` for a side with no finite sample
    /// in the window), as [`BlockExtremes::push`].
    fn push(&mut self, x: f64) -> [f64; 2] {
        let at = self.samples.next as u16;
        // Sample i - w, in slot `next`, leaves the window ending at sample i.
        for q in [&mut self.max_q, &mut self.min_q] {
            if q.front() == Some(&at) {
                q.pop_front();
            }
        }
        self.samples.push(x);
        if x.is_finite() {
            let v = &self.samples.buf;
            while self.max_q.back().is_some_and(|&j| v[j as usize] <= x) {
                self.max_q.pop_back();
            }
            self.max_q.push_back(at);
            // The minimum's deque of the plain algorithm is the maximum's of -x (negation is
            // exact, and this is its comparison).
            while self.min_q.back().is_some_and(|&j| -v[j as usize] <= -x) {
                self.min_q.pop_back();
            }
            self.min_q.push_back(at);
        }
        let front = |q: &VecDeque<u16>, sign: f64| {
            q.front()
                .map_or(f64::NEG_INFINITY, |&j| sign * self.samples.buf[j as usize])
        };
        [front(&self.max_q, 1.0), front(&self.min_q, -1.0)]
    }

    fn heap_bytes(&self) -> usize {
        self.samples.heap_bytes()
            + (self.max_q.capacity() + self.min_q.capacity()) * std::mem::size_of::<u16>()
    }

    /// The fixed heap bytes of a tracker of `w` samples.
    fn bound_bytes(w: usize) -> u64 {
        (w * (std::mem::size_of::<f64>() + 2 * std::mem::size_of::<u16>())) as u64
    }
}

/// The exact trackers' `[max, -min]` as the deques' `(upper, lower)` fronts of each side
/// (equal bounds: exact).
fn exact_fronts([max, neg_min]: [f64; 2]) -> Option<((f64, f64), (f64, f64))> {
    Some(((max, max), (neg_min, neg_min)))
}

/// How a [`PeakToPeak`] keeps its window maxima.
#[derive(Debug, Clone)]
enum Extremes {
    /// Windows shorter than the deque cap: exact, by blocks.
    Blocks(BlockExtremes),
    /// Windows from the cap to [`RING_FACTOR`] times it: exact, by deques of ring slots.
    Ring(RingExtremes),
    /// Longer windows: monotonic deques, bracketed once one passes the cap.
    Deques {
        max_side: SlidingMax,
        /// Fed `-x`: its maximum is minus the window minimum.
        min_side: SlidingMax,
    },
}

impl Extremes {
    /// Empty deques for both sides.
    fn deques() -> Self {
        Extremes::Deques {
            max_side: SlidingMax::new(),
            min_side: SlidingMax::new(),
        }
    }
}

/// Streaming sliding-window peak-to-peak over windows of `w` samples, in
/// bounded memory.
///
/// Each [`push`](Self::push) returns the peak-to-peak (max - min) of the window
/// of `w` samples ending at that sample; while fewer than `w` samples have been
/// seen, of all the samples so far. A window shorter than the cap `K`
/// ([`DEQUE_CAP`] unless set with [`with_deque_cap`](Self::with_deque_cap)) is
/// exact, from van Herk / Gil-Werman blocks (O(1) amortised per sample, no
/// data-dependent branch; bit for bit the plain monotonic-deque result); one of the cap
/// to [`RING_FACTOR`] times it is exact too, from the plain deques holding slots of a ring
/// of its samples (a fixed `12 w` bytes, bit for bit the same result); a longer one keeps two
/// monotonic deques (a decreasing one for the maximum, an increasing one for the
/// minimum), O(1) amortised time per sample.
///
/// **Memory bound.** The blocks hold `w` pairs (16 bytes each), the ring `12 w` bytes;
/// each deque of a longer window holds at most `K + 1` entries.
/// While no deque has needed more than `K`, the result is exact (bit for bit the
/// plain monotonic-deque result). When one would, that side switches to a
/// rigorous bracket: an upper deque whose adjacent pairs are merged
/// (overestimates its extreme, never under) and a lower deque whose entries are
/// dropped (underestimates); both are compressed again whenever they pass `K`
/// (pairs closest in value first), so the cost stays O(1) amortised. Then, for every window `i`,
/// `pp_lo(i) <= pp(i) <= pp_hi(i)`, and over the record
/// `max pp_lo <= J <= max pp_hi` ([`max_full_bounds`](Self::max_full_bounds)).
/// [`push`](Self::push), [`current`](Self::current) and
/// [`max_full`](Self::max_full) give the upper bound, the conservative figure
/// for a requirement.
///
/// [`max_full`](Self::max_full) is the largest peak-to-peak over all *full*
/// windows (exactly `w` samples). If the record is shorter than the window
/// ([`clamped`](Self::clamped)), the whole record is the only window and
/// `max_full` is its peak-to-peak. Non-finite samples poison the windows that
/// contain them (module docs).
#[derive(Debug, Clone)]
pub struct PeakToPeak {
    w: usize,
    /// Cap `K` on each deque's entries.
    cap: usize,
    /// `min(w, K) + 1`: the most entries a deque can hold, just after a push.
    max_len: usize,
    /// Samples seen.
    count: u64,
    extremes: Extremes,
    /// Index of the latest non-finite sample.
    last_bad: Option<u64>,
    /// `[lower, upper]` peak-to-peak of the latest window.
    latest: [f64; 2],
    /// `[lower, upper]` maximum over full windows so far (-inf before the first one, NaN once poisoned).
    best_full: [f64; 2],
}

impl PeakToPeak {
    /// A tracker for windows of `window_samples` samples (0 is taken as 1),
    /// deques capped at [`DEQUE_CAP`] entries.
    pub fn new(window_samples: usize) -> Self {
        Self::with_deque_cap(window_samples, DEQUE_CAP)
    }

    /// A tracker whose deques are capped at `cap` entries (at least 2).
    pub fn with_deque_cap(window_samples: usize, cap: usize) -> Self {
        let w = window_samples.max(1);
        let cap = cap.max(2);
        // A deque holds at most w + 1 entries, so below the cap it would never compress.
        let extremes = if w < cap {
            Extremes::Blocks(BlockExtremes::new(w))
        } else if w <= RING_FACTOR.saturating_mul(cap) && w <= RING_MAX_SLOTS {
            Extremes::Ring(RingExtremes::new(w))
        } else {
            Extremes::deques()
        };
        Self::with_extremes(w, cap, extremes)
    }

    /// A tracker on monotonic deques whatever the window (the path of windows of more than
    /// [`RING_FACTOR`] times the cap), for tests that compare the blocks and the ring with it.
    #[cfg(test)]
    fn deques_only(window_samples: usize, cap: usize) -> Self {
        Self::with_extremes(window_samples.max(1), cap.max(2), Extremes::deques())
    }

    fn with_extremes(w: usize, cap: usize, extremes: Extremes) -> Self {
        Self {
            w,
            cap,
            max_len: w.min(cap) + 1,
            count: 0,
            extremes,
            last_bad: None,
            latest: [f64::NAN; 2],
            best_full: [f64::NEG_INFINITY; 2],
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
    /// window holds a non-finite sample). Exact while
    /// [`compressed`](Self::compressed) is false, else the upper bound.
    pub fn push(&mut self, x: f64) -> f64 {
        let i = self.count;
        self.count += 1;
        // First index inside the window ending at i.
        let start = self.count.saturating_sub(self.w as u64);
        if !x.is_finite() {
            self.last_bad = Some(i);
        }
        let fronts = match &mut self.extremes {
            Extremes::Blocks(b) => exact_fronts(b.push(x)),
            Extremes::Ring(r) => exact_fronts(r.push(x)),
            Extremes::Deques { max_side, min_side } => {
                if x.is_finite() {
                    max_side.push(i, x, self.cap, self.max_len);
                    // Negation is exact, so this side is the minimum deque of the plain
                    // algorithm mirrored.
                    min_side.push(i, -x, self.cap, self.max_len);
                }
                // A non-finite sample is kept out of the deques: comparisons with NaN
                // would break their order.
                max_side.expire(start);
                min_side.expire(start);
                max_side.fronts().zip(min_side.fronts())
            }
        };
        let pp = match (self.last_bad, fronts) {
            (Some(b), _) if b >= start => [f64::NAN; 2],
            // hi + (-lo) is hi - lo in IEEE arithmetic: bitwise the plain result while exact.
            // Upper: the max side's upper bound less the min's lower bound; lower: the reverse.
            (_, Some(((max_hi, max_lo), (neg_min_hi, neg_min_lo)))) => {
                [max_lo + neg_min_lo, max_hi + neg_min_hi]
            }
            // Unreachable: a window without a bad sample holds at least one finite one,
            // and compression never drops the newest entry.
            _ => [f64::NAN; 2],
        };
        self.latest = pp;
        if self.count >= self.w as u64 {
            self.best_full = [
                nan_max(self.best_full[0], pp[0]),
                nan_max(self.best_full[1], pp[1]),
            ];
        }
        pp[1]
    }

    /// Peak-to-peak of the latest window (NaN before the first sample; the
    /// upper bound once compressed).
    pub fn current(&self) -> f64 {
        self.latest[1]
    }

    /// `[lower, upper]` bounds on the peak-to-peak of the latest window (equal while exact).
    pub fn current_bounds(&self) -> [f64; 2] {
        self.latest
    }

    /// Whether the record so far is shorter than the window, so that the whole
    /// record is the only window (also true for an empty record).
    pub fn clamped(&self) -> bool {
        self.count < self.w as u64
    }

    /// Whether a deque has passed the cap, so that results may be bracketed
    /// rather than exact (see [`max_full_bounds`](Self::max_full_bounds)).
    pub fn compressed(&self) -> bool {
        match &self.extremes {
            Extremes::Blocks(_) | Extremes::Ring(_) => false,
            Extremes::Deques { max_side, min_side } => {
                max_side.compressed() || min_side.compressed()
            }
        }
    }

    /// The maximum peak-to-peak over all full windows; if the record is shorter
    /// than the window ([`clamped`](Self::clamped)), the peak-to-peak of the
    /// whole record. NaN for an empty record or one with a non-finite sample.
    /// The upper bound of [`max_full_bounds`](Self::max_full_bounds).
    pub fn max_full(&self) -> f64 {
        self.max_full_bounds()[1]
    }

    /// `[lower, upper]` bounds on [`max_full`](Self::max_full)'s quantity:
    /// `lower <= J <= upper`, equal (and exact) while not
    /// [`compressed`](Self::compressed); if they are equal after compression the
    /// value is exact too.
    pub fn max_full_bounds(&self) -> [f64; 2] {
        if self.count == 0 {
            [f64::NAN; 2]
        } else if self.clamped() {
            // Nothing has left the window yet, so the latest window is the whole record.
            self.latest
        } else {
            self.best_full
        }
    }

    /// Heap bytes held now (the blocks' or the deques' allocations).
    pub fn heap_bytes(&self) -> usize {
        match &self.extremes {
            Extremes::Blocks(b) => b.heap_bytes(),
            Extremes::Ring(r) => r.heap_bytes(),
            Extremes::Deques { max_side, min_side } => {
                max_side.heap_bytes() + min_side.heap_bytes()
            }
        }
    }

    /// Worst-case heap bytes of a tracker of `window_samples` samples with deque
    /// cap `cap`: below the cap, two sides of one deque of `w + 1` entries, 16 bytes an
    /// entry (the blocks that run these windows hold less: 16 bytes a sample of window);
    /// from the cap to [`RING_FACTOR`] times it, the ring and its two deques of slots,
    /// `12 w` bytes; beyond, two sides of two deques of `K + 1` entries.
    pub fn heap_bound_bytes(window_samples: usize, cap: usize) -> u64 {
        let (w, cap) = (window_samples.max(1), cap.max(2));
        if (cap..=RING_FACTOR.saturating_mul(cap).min(RING_MAX_SLOTS)).contains(&w) {
            return RingExtremes::bound_bytes(w);
        }
        let deques_per_side = if w >= cap { 2 } else { 1 };
        2 * deques_per_side * (w.min(cap) as u64 + 1) * ENTRY_BYTES as u64
    }
}

/// The jitter of one signal over one window.
///
/// `None` bounds mean the value is exact (up to the rounding of its own
/// arithmetic); `Some([lo, hi])` is a rigorous bracket of the true value
/// (docs/jitter.md states each).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WindowJitter {
    /// The window, seconds, as asked for.
    pub window_s: f64,
    /// Maximum peak-to-peak over all full windows (whole record if clamped), signal units.
    /// When bracketed, the upper bound `peak_to_peak_bounds[1]`.
    pub peak_to_peak: f64,
    /// `None` when `peak_to_peak` is exact; else `[lo, hi]` with
    /// `lo <= true peak-to-peak <= hi` (a deque passed [`DEQUE_CAP`]).
    pub peak_to_peak_bounds: Option<[f64; 2]>,
    /// Maximum RMS about the window mean over all full windows (whole record if clamped).
    /// For windows longer than [`EXACT_RMS_MAX_SAMPLES`], the maximum RMS of the
    /// block-aligned windows of `n'` in `(w - B, w]` samples, each held inside its
    /// window's bracket, so inside `rms_bounds`.
    pub rms: f64,
    /// `None` when `rms` is exact; else `[lo, hi]` with `lo <= true RMS <= hi`.
    pub rms_bounds: Option<[f64; 2]>,
    /// True when the record is shorter than the window: the whole record was the only window.
    pub clamped: bool,
}

impl WindowJitter {
    /// The same result in other units: every value and bound times `factor` (> 0).
    pub fn scaled(self, factor: f64) -> Self {
        let scale = |b: Option<[f64; 2]>| b.map(|[lo, hi]| [lo * factor, hi * factor]);
        Self {
            peak_to_peak: self.peak_to_peak * factor,
            peak_to_peak_bounds: scale(self.peak_to_peak_bounds),
            rms: self.rms * factor,
            rms_bounds: scale(self.rms_bounds),
            ..self
        }
    }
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

/// Count, mean and sum of squared deviations of a set of (shifted) samples.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: f64,
    mean: f64,
    m2: f64,
}

impl Moments {
    /// Welford's update with one more value.
    fn add(&mut self, y: f64) {
        self.n += 1.0;
        let d = y - self.mean;
        self.mean += d / self.n;
        self.m2 += d * (y - self.mean);
    }

    /// The moments of the union of two disjoint sets (Chan et al.'s combination).
    fn merge(self, b: Moments) -> Moments {
        if b.n == 0.0 {
            return self;
        }
        if self.n == 0.0 {
            return b;
        }
        let n = self.n + b.n;
        let d = b.mean - self.mean;
        Moments {
            n,
            mean: self.mean + d * (b.n / n),
            m2: self.m2 + b.m2 + d * d * (self.n * b.n / n),
        }
    }

    /// Inverse of [`merge`](Self::merge): the moments of `self` less the subset `b`.
    fn without(self, b: Moments) -> Moments {
        let na = self.n - b.n;
        if na <= 0.0 {
            return Moments::default();
        }
        if b.n == 0.0 {
            return self;
        }
        // n mean = na ma + nb mb, written about `mean` so that nothing cancels at the offset.
        let mean = self.mean + (self.mean - b.mean) * (b.n / na);
        let d = b.mean - mean;
        let m2 = self.m2 - b.m2 - d * d * (na * b.n / self.n);
        Moments {
            n: na,
            mean,
            m2: m2.max(0.0),
        }
    }
}

/// Windowed RMS of a long window from block moments, in O(`NB`) memory.
///
/// The record is cut into blocks of `b = ceil(w / NB)` samples; each finished
/// block's moments (about a common `shift`, as in [`SlidingMoments`]) are kept
/// while they fit in the window. At sample `i` the statistic is the exact
/// (shifted Welford + Chan) RMS of the *block-aligned* window: the current
/// partial block of `p` samples plus the `m = floor((w - p) / b)` whole blocks
/// before it, `n' = p + m b` samples with `w - b < n' <= w`, all inside the
/// `w`-sample window ending at `i`. With `SS` sums of squared deviations about
/// each set's own mean and `R` the `w`-window's range (bounded above by the
/// peak-to-peak upper bound):
///
/// ```text
/// SS_n' <= SS_w <= SS_n' + E,  E = min((w - n') R^2, M2_d + n_d (mean_d - mean_n')^2)
/// ```
///
/// (the `w`-window's mean minimises its sum of squares, so `SS_w` is at most
/// that about the `n'`-mean; each left-out sample differs from it by at most
/// `R`, and they all lie in the last dropped block `d`), so
/// `sqrt(SS_n' / w) <= rms_w <= sqrt((SS_n' + E) / w)` for every window and,
/// taking maxima, for the result. The reported value is the maximum of
/// `min(sqrt(SS_n' / n'), hi)` over the windows: inside the same bracket. Records shorter than the
/// window are exact (`n'` is the whole record).
///
/// The sliding aggregate of whole blocks is updated by Chan add/remove and
/// recomputed exactly from the stored blocks (and the shift re-centred on the
/// window mean) every `w / b` blocks, so removal error spans at most about
/// `2 NB` updates.
#[derive(Debug, Clone)]
struct BlockMoments {
    w: usize,
    /// Block length `b`.
    b: usize,
    /// `floor(w / b) <= NB`: the most whole blocks the window can hold.
    max_blocks: usize,
    shift: f64,
    /// Whole blocks inside the block-aligned window, oldest first.
    blocks: VecDeque<Moments>,
    /// The merge of `blocks`.
    agg: Moments,
    /// The block that left `blocks` last: it holds every sample of the `w`-window
    /// that the block-aligned window leaves out.
    last_dropped: Moments,
    /// The current partial block and its length in samples (finite or not).
    part: Moments,
    part_len: usize,
    blocks_since_recompute: usize,
    /// Squared RMS of the latest block-aligned window.
    latest_sq: f64,
    /// Maximum over full windows of the squared estimate, lower and upper bounds.
    best_sq: [f64; 3],
}

impl BlockMoments {
    fn new(w: usize, nb: usize) -> Self {
        let b = w.div_ceil(nb.max(1)).max(1);
        Self {
            w,
            b,
            max_blocks: w / b,
            shift: 0.0,
            blocks: VecDeque::new(),
            agg: Moments::default(),
            last_dropped: Moments::default(),
            part: Moments::default(),
            part_len: 0,
            blocks_since_recompute: 0,
            latest_sq: f64::NAN,
            best_sq: [f64::NEG_INFINITY; 3],
        }
    }

    /// Adds sample `x`. `range_hi` bounds the range of the `w`-window ending at
    /// it from above, `full` says that window is full, `poisoned` that it holds
    /// a non-finite sample.
    fn push(&mut self, x: f64, range_hi: f64, full: bool, poisoned: bool) {
        if x.is_finite() {
            if self.agg.n == 0.0 && self.part.n == 0.0 {
                // Nothing depends on the old shift: start from this sample.
                self.shift = x;
            }
            self.part.add(x - self.shift);
        }
        self.part_len += 1;
        if self.part_len == self.b {
            self.finish_block();
        }
        // Whole blocks that no longer fit beside the partial one leave.
        while self.blocks.len() > (self.w - self.part_len) / self.b {
            self.drop_oldest();
        }
        let all = self.agg.merge(self.part);
        let ss = all.m2.max(0.0);
        let est_sq = if poisoned { f64::NAN } else { ss / all.n };
        self.latest_sq = est_sq;
        if full {
            let (w, n_pos) = (
                self.w as f64,
                (self.blocks.len() * self.b + self.part_len) as f64,
            );
            let (lo, hi) = if poisoned {
                (f64::NAN, f64::NAN)
            } else {
                (
                    ss / w,
                    (ss + self.left_out_bound(all, w - n_pos, range_hi)) / w,
                )
            };
            // The estimate is >= lo; held to <= hi, it stays inside this window's bracket
            // (the block term of E can make hi smaller than the n'-window's own RMS).
            self.best_sq = [
                nan_max(self.best_sq[0], est_sq.min(hi)),
                nan_max(self.best_sq[1], lo),
                nan_max(self.best_sq[2], hi),
            ];
        }
    }

    /// Bound on `sum (x - mean')^2` over the `left_out = w - n'` samples of the
    /// `w`-window outside the block-aligned one (`mean'` its mean): each differs
    /// from `mean'` by at most the range, and they are a subset of the last
    /// dropped block `d`, whose sum about `mean'` is `M2_d + n_d (mean_d - mean')^2`.
    /// The smaller of the two.
    fn left_out_bound(&self, aligned: Moments, left_out: f64, range_hi: f64) -> f64 {
        if left_out <= 0.0 {
            return 0.0;
        }
        let d = self.last_dropped;
        let by_block = d.m2 + d.n * (d.mean - aligned.mean) * (d.mean - aligned.mean);
        (left_out * range_hi * range_hi).min(by_block)
    }

    fn drop_oldest(&mut self) {
        if let Some(old) = self.blocks.pop_front() {
            self.agg = self.agg.without(old);
            self.last_dropped = old;
        }
    }

    /// Moves the full partial block into the stored ones (making room first, so
    /// at most `max_blocks` are ever held) and recomputes the aggregate now and then.
    fn finish_block(&mut self) {
        while self.blocks.len() >= self.max_blocks {
            self.drop_oldest();
        }
        if self.blocks.len() == self.blocks.capacity() {
            let extra = self
                .blocks
                .len()
                .max(8)
                .min(self.max_blocks - self.blocks.len());
            self.blocks.reserve_exact(extra.max(1));
        }
        self.blocks.push_back(self.part);
        self.agg = self.agg.merge(self.part);
        self.part = Moments::default();
        self.part_len = 0;
        self.blocks_since_recompute += 1;
        if self.blocks_since_recompute >= self.max_blocks {
            self.recompute();
        }
    }

    /// Exact aggregate from the stored blocks, then the shift re-centred on its mean
    /// (the partial block is empty here, so only stored means move).
    fn recompute(&mut self) {
        self.agg = self
            .blocks
            .iter()
            .fold(Moments::default(), |acc, &b| acc.merge(b));
        if self.agg.n > 0.0 {
            let new_shift = self.shift + self.agg.mean;
            let delta = new_shift - self.shift;
            let dropped = std::iter::once(&mut self.last_dropped);
            for blk in self.blocks.iter_mut().chain(dropped).filter(|b| b.n > 0.0) {
                blk.mean -= delta;
            }
            self.agg.mean -= delta;
            self.shift = new_shift;
        }
        self.blocks_since_recompute = 0;
    }

    fn heap_bytes(&self) -> usize {
        self.blocks.capacity() * std::mem::size_of::<Moments>()
    }

    /// Worst-case heap bytes: `max_blocks` stored blocks.
    fn heap_bound_bytes(&self) -> u64 {
        (self.max_blocks * std::mem::size_of::<Moments>()) as u64
    }
}

/// How one window's RMS is computed.
#[derive(Debug, Clone)]
enum WindowRms {
    /// Exact, from the meter's ring of samples (`w <= EXACT_RMS_MAX_SAMPLES`).
    Exact(SlidingMoments),
    /// Bracketed, from block moments (longer windows).
    Blocks(BlockMoments),
}

/// The last `cap` samples of a record, oldest overwritten first, for the exact-RMS windows:
/// the leaving sample of each window's Welford update and the window's samples for its
/// periodic recompute. Slots are kept incrementally, so no sample needs an integer division
/// (the `u64` remainders, three a sample and one per recomputed sample, took 12-15 % of a
/// meter's time on the bench's windows, `benches/jitter_meter.rs`). Storage grows geometrically up to `cap` as
/// samples arrive, so a short record holds only what it has seen.
#[derive(Debug, Clone)]
struct SampleRing {
    buf: Vec<f64>,
    /// Samples kept (0: no ring).
    cap: usize,
    /// Slot the next sample goes to (`count % cap`).
    next: usize,
}

impl SampleRing {
    fn new(cap: usize) -> Self {
        Self {
            buf: Vec::new(),
            cap,
            next: 0,
        }
    }

    /// A ring whose `cap` slots are allocated at once: it never grows (fixed memory).
    fn allocated(cap: usize) -> Self {
        Self {
            buf: Vec::with_capacity(cap),
            ..Self::new(cap)
        }
    }

    /// Stores the next sample (nothing when `cap` is 0).
    fn push(&mut self, x: f64) {
        if self.cap == 0 {
            return;
        }
        store_bounded(&mut self.buf, self.next, x, self.cap);
        self.next += 1;
        if self.next == self.cap {
            self.next = 0;
        }
    }

    /// Slot of the sample pushed `ago` pushes back (`1` the newest), `1 <= ago <= cap`.
    fn slot_ago(&self, ago: usize) -> usize {
        debug_assert!(ago >= 1 && ago <= self.cap);
        if self.next >= ago {
            self.next - ago
        } else {
            self.next + self.cap - ago
        }
    }

    /// The sample pushed `ago` pushes back; it must still be held (`ago <= cap`, and at
    /// least `ago` samples pushed).
    fn ago(&self, ago: usize) -> f64 {
        self.buf[self.slot_ago(ago)]
    }

    /// The newest `n` samples, oldest first (`1 <= n <= cap`, at least `n` pushed).
    fn latest(&self, n: usize) -> impl Iterator<Item = f64> + Clone + '_ {
        let s = self.slot_ago(n);
        // Until the first wrap `buf` ends at `next`; after it, the window may wrap once.
        let (older, newer) = if s + n <= self.buf.len() {
            (&self.buf[s..s + n], &self.buf[..0])
        } else {
            (&self.buf[s..], &self.buf[..n - (self.buf.len() - s)])
        };
        older.iter().chain(newer).copied()
    }

    fn heap_bytes(&self) -> usize {
        self.buf.capacity() * std::mem::size_of::<f64>()
    }
}

/// One window of a [`JitterMeter`].
#[derive(Debug, Clone)]
struct MeterWindow {
    window_s: f64,
    pp: PeakToPeak,
    rms: WindowRms,
}

impl MeterWindow {
    /// The result so far (`count` samples pushed, none if `count` is 0).
    fn result(&self, count: u64) -> WindowJitter {
        let clamped = self.pp.clamped();
        let [pp_lo, pp_hi] = self.pp.max_full_bounds();
        // Bracketed only if compression happened and left a gap (equal bounds pin the value).
        let peak_to_peak_bounds =
            (self.pp.compressed() && pp_lo != pp_hi && !pp_hi.is_nan()).then_some([pp_lo, pp_hi]);
        let (rms, rms_bounds) = match &self.rms {
            _ if count == 0 => (f64::NAN, None),
            WindowRms::Exact(m) if clamped => (m.latest, None),
            WindowRms::Exact(m) => (m.best_full, None),
            WindowRms::Blocks(m) if clamped => (m.latest_sq.sqrt(), None),
            WindowRms::Blocks(m) => {
                let [est, lo, hi] = m.best_sq.map(f64::sqrt);
                (est, (!est.is_nan()).then_some([lo, hi]))
            }
        };
        WindowJitter {
            window_s: self.window_s,
            peak_to_peak: pp_hi,
            peak_to_peak_bounds,
            rms,
            rms_bounds,
            clamped,
        }
    }
}

/// Jitter of one signal over many windows at once, streaming, in bounded memory.
///
/// Push samples one at a time or in slices of any size (the results do not
/// depend on how the record is split), then [`finish`](Self::finish). Time is
/// O(1) amortised per sample and window. Memory does not grow with the record
/// and only up to a cap with the window length
/// ([`memory_bound_bytes`](Self::memory_bound_bytes)): each window's
/// [`PeakToPeak`] blocks, ring or deques (`16 w` bytes below the cap, `12 w` to
/// [`RING_FACTOR`] times it, at most `K + 1` entries a deque beyond), a ring of the
/// last `max w + 1` samples for the windows of at most
/// [`EXACT_RMS_MAX_SAMPLES`] samples (exact RMS), and [`RMS_BLOCKS`] block
/// moments for each longer one (bracketed RMS).
#[derive(Debug, Clone)]
pub struct JitterMeter {
    dt: f64,
    windows: Vec<MeterWindow>,
    /// The last `max w + 1` samples over the exact-RMS windows (none if there are none).
    ring: SampleRing,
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
        Self::with_limits(dt, windows_s, DEQUE_CAP, EXACT_RMS_MAX_SAMPLES, RMS_BLOCKS)
    }

    /// A meter with its own deque cap `K`, longest exact-RMS window `R` (samples)
    /// and block count `NB`, for tests that force the bounded paths on short records.
    fn with_limits(
        dt: f64,
        windows_s: &[f64],
        deque_cap: usize,
        exact_rms_max: usize,
        rms_blocks: usize,
    ) -> Result<Self> {
        check_windows(dt, windows_s)?;
        let windows: Vec<MeterWindow> = windows_s
            .iter()
            .map(|&window_s| {
                let w = window_samples(window_s, dt);
                let rms = if w <= exact_rms_max {
                    WindowRms::Exact(SlidingMoments::new(w))
                } else {
                    WindowRms::Blocks(BlockMoments::new(w, rms_blocks))
                };
                MeterWindow {
                    window_s,
                    pp: PeakToPeak::with_deque_cap(w, deque_cap),
                    rms,
                }
            })
            .collect();
        let cap = windows
            .iter()
            .filter_map(|m| match &m.rms {
                WindowRms::Exact(s) => Some(s.w + 1),
                WindowRms::Blocks(_) => None,
            })
            .max()
            .unwrap_or(0);
        Ok(Self {
            dt,
            windows,
            ring: SampleRing::new(cap),
            count: 0,
            first_bad: None,
            last_bad: None,
        })
    }

    /// Worst-case memory, bytes, of a meter made by [`new`](Self::new) with these
    /// arguments, over any record of any length: the struct itself plus every heap
    /// allocation it can reach (allocator overhead aside). For sizing batches.
    ///
    /// Per window of `w` samples: [`PeakToPeak::heap_bound_bytes`] (`2 x (w + 1) x 16`
    /// below the cap, where the blocks hold at most `16 w`; `12 w` from the cap to
    /// [`RING_FACTOR`] times it; `2 x 2 x (K + 1) x 16` beyond), plus `floor(w / B) x 24 <= NB x 24`
    /// bytes of blocks if `w > R`; plus `8 (max w + 1)` bytes of ring over the
    /// windows with `w <= R`. Errors as [`new`](Self::new).
    pub fn memory_bound_bytes(dt: f64, windows_s: &[f64]) -> Result<u64> {
        Ok(Self::new(dt, windows_s)?.bound_bytes())
    }

    fn bound_bytes(&self) -> u64 {
        let fixed = std::mem::size_of::<Self>()
            + self.windows.capacity() * std::mem::size_of::<MeterWindow>()
            + self.ring.cap * std::mem::size_of::<f64>();
        let per_window: u64 = self
            .windows
            .iter()
            .map(|m| {
                let pp = PeakToPeak::heap_bound_bytes(m.pp.w, m.pp.cap);
                let rms = match &m.rms {
                    WindowRms::Exact(_) => 0,
                    WindowRms::Blocks(b) => b.heap_bound_bytes(),
                };
                pp + rms
            })
            .sum();
        fixed as u64 + per_window
    }

    /// Memory held now, bytes: the struct plus its heap allocations (allocator
    /// overhead aside). Never more than [`memory_bound_bytes`](Self::memory_bound_bytes).
    pub fn heap_bytes(&self) -> usize {
        let windows: usize = self
            .windows
            .iter()
            .map(|m| {
                m.pp.heap_bytes()
                    + match &m.rms {
                        WindowRms::Exact(_) => 0,
                        WindowRms::Blocks(b) => b.heap_bytes(),
                    }
            })
            .sum();
        std::mem::size_of::<Self>()
            + self.windows.capacity() * std::mem::size_of::<MeterWindow>()
            + self.ring.heap_bytes()
            + windows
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

    /// Adds one sample.
    pub fn push(&mut self, x: f64) {
        let i = self.count;
        if !x.is_finite() {
            self.first_bad.get_or_insert(i);
            self.last_bad = Some(i);
        }
        self.slide_exact_moments(i, x);
        self.ring.push(x);
        self.count += 1;
        let count = self.count;
        let (ring, last_bad) = (&self.ring, self.last_bad);
        for mw in &mut self.windows {
            let w = mw.pp.w;
            let start = count.saturating_sub(w as u64);
            let range_hi = mw.pp.push(x);
            let poisoned = last_bad.is_some_and(|b| b >= start);
            match &mut mw.rms {
                WindowRms::Exact(m) => {
                    if m.since_recompute >= w {
                        m.recompute(ring.latest((count - start) as usize));
                    }
                    let rms = if poisoned {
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
                WindowRms::Blocks(m) => m.push(x, range_hi, count >= w as u64, poisoned),
            }
        }
    }

    /// Welford remove/add on the exact-RMS windows, taking the leaving samples
    /// before `x` overwrites the oldest ring slot (`cap` > every such `w` keeps them all).
    fn slide_exact_moments(&mut self, i: u64, x: f64) {
        for k in 0..self.windows.len() {
            let WindowRms::Exact(m) = &self.windows[k].rms else {
                continue;
            };
            let w = m.w as u64;
            let leaving = (i >= w).then(|| self.ring.ago(w as usize));
            let WindowRms::Exact(m) = &mut self.windows[k].rms else {
                continue;
            };
            if let Some(y) = leaving.filter(|y| y.is_finite()) {
                m.remove(y);
            }
            if x.is_finite() {
                m.add(x);
            }
            m.since_recompute += 1;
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
            .map(|mw| mw.result(self.count))
            .collect()
    }
}

/// Checks a meter's spacing and windows (place `windows`).
fn check_windows(dt: f64, windows_s: &[f64]) -> Result<()> {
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
    Ok(())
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
            // Row by row, as in `push_rows_parallel`: the channels' update chains overlap.
            for row in case_data.chunks_exact(p) {
                for (meter, &x) in meters.iter_mut().zip(row) {
                    meter.push(x);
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
                // Row by row, so that the channels' update chains (a division a step
                // each) overlap; each meter still gets its own samples in order.
                for row in case_data.chunks_exact(stride) {
                    for (meter, &x) in meters.iter_mut().zip(row) {
                        meter.push(x);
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
        // The exact path is forced (R raised past w); the default meter's block RMS must
        // bracket the brute force of the same windows.
        let w = window_samples(10.0, dt);
        let mut m = JitterMeter::with_limits(dt, &[10.0], DEQUE_CAP, w, RMS_BLOCKS).unwrap();
        m.push_slice(&x);
        let rms = m.finish()[0].rms;
        let tol = a / (2f64.sqrt() * w as f64);
        assert!((rms - a / 2f64.sqrt()).abs() <= tol, "rms {rms} tol {tol}");
        let mut m = JitterMeter::new(dt, &[10.0]).unwrap();
        m.push_slice(&x);
        let r = &m.finish()[0];
        assert!(r.rms_bounds.is_some(), "{w} samples > R: block RMS");
        check_against_brute(r, &x, w, false);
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
        let WindowRms::Exact(moments) = &m.windows[0].rms else {
            panic!("a 101-sample window has the exact RMS");
        };
        let got = moments.latest;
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
            // p-p: the blocks (w < K here) pick the same extreme samples as the scan, and
            // the single subtraction rounds the same way, so the results are bitwise equal.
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
        fn blocks_give_the_deques_bits(signals in tie_signals(), w in 1usize..60) {
            for signal in &signals {
                let mut raw = BlockExtremes::new(w);
                check_exact_path(signal, w, DEQUE_CAP, &mut |v| raw.push(v), 16)?;
            }
        }

        #[test]
        fn ring_deques_give_the_deques_bits(signals in tie_signals(), w in 8usize..=40) {
            // With a cap of 8, windows of 8 to 40 samples take the ring.
            for signal in &signals {
                let mut raw = RingExtremes::new(w);
                check_exact_path(signal, w, 8, &mut |v| raw.push(v), 12)?;
            }
        }

        #[test]
        fn the_ring_holds_the_latest_samples_in_order(cap in 1usize..40, n in 0usize..130) {
            // Against the whole record kept: every `ago` and every `latest` window, before
            // and after the first wrap and with a window that wraps.
            let xs: Vec<f64> = (0..n).map(|k| k as f64 * 0.5 - 3.0).collect();
            let mut ring = SampleRing::new(cap);
            for (i, &x) in xs.iter().enumerate() {
                ring.push(x);
                let seen = i + 1;
                for ago in 1..=cap.min(seen) {
                    prop_assert_eq!(ring.ago(ago), xs[seen - ago]);
                    let got: Vec<f64> = ring.latest(ago).collect();
                    prop_assert_eq!(&got[..], &xs[seen - ago..seen]);
                }
                prop_assert!(ring.heap_bytes() <= cap * 8);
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

    /// Signals that force the deques past a small cap: long monotone ramps, ramps with
    /// noise, decaying oscillations on a drift, and plain noise.
    fn adversarial_strategy() -> impl Strategy<Value = Vec<f64>> {
        let ramp = (1usize..3000, -5.0..5.0f64)
            .prop_map(|(n, slope)| (0..n).map(|k| slope * k as f64).collect::<Vec<f64>>());
        let ramp_noise = (1usize..3000, -5.0..5.0f64, 0.0..20.0f64, any::<u64>()).prop_map(
            |(n, slope, amp, mut seed)| {
                (0..n)
                    .map(|k| slope * k as f64 + amp * (lcg(&mut seed) - 0.5))
                    .collect()
            },
        );
        let decaying = (1usize..3000, 0.001..0.3f64, 1e-4..1e-2f64, -1.0..1.0f64).prop_map(
            |(n, f, decay, drift)| {
                (0..n)
                    .map(|k| {
                        let t = k as f64;
                        (-decay * t).exp() * (f * t).sin() + drift * 1e-3 * t
                    })
                    .collect()
            },
        );
        let noise = prop::collection::vec(-1e3..1e3f64, 1..2000);
        prop_oneof![ramp, ramp_noise, decaying, noise]
    }

    /// Few distinct finite values with both zeros (every tie), the same with a rare
    /// non-finite sample (poisoned windows, and windows after them), and a smooth signal.
    fn tie_signals() -> impl Strategy<Value = [Vec<f64>; 3]> {
        let ties = prop::collection::vec(
            prop::sample::select(vec![0.0, -0.0, 1.0, -1.0, 2.5]),
            0..400,
        );
        let rare_bad = prop::collection::vec(
            (
                0usize..400,
                prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY]),
            ),
            0..3,
        );
        let smooth = prop::collection::vec(-3.0..3.0f64, 0..400);
        (ties, rare_bad, smooth).prop_map(|(ties, rare_bad, smooth)| {
            let mut poisoned = ties.clone();
            for &(at, bad) in &rare_bad {
                if at < poisoned.len() {
                    poisoned[at] = bad;
                }
            }
            [ties, poisoned, smooth]
        })
    }

    /// The exact path `PeakToPeak::with_deque_cap(w, cap)` takes (blocks or ring), and `raw`,
    /// its tracker alone, against the plain deques (exact here: `w + 1 <= DEQUE_CAP`): every
    /// push and bound, the raw window maxima against the deques' fronts (the sign of a zero
    /// shows which sample a tie kept: the newest, in both) and the record's maximum, bit for
    /// bit; memory at most `bytes_per_sample x w`.
    fn check_exact_path(
        signal: &[f64],
        w: usize,
        cap: usize,
        raw: &mut dyn FnMut(f64) -> [f64; 2],
        bytes_per_sample: usize,
    ) -> Result<(), TestCaseError> {
        let mut fast = PeakToPeak::with_deque_cap(w, cap);
        let mut deques = PeakToPeak::deques_only(w, DEQUE_CAP);
        let path_ok = match &fast.extremes {
            Extremes::Blocks(_) => bytes_per_sample == 16,
            Extremes::Ring(_) => bytes_per_sample == 12,
            Extremes::Deques { .. } => false,
        };
        prop_assert!(path_ok, "w {} cap {} took another path", w, cap);
        let (mut max_side, mut min_side) = (SlidingMax::new(), SlidingMax::new());
        for (i, &v) in signal.iter().enumerate() {
            prop_assert_eq!(fast.push(v).to_bits(), deques.push(v).to_bits());
            prop_assert_eq!(
                fast.current_bounds().map(f64::to_bits),
                deques.current_bounds().map(f64::to_bits)
            );
            let got = raw(v);
            if v.is_finite() {
                max_side.push(i as u64, v, DEQUE_CAP, w + 1);
                min_side.push(i as u64, -v, DEQUE_CAP, w + 1);
            }
            let start = (i as u64 + 1).saturating_sub(w as u64);
            max_side.expire(start);
            min_side.expire(start);
            let want = [max_side.fronts(), min_side.fronts()]
                .map(|f| f.map_or(f64::NEG_INFINITY, |(hi, _)| hi));
            prop_assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits));
        }
        prop_assert_eq!(
            fast.max_full_bounds().map(f64::to_bits),
            deques.max_full_bounds().map(f64::to_bits)
        );
        prop_assert!(!fast.compressed() && !deques.compressed());
        prop_assert!(
            fast.heap_bytes() <= bytes_per_sample * w,
            "{} > {} x {}",
            fast.heap_bytes(),
            bytes_per_sample,
            w
        );
        prop_assert!(fast.heap_bytes() as u64 <= PeakToPeak::heap_bound_bytes(w, cap));
        Ok(())
    }

    /// Meter limits that put short test records on the bounded paths: deque cap `K`,
    /// longest exact-RMS window `R`, block count `NB`.
    const SMALL: (usize, usize, usize) = (8, 40, 7);

    fn small_meter(dt: f64, windows: &[f64]) -> JitterMeter {
        JitterMeter::with_limits(dt, windows, SMALL.0, SMALL.1, SMALL.2).unwrap()
    }

    /// Checks one result against brute force: exact p-p and RMS where no bounds are given
    /// (bitwise for p-p), and `lo <= brute <= hi` with `value` inside the bracket otherwise.
    fn check_against_brute(r: &WindowJitter, x: &[f64], w: usize, exact_rms: bool) {
        let pp = brute_force_peak_to_peak(x, w);
        match r.peak_to_peak_bounds {
            None => assert_eq!(r.peak_to_peak.to_bits(), pp.to_bits(), "exact p-p, w {w}"),
            Some([lo, hi]) => {
                // Rigorous in floating point too: each bound is one rounded sum of sample
                // values on the right side of the true extremes, and rounding is monotone.
                assert!(lo <= pp && pp <= hi, "p-p {pp} outside [{lo}, {hi}], w {w}");
                assert_eq!(r.peak_to_peak, hi, "the reported p-p is the upper bound");
            }
        }
        let want = brute_force_rms(x, w);
        let scale = range(x).max(f64::MIN_POSITIVE);
        // The bracket is rigorous in exact arithmetic; the computed bounds and the brute
        // force each err by the RMS rounding, hence the same RMS_SQ_TOL as elsewhere.
        let tol = RMS_SQ_TOL * scale * scale;
        match r.rms_bounds {
            None => {
                assert!(
                    exact_rms || r.clamped,
                    "bracketed window reported exact, w {w}"
                );
                assert!(
                    (r.rms * r.rms - want * want).abs() <= tol,
                    "rms {} vs {want}, w {w}",
                    r.rms
                );
            }
            Some([lo, hi]) => {
                assert!(!exact_rms && !r.clamped, "unexpected rms bracket, w {w}");
                for (inside, what) in [(want, "brute"), (r.rms, "reported")] {
                    assert!(
                        lo * lo - tol <= inside * inside && inside * inside <= hi * hi + tol,
                        "{what} rms {inside} outside [{lo}, {hi}], w {w}"
                    );
                }
            }
        }
    }

    #[test]
    fn monotone_ramp_forces_a_bracket_that_holds() {
        // A falling ramp keeps every sample in the max deque: with K = 8 and w = 101 it must
        // compress, and the bracket must still hold the exact answer (100 steps of 0.5).
        let x: Vec<f64> = (0..1000).map(|k| -0.5 * k as f64).collect();
        let mut t = PeakToPeak::with_deque_cap(101, 8);
        let hist: Vec<f64> = x.iter().map(|&v| t.push(v)).collect();
        assert!(t.compressed());
        let [lo, hi] = t.max_full_bounds();
        assert!(lo <= 50.0 && 50.0 <= hi, "[{lo}, {hi}]");
        assert!(t.heap_bytes() as u64 <= PeakToPeak::heap_bound_bytes(101, 8));
        // Every window's upper bound is at least its true range.
        for (i, h) in hist.iter().enumerate() {
            let lo_i = (i + 1).saturating_sub(101);
            assert!(*h >= range(&x[lo_i..=i]), "window ending at {i}");
        }
        // The same with the default cap is exact, bit for bit.
        let mut exact = PeakToPeak::new(101);
        x.iter().for_each(|&v| {
            exact.push(v);
        });
        assert!(!exact.compressed());
        assert_eq!(exact.max_full(), 50.0);
    }

    #[test]
    fn block_rms_brackets_a_long_window() {
        // 2000 samples of a slow sinusoid plus noise, w = 301 > R = 40 (43 blocks of 7):
        // the RMS comes from blocks and is bracketed; the clamped whole-record case is exact.
        let mut seed = 5;
        let x: Vec<f64> = (0..2000)
            .map(|k| (k as f64 * 0.01).sin() + 0.1 * lcg(&mut seed))
            .collect();
        let mut m = small_meter(1.0, &[300.0, 5000.0, 20.0]);
        m.push_slice(&x);
        let r = m.finish();
        assert!(r[0].rms_bounds.is_some() && !r[0].clamped);
        check_against_brute(&r[0], &x, 301, false);
        assert!(r[1].clamped && r[1].rms_bounds.is_none());
        check_against_brute(&r[1], &x, 5001, false);
        check_against_brute(&r[2], &x, 21, true);
        // The bracket is tight: its width is at most (B - 1) R^2 / w in rms^2.
        let [lo, hi] = r[0].rms_bounds.unwrap();
        let b = 301usize.div_ceil(SMALL.2) as f64;
        // R_i <= pp_hi(i) <= the reported (upper-bound) peak-to-peak.
        assert!(hi * hi - lo * lo <= (b - 1.0) * r[0].peak_to_peak.powi(2) / 301.0 * (1.0 + 1e-12));
    }

    #[test]
    fn memory_stays_within_the_bound_over_a_long_record() {
        // A record 100 times the longest window, ramp plus noise plus oscillation (deques
        // long, so they compress), with small limits so every bounded path runs; and the
        // default limits at dt = 0.1 s (1000 s = 10001 samples) over 1e6 samples.
        let mut seed = 9;
        let mut sample = move |k: usize| {
            let t = k as f64;
            -1e-3 * t + (t * 0.002).sin() + 1e-2 * lcg(&mut seed)
        };
        let windows = [2.0, 39.0, 700.0, 5000.0];
        let mut m = small_meter(1.0, &windows);
        let bound = m.bound_bytes();
        for k in 0..500_100 {
            m.push(sample(k));
            if k % 50_000 == 0 {
                assert!(
                    m.heap_bytes() as u64 <= bound,
                    "{} > {bound}",
                    m.heap_bytes()
                );
            }
        }
        assert!(m.windows.iter().all(|w| w.pp.w < 700 || w.pp.compressed()));
        assert!(m.heap_bytes() as u64 <= bound);
        let mut m = JitterMeter::new(0.1, &DEFAULT_WINDOWS_S).unwrap();
        let bound = JitterMeter::memory_bound_bytes(0.1, &DEFAULT_WINDOWS_S).unwrap();
        for k in 0..1_000_100 {
            m.push(sample(k) * 1e3);
        }
        assert!(
            m.heap_bytes() as u64 <= bound,
            "{} > {bound}",
            m.heap_bytes()
        );
    }

    #[test]
    fn memory_bound_does_not_grow_with_the_window() {
        // Past 5 K samples the deques stop growing and past R the RMS keeps at most NB
        // blocks: a 1e5 s window at 1 ms costs what a 20 s one does, to within the blocks'
        // rounding.
        let small = JitterMeter::memory_bound_bytes(1e-3, &[20.0]).unwrap();
        let huge = JitterMeter::memory_bound_bytes(1e-3, &[1e5]).unwrap();
        let block = std::mem::size_of::<Moments>() as u64;
        assert!(
            huge <= small + block * RMS_BLOCKS as u64,
            "{huge} vs {small}"
        );
        let cap = (DEQUE_CAP as u64 + 1) * 16 * 4 + (RMS_BLOCKS as u64) * block;
        let fixed =
            (std::mem::size_of::<JitterMeter>() + std::mem::size_of::<MeterWindow>()) as u64;
        assert!(huge <= cap + fixed, "{huge} > {}", cap + fixed);
        // The ring's windows (K to 5 K samples) never hold more than the capped deques.
        let deques = PeakToPeak::heap_bound_bytes(RING_FACTOR * DEQUE_CAP + 1, DEQUE_CAP);
        for w in [DEQUE_CAP, 3 * DEQUE_CAP, RING_FACTOR * DEQUE_CAP] {
            let ring = PeakToPeak::heap_bound_bytes(w, DEQUE_CAP);
            assert!(
                ring == 12 * w as u64 && ring <= deques,
                "w {w}: {ring} vs {deques}"
            );
        }
        assert!(JitterMeter::memory_bound_bytes(0.0, &[1.0]).is_err());
    }

    #[test]
    fn bounded_paths_poison_and_clamp_as_before() {
        let mut x: Vec<f64> = (0..3000).map(|k| -(k as f64) * 0.01).collect();
        x[1200] = f64::NAN;
        let mut m = small_meter(1.0, &[100.0, 400.0]);
        m.push_slice(&x);
        assert_eq!(m.first_non_finite(), Some(1200));
        for r in m.finish() {
            assert!(r.peak_to_peak.is_nan() && r.rms.is_nan(), "{r:?}");
            assert!(r.peak_to_peak_bounds.is_none() && r.rms_bounds.is_none());
        }
        // Clamped: the whole record (monotone, so the deques compressed) is the only window.
        let y = &x[..300];
        let mut m = small_meter(1.0, &[1000.0]);
        m.push_slice(y);
        let r = &m.finish()[0];
        assert!(r.clamped && m.windows[0].pp.compressed());
        check_against_brute(r, y, 1001, false);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        #[test]
        fn bounded_paths_match_brute_force(x in adversarial_strategy(), w in 1usize..400) {
            // dt = 1 s: a window of W s is W + 1 samples. The second window is bracketed
            // whenever it exceeds R; the third stays on the exact RMS path.
            let windows = [(w - 1).max(1) as f64, (w + SMALL.1) as f64, 3.0];
            let mut m = small_meter(1.0, &windows);
            m.push_slice(&x);
            for (r, &wl) in m.finish().iter().zip(&m.window_lengths()) {
                check_against_brute(r, &x, wl, wl <= SMALL.1);
            }
            // History bounds per window against the scan of that window.
            let mut t = PeakToPeak::with_deque_cap(w, SMALL.0);
            for (i, &v) in x.iter().enumerate() {
                t.push(v);
                let [lo, hi] = t.current_bounds();
                let truth = range(&x[(i + 1).saturating_sub(w)..=i]);
                prop_assert!(lo <= truth && truth <= hi, "i {}: {} not in [{}, {}]", i, truth, lo, hi);
                if !t.compressed() {
                    prop_assert_eq!(lo.to_bits(), truth.to_bits());
                }
            }
        }

        #[test]
        fn bounded_paths_ignore_chunk_splits(x in adversarial_strategy(),
                                             cuts in prop::collection::vec(0usize..3000, 0..8)) {
            let windows = [5.0, 60.0, 700.0];
            let mut whole = small_meter(1.0, &windows);
            whole.push_slice(&x);
            let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c % (x.len() + 1)).collect();
            cuts.sort_unstable();
            let mut parts = small_meter(1.0, &windows);
            let mut prev = 0;
            for c in cuts.into_iter().chain([x.len()]) {
                parts.push_slice(&x[prev..c]);
                prev = c;
            }
            let (a, b) = (whole.finish(), parts.finish());
            // Bitwise, NaN included (PartialEq would call NaN != NaN).
            let bits = |r: &[WindowJitter]| -> Vec<u64> {
                r.iter().flat_map(|w| {
                    let [a, b] = w.peak_to_peak_bounds.unwrap_or([0.0; 2]);
                    let [c, d] = w.rms_bounds.unwrap_or([0.0; 2]);
                    [w.peak_to_peak, w.rms, a, b, c, d].map(f64::to_bits)
                }).collect()
            };
            prop_assert_eq!(bits(&a), bits(&b));
        }
    }
}
