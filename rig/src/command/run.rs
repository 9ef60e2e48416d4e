//! `rig run`: the scenario as four processes over iceoryx2 (lockstep or
//! realtime), optionally with DroneCAN ESCs; prints the run's summary and
//! each process's timing.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rig::launch::{CanLaunch, LaunchOptions, launch};
use rig::rerun::{Delivery, RerunRecorder, RerunSession, RerunSink};
use rig::resolve::{CanArgs, ModeArg, RunArgs};

use super::{load, open_session, print_summary, progress_bar};
use crate::cli::{Failure, RerunArgs};

/// The arguments of `rig run`: the run's own (shared with the processes)
/// and the launcher's.
#[derive(clap::Args)]
pub struct RunCommandArgs {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    can: CanArgs,
    /// With --can: real ESCs are on the bus; do not start the emulator.
    #[arg(long, requires = "can")]
    no_esc_sim: bool,
    /// With --no-esc-sim: the ESCs on the bus are emulators (`rig esc-sim
    /// --mode realtime --period-us N`) started outside the launcher, which
    /// may then run on the same slowed clock (`--period-us` above 1000).
    /// Real ESCs run in real time only.
    #[arg(long, requires = "no_esc_sim")]
    emulated_escs: bool,
    /// With --can and the emulator: esc.Status rate per ESC in realtime,
    /// Hz (a divisor of 1000; lockstep answers every command).
    #[arg(long, default_value_t = esc_bridge::setup::emulator_defaults::STATUS_RATE_HZ, requires = "can")]
    esc_status_rate_hz: u32,
    /// How long the processes get to start and report ready, s (1..=25;
    /// raise it on slow machines, e.g. an emulated VM).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=25))]
    ready_timeout_s: u64,
    /// Output folder (default: out/<scenario>/run-<mode>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// In lockstep every tick is recorded (the rig waits for the
    /// recorder); in realtime the loop never waits and dropped ticks are
    /// counted (timing.json → rerun).
    #[command(flatten)]
    rerun: RerunArgs,
}

/// Runs `rig run`.
pub fn execute(args: RunCommandArgs) -> Result<(), Failure> {
    let RunCommandArgs {
        run,
        can,
        no_esc_sim,
        emulated_escs,
        esc_status_rate_hz,
        ready_timeout_s,
        out,
        rerun,
    } = args;
    let sinks = rerun.sinks()?;
    let can = can.can.is_some().then_some(CanLaunch {
        can,
        emulator: !no_esc_sim,
        status_rate_hz: esc_status_rate_hz,
        emulated_escs,
    });
    run_rig(
        &run,
        can.as_ref(),
        Duration::from_secs(ready_timeout_s),
        out,
        &sinks,
    )
}

fn run_rig(
    args: &RunArgs,
    can: Option<&CanLaunch>,
    ready_timeout: Duration,
    out: Option<PathBuf>,
    rerun_sinks: &[RerunSink],
) -> Result<(), Failure> {
    let scenario = load(&args.scenario, args.seed)?;
    let (mode, delivery) = match args.mode {
        ModeArg::Lockstep => ("lockstep", Delivery::Backpressure),
        ModeArg::Realtime => ("realtime", Delivery::DropWhenFull),
    };
    let session = open_session(
        &format!("{}-run-{mode}", scenario.scenario.name),
        rerun_sinks,
        &[""],
        true,
    )?;
    let recorder = session
        .as_ref()
        .map(|session| {
            RerunRecorder::new(session, "", &scenario.vehicle, delivery, true)
                .map_err(Failure::output)
        })
        .transpose()?;
    let out = out.unwrap_or_else(|| {
        Path::new("out")
            .join(&scenario.scenario.name)
            .join(format!("run-{mode}"))
    });
    let bar = progress_bar(
        scenario.ticks(),
        format!("{} / {mode}", scenario.scenario.name),
    )?;
    let mut on_progress = |done: u64| bar.set_position(done);
    let outcome = launch(LaunchOptions {
        args,
        out_dir: &out,
        telemetry: true,
        progress: Some(&mut on_progress),
        can,
        ready_timeout,
        rerun: recorder,
    });
    bar.finish_and_clear();
    // Flushed on every way out (bounded), so a failed run's recording
    // still holds what was recorded.
    let flushed = session.map(RerunSession::finish).transpose();
    let outcome = outcome.map_err(Failure::launch)?;
    flushed.map_err(Failure::output)?;
    if let Some(rerun) = &outcome.timing.rerun {
        println!(
            "recorded {} ticks to Rerun; {} dropped (realtime: the recorder never waits)",
            rerun.ticks_sent, rerun.dropped_ticks
        );
    }
    print_summary(&outcome.metrics, outcome.timing.wall_s);
    let timing = &outcome.timing;
    println!(
        "{} ticks through 4 processes: {:.0} ticks/s ({:.1}× real time); recorder dropped {} ticks",
        timing.ticks, timing.ticks_per_s, timing.real_time_factor, timing.recorder_dropped_ticks
    );
    println!(
        "{:<17} {:>8} {:>8} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "process", "misses", "grace", "late p50", "late p99", "late max", "exec p50", "exec p99"
    );
    for process in &timing.processes {
        println!(
            "{:<17} {:>8} {:>8} {:>8.1}µs {:>8.1}µs {:>8.1}µs {:>8.1}µs {:>8.1}µs",
            process.process,
            process.misses,
            process.grace_misses,
            process.lateness.p50_us,
            process.lateness.p99_us,
            process.lateness.max_us,
            process.execution.p50_us,
            process.execution.p99_us
        );
    }
    if let Some(link) = &timing.esc_link {
        println!(
            "CAN {}: {} frames sent, {} received, {} esc.Status; {} CRC errors, {} malformed, {} out of sequence, {} lost to receive-queue overflow, {} unexpected, {} standard-id, {} remote, {} error frames, {} CAN FD, {} allocation requests; {} esc.Status missed, {} send errors, {} stale ESC-ticks",
            link.interface,
            link.counters.frames_sent,
            link.counters.frames_received,
            link.counters.status_received,
            link.counters.crc_errors,
            link.counters.malformed_frames,
            link.counters.out_of_sequence_frames,
            link.counters.rx_overflow_frames,
            link.counters.unexpected_frames,
            link.counters.standard_frames,
            link.counters.remote_frames,
            link.counters.error_frames,
            link.counters.fd_frames,
            link.counters.allocation_requests,
            link.counters.status_missed,
            link.counters.send_errors,
            link.counters.stale_ticks
        );
    }
    println!(
        "wrote {}/{{telemetry.csv,metrics.json,timing.json}}",
        out.display()
    );
    Ok(())
}
