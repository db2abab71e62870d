//! Cooperative cancellation of long runs: a process-wide flag that the command line's
//! SIGINT/SIGTERM handler raises and the long loops check at points where stopping loses
//! nothing but the work in flight: the pipeline after every truth chunk
//! ([`crate::mmc::pipeline::Study::run_streaming`]) and the study runner before every batch.
//! Either then returns [`Error::Interrupted`], so the caller's temporaries are dropped (and
//! removed) on the way out, exactly as for any other error.
//!
//! The flag is process-wide because signals are: the handler (installed by the binary, see
//! `src/cli/signals.rs`) may only store to an atomic, and threading a token through every
//! backend call would change every signature for no gain. The library never raises it by
//! itself; a program that embeds the library and wants to stop a run calls [`request`].

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

use crate::error::{Error, Result};

/// The flag: 0 while no stop is asked for, else the number of the signal that asked.
pub fn flag() -> Arc<AtomicUsize> {
    static FLAG: OnceLock<Arc<AtomicUsize>> = OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicUsize::new(0))).clone()
}

/// Asks the running loops to stop, as signal `signal` would (2 = SIGINT, 15 = SIGTERM).
pub fn request(signal: i32) {
    flag().store(signal.max(1) as usize, Ordering::SeqCst);
}

/// The signal that asked to stop, if any.
pub fn requested() -> Option<i32> {
    match flag().load(Ordering::SeqCst) {
        0 => None,
        s => Some(s as i32),
    }
}

/// `Err(Error::Interrupted)` once a stop is asked for: the check of the long loops.
pub fn check() -> Result<()> {
    match requested() {
        None => Ok(()),
        Some(signal) => Err(Error::Interrupted { signal }),
    }
}

/// The name of a signal number, for messages.
pub fn signal_name(signal: i32) -> String {
    match signal {
        1 => "SIGHUP".into(),
        2 => "SIGINT".into(),
        15 => "SIGTERM".into(),
        s => format!("signal {s}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_exit_codes_follow_the_shell_convention() {
        // 128 + signal number is what a shell reports for a process killed by the signal.
        assert_eq!(Error::Interrupted { signal: 2 }.exit_code(), 130);
        assert_eq!(Error::Interrupted { signal: 15 }.exit_code(), 143);
        assert_eq!(signal_name(15), "SIGTERM");
        let e = Error::Interrupted { signal: 2 }.to_string();
        assert!(e.contains("SIGINT") && !e.contains('\n'), "{e}");
    }
}
