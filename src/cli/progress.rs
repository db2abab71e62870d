//! Progress reporting for long runs: a bar with rate and ETA on a terminal, plain
//! periodic lines otherwise (CI logs, pipes), nothing for short runs. The command line's
//! implementation of the library's [`crate::progress::Progress`].

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::progress::{Progress, Reporter};

/// A progress reporter on stderr.
pub struct Bar {
    bar: Option<ProgressBar>,
    plain: Option<std::cell::Cell<Instant>>,
    start: Instant,
    total: u64,
    unit: &'static str,
}

/// Runs shorter than this show no progress at all.
const QUIET_BELOW: u64 = 200_000;
/// Interval of the plain lines.
const PLAIN_EVERY: Duration = Duration::from_secs(10);

impl Bar {
    /// A reporter for `total` units of work named `unit` (e.g. "steps", "cases").
    pub fn new(total: u64, unit: &'static str) -> Self {
        let start = Instant::now();
        let quiet = total < QUIET_BELOW && unit == "steps";
        let (bar, plain) = if quiet {
            (None, None)
        } else if std::io::stderr().is_terminal() {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            bar.set_style(
                ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} {msg} [{elapsed_precise} < {eta_precise}] {per_sec}",
                )
                .expect("template")
                .progress_chars("=> "),
            );
            bar.set_message(unit);
            (Some(bar), None)
        } else {
            (None, Some(std::cell::Cell::new(start)))
        };
        Self {
            bar,
            plain,
            start,
            total,
            unit,
        }
    }
}

impl Progress for Bar {
    fn set(&self, done: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(done);
        } else if let Some(last) = &self.plain {
            let now = Instant::now();
            if now - last.get() >= PLAIN_EVERY {
                last.set(now);
                let el = (now - self.start).as_secs_f64();
                let rate = done as f64 / el.max(1e-9);
                let eta = (self.total.saturating_sub(done)) as f64 / rate.max(1e-9);
                eprintln!(
                    "progress: {done}/{} {} ({:.0}%), {rate:.3e} {}/s, ETA {eta:.0} s",
                    self.total,
                    self.unit,
                    100.0 * done as f64 / self.total.max(1) as f64,
                    self.unit
                );
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// A [`Reporter`] whose reports are [`Bar`]s on stderr.
pub fn reporter() -> Reporter {
    Reporter::new(|total, unit| Box::new(Bar::new(total, unit)))
}
