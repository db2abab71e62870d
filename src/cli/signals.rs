//! SIGINT and SIGTERM for the long commands (`study`, `run`, `reproduce`): the first signal
//! raises the library's stop flag ([`crate::cancel`]), so the run drops the work in flight at
//! its next check (one truth chunk; between chunks for a study), removes its temporaries and
//! exits with 128 + the signal's number (130, 143); a second signal exits at once (what is
//! left is at most a `*.partial` temporary, which `--resume` deletes).
//!
//! `signal-hook` does the registration: its handlers only store to an atomic, which is all a
//! signal handler may safely do, and it chains with handlers already installed.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::flag;

use crate::error::{Error, Result};

/// Installs the handlers (once per process; the commands call it before they start work).
pub fn install() -> Result<()> {
    let armed = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        let fail = |e: std::io::Error| {
            Error::Numerical(format!(
                "cannot install the handler of signal {signal}: {e}"
            ))
        };
        // The order matters: the immediate exit is checked before the first signal arms it.
        flag::register_conditional_shutdown(signal, 128 + signal, armed.clone()).map_err(fail)?;
        flag::register(signal, armed.clone()).map_err(fail)?;
        flag::register_usize(signal, crate::cancel::flag(), signal as usize).map_err(fail)?;
    }
    Ok(())
}
