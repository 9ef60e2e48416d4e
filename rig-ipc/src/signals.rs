//! Stop signals for a process that must leave in order instead of dying
//! where it stands: `esc-bridge` with CAN ESCs, whose way out commands zero
//! and disarms them; `rig run`'s launcher, which stops its processes and
//! finishes its files; the motor tools of `rig`.
//!
//! SIGTERM, SIGINT and SIGHUP only set a flag; the shell's bounded waits
//! ([`crate::shell::Shell::check_stop`]) and the process's own tick look
//! at it, so the process leaves through its normal way out within one wait
//! slice. With `on_parent_death`, the kernel sends SIGTERM when the
//! launcher dies, even by SIGKILL (the launcher asks for SIGKILL at spawn;
//! this replaces it).

use std::sync::atomic::{AtomicI32, Ordering};

/// The first stop signal received, 0 for none.
static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_stop_signal(signal: libc::c_int) {
    // The first signal decides how the process says it ended (and `rig
    // run`'s exit code); a second one changes nothing.
    let _ = RECEIVED.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
}

/// Why the stop signals could not be caught.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// `sigaction` refused a handler.
    #[error("cannot catch signal {signal}: {source}")]
    Handler {
        /// The signal.
        signal: i32,
        /// What the kernel said.
        #[source]
        source: std::io::Error,
    },
    /// `prctl(PR_SET_PDEATHSIG)` failed.
    #[error("cannot ask for SIGTERM on the launcher's death: {0}")]
    ParentDeath(#[source] std::io::Error),
}

/// Catches SIGTERM, SIGINT and SIGHUP into a flag ([`received`]); with
/// `on_parent_death`, also asks the kernel for SIGTERM when the parent dies.
pub fn catch_stop_signals(on_parent_death: bool) -> Result<(), SignalError> {
    for signal in [libc::SIGTERM, libc::SIGINT, libc::SIGHUP] {
        // SAFETY: a zeroed sigaction with a handler that only stores to an
        // atomic, which is async-signal-safe.
        let status = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_stop_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut())
        };
        if status != 0 {
            return Err(SignalError::Handler {
                signal,
                source: std::io::Error::last_os_error(),
            });
        }
    }
    if on_parent_death {
        // SAFETY: prctl with integer arguments only.
        if unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) } != 0 {
            return Err(SignalError::ParentDeath(std::io::Error::last_os_error()));
        }
        // A parent that died before the request was made sends nothing: the
        // process has been handed to init (or a subreaper) already.
        // SAFETY: getppid has no preconditions.
        if unsafe { libc::getppid() } == 1 {
            RECEIVED.store(libc::SIGTERM, Ordering::SeqCst);
        }
    }
    Ok(())
}

/// The stop signal received, if any (only set once [`catch_stop_signals`]
/// was called).
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        signal => Some(signal),
    }
}

/// A signal's name, for messages.
pub fn name(signal: i32) -> &'static str {
    match signal {
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGHUP => "SIGHUP",
        _ => "a stop signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_caught_signal_is_a_flag_not_a_death() {
        catch_stop_signals(false).unwrap();
        assert_eq!(received(), None);
        // SAFETY: raising a signal this process now catches.
        assert_eq!(unsafe { libc::raise(libc::SIGHUP) }, 0);
        assert_eq!(received(), Some(libc::SIGHUP));
        assert_eq!(name(libc::SIGHUP), "SIGHUP");
    }
}
