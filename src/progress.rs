//! Progress reporting as an interface: long library computations (a study's batches) report
//! how far they are through [`Progress`], and whoever runs them decides what that looks like.
//! The command line draws a bar (`cli::progress`, with indicatif); library users and tests get
//! nothing by default ([`NoProgress`], [`Reporter::none`]). A report can also stop the
//! computation it follows ([`Progress::check`]): the Python module turns Ctrl-C into that.

use std::sync::Arc;

/// A report of one computation's progress, in units of work counted from 0 to a total
/// fixed when the report was started ([`Reporter::start`]).
pub trait Progress {
    /// `done` units are finished (non-decreasing over a report).
    fn set(&self, done: u64);
    /// The computation has ended; the report may clear itself.
    fn finish(&self);
    /// Called after each [`set`](Self::set): an error stops the computation, which returns it
    /// ([`Error::Interrupted`](crate::Error::Interrupted) when the user asked to stop). The
    /// default never stops.
    fn check(&self) -> crate::Result<()> {
        Ok(())
    }
}

/// A report that shows nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn set(&self, _done: u64) {}
    fn finish(&self) {}
}

/// Starts a [`Progress`] for `total` units of work named `unit` ("cases", "steps").
type StartFn = dyn Fn(u64, &'static str) -> Box<dyn Progress> + Send + Sync;

/// Starts progress reports: options of long computations hold one, so that the computation,
/// which alone knows how much work it has, starts the report. The default reports nothing.
#[derive(Clone, Default)]
pub struct Reporter(Option<Arc<StartFn>>);

impl Reporter {
    /// A reporter that shows nothing (the default).
    pub fn none() -> Self {
        Self(None)
    }

    /// A reporter whose reports `start(total, unit)` makes.
    pub fn new(
        start: impl Fn(u64, &'static str) -> Box<dyn Progress> + Send + Sync + 'static,
    ) -> Self {
        Self(Some(Arc::new(start)))
    }

    /// Whether reports show anything.
    pub fn is_some(&self) -> bool {
        self.0.is_some()
    }

    /// Starts a report of `total` units named `unit`; [`NoProgress`] for [`Reporter::none`].
    pub fn start(&self, total: u64, unit: &'static str) -> Box<dyn Progress> {
        match &self.0 {
            Some(f) => f(total, unit),
            None => Box::new(NoProgress),
        }
    }
}

impl std::fmt::Debug for Reporter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.is_some() {
            "Reporter(on)"
        } else {
            "Reporter(none)"
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// What a test report was told, in order.
    type Log = Arc<Mutex<Vec<String>>>;

    /// A report that writes its calls to a shared log.
    struct Logged(Log);

    impl Progress for Logged {
        fn set(&self, done: u64) {
            self.0.lock().unwrap().push(format!("set {done}"));
        }
        fn finish(&self) {
            self.0.lock().unwrap().push("finish".into());
        }
    }

    #[test]
    fn a_reporter_starts_its_reports_with_the_total_and_unit() {
        let log: Log = Arc::default();
        let r = {
            let log = log.clone();
            Reporter::new(move |total, unit| {
                log.lock().unwrap().push(format!("start {total} {unit}"));
                Box::new(Logged(log.clone()))
            })
        };
        assert!(r.is_some());
        assert_eq!(format!("{r:?}"), "Reporter(on)");
        let p = r.start(7, "cases");
        p.set(3);
        p.set(7);
        p.finish();
        assert_eq!(
            *log.lock().unwrap(),
            ["start 7 cases", "set 3", "set 7", "finish"]
        );
    }

    #[test]
    fn the_default_reporter_starts_nothing() {
        let r = Reporter::default();
        assert!(!r.is_some());
        assert_eq!(format!("{r:?}"), "Reporter(none)");
        // NoProgress accepts every call.
        let p = r.start(10, "steps");
        p.set(5);
        p.finish();
    }
}
