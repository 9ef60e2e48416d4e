//! The exit codes of `rig`: one per kind of failure, so that a script can
//! tell bad input from an unwritable output from a failed run. Success is
//! 0 ([`std::process::ExitCode::SUCCESS`]).

/// Bad input: the command line (clap exits with 2 on its own errors too),
/// a scenario file that cannot be read, parsed or validated, a CAN log that
/// cannot be read or parsed, a scenario folder or README that cannot be
/// used, or a `rig run` configuration the launcher refuses.
pub const INPUT: u8 = 2;

/// An output could not be written: a results folder, a table, a figure,
/// `bench.json`, a Rerun sink, the progress bar's template.
pub const OUTPUT: u8 = 3;

/// The run itself failed: a stale input, a process that died, stalled or
/// never reported ready, a benchmark that produced no figure.
pub const RUN_FAILED: u8 = 4;

/// Interrupted by Ctrl-C (128 + SIGINT, as a shell counts it): `rig run`
/// stopped its processes and finished its files, a motor tool sent zeros
/// and a disarm. The launcher picks its code itself
/// (`rig::launch::LaunchError::exit_code`).
pub const INTERRUPTED: u8 = 130;

/// Stopped by SIGTERM (128 + SIGTERM), the same way as by Ctrl-C.
pub const TERMINATED: u8 = 143;

/// The exit code for a stop signal: [`TERMINATED`] for SIGTERM,
/// [`INTERRUPTED`] for the others (SIGINT, SIGHUP).
pub fn stopped_by(signal: i32) -> u8 {
    if signal == libc::SIGTERM {
        TERMINATED
    } else {
        INTERRUPTED
    }
}
