//! `rig run`: the multi-process rig.
//!
//! The launcher takes the rig id's lock (the abstract Unix socket
//! `@quadrig-launcher-<id>`, held for the whole run and released by
//! the kernel however the launcher ends, `kill -9` included, so two
//! launchers started at the same instant cannot both pass the in-use check),
//! cleans what crashed runs of this rig id left behind, opens
//! every service, spawns `plant-proc`, `disturbance-proc`,
//! `controller-proc` and `esc-bridge` (each in its own process group, so a
//! Ctrl-C reaches only the launcher, which then stops them in order), waits
//! (bounded) until all four report ready with the launcher's configuration
//! hash, starts them, and records every tick's four messages into the same
//! `telemetry.csv` and `metrics.json` that `rig sim` writes, plus
//! `timing.json`.
//!
//! Never hang: the launcher polls its children, their health reports and
//! the recorder's progress every millisecond; a child that dies, a process
//! that reports a missing input, or a chain that stops advancing ends the
//! run with a diagnosis naming the culprit and the tick. Remaining children
//! are told to stop, killed after a grace period, and always reaped (an
//! unreaped zombie would keep its iceoryx2 node alive).
//!
//! With `--can IFACE` the ESC bridge drives DroneCAN ESCs on that interface,
//! and unless told otherwise the launcher first starts `esc-sim` there (the
//! emulated ESCs), waits until it is listening, and stops it (SIGTERM, then
//! SIGKILL) after the four processes.

mod children;
mod diagnosis;
mod error;
mod lock;
mod memory;
mod recorder;
mod report;
mod supervise;

use std::path::Path;
use std::time::Duration;

use iceoryx2::node::NodeState;
use iceoryx2::prelude::*;
pub use lock::rig_lock_name;
pub use memory::{RssJson, WARM_UP_TICKS};
pub use report::{EscLinkJson, LatencyJson, ProcessTimingJson, RunTiming};
use rig_ipc::ipc::{self, RigNode, SUBSCRIBER_BUFFER, Transport};
use rig_msgs::{Health, ProcessRole, RecorderProgress, RunControl, RunMode, services};
use serde::Serialize;

use crate::metrics::RunMetrics;
use crate::rerun::RerunRecorder;
use crate::resolve::{CanArgs, RunArgs};

pub use children::sibling_binary;
use children::{spawn, start_emulator, stop_and_reap, surface_warnings};
pub use diagnosis::{Diagnosis, Stall};
pub use error::{EmulatorStartFailure, LaunchError};
use error::{output_error, rerun_failed};
use lock::lock_rig;
use recorder::Recorder;
use supervise::supervise;

/// How long the four processes (and `esc-sim`) get by default to connect
/// and report ready (`rig run --ready-timeout-s`). It must stay below the
/// processes' own wait for the start ([`rig_ipc::shell::START_TIMEOUT`]).
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);

/// The stop signal (SIGINT, SIGTERM or SIGHUP) that asked the launcher to
/// stop, if one has ([`rig_ipc::signals`], caught from the launch on).
pub(super) fn interrupted() -> Option<i32> {
    rig_ipc::signals::received()
}

/// Result of a finished run.
pub struct RunOutcome {
    /// The run's scores (what `metrics.json` holds).
    pub metrics: RunMetrics,
    /// The run's timing (what `timing.json` holds).
    pub timing: RunTiming,
}

/// Options of `rig run` beyond the per-process ones.
pub struct LaunchOptions<'a> {
    /// The run's command-line options; `launch` resolves them.
    pub args: &'a RunArgs,
    /// Folder for `metrics.json`, `timing.json`, `telemetry.csv` and `logs/`
    /// (each process's log and handover), created if missing.
    pub out_dir: &'a Path,
    /// Write `telemetry.csv` (metrics and timing are always written).
    pub telemetry: bool,
    /// Called with the number of recorded ticks as the run progresses.
    pub progress: Option<&'a mut dyn FnMut(u64)>,
    /// ESCs on CAN instead of the simulated bank.
    pub can: Option<&'a CanLaunch>,
    /// How long the processes get to report ready ([`READY_TIMEOUT`]).
    pub ready_timeout: Duration,
    /// Streams every recorded tick to Rerun (finished by the launcher; its
    /// summary lands in `timing.json` → `rerun`).
    pub rerun: Option<RerunRecorder>,
}

/// `rig run --can IFACE` and what goes with it.
#[derive(Clone, Debug)]
pub struct CanLaunch {
    /// Passed to `esc-bridge` (`can.can` is the interface; always set).
    pub can: CanArgs,
    /// Start `esc-sim` on the interface (false: real ESCs are on the bus).
    pub emulator: bool,
    /// `esc-sim --status-rate-hz` (realtime telemetry rate per ESC).
    pub status_rate_hz: u32,
    /// Without the emulator: the ESCs on the bus are emulators started
    /// outside the launcher, so a slowed clock (`--period-us` above 1000)
    /// is allowed; real ESCs refuse it.
    pub emulated_escs: bool,
}

/// Launches, runs and reaps the four processes.
pub fn launch(options: LaunchOptions<'_>) -> Result<RunOutcome, LaunchError> {
    let run = options.args.resolve()?;
    if let Some(can) = options.can.filter(|can| !can.emulator) {
        // Real motors keep their own clock: lockstep would wait every tick
        // for telemetry of motors that never waited for the simulation, and
        // a slowed run would stretch the bridge's NodeStatus (1 s) and
        // arming (0.1 s) periods past what real nodes accept.
        match run.plan.mode {
            RunMode::Lockstep => {
                return Err(LaunchError::RealEscs(
                    "needs --mode realtime: real motors run on their own clock, not in lockstep with the simulation",
                ));
            }
            RunMode::Realtime
                if run.plan.period_ns != rig_msgs::TICK_PERIOD_NS && !can.emulated_escs =>
            {
                return Err(LaunchError::RealEscs(
                    "needs --period-us 1000: real ESCs run in real time, and expect NodeStatus every second and arming every 0.1 s (emulated ESCs started on the same slowed clock: --emulated-escs)",
                ));
            }
            RunMode::Realtime => {}
        }
    }
    // Read once (the calibration file among it), handed to the bridge whole.
    let can_setup = options
        .can
        .map(|can| can.can.to_setup())
        .transpose()?
        .flatten();
    // The bridge's spool-up before tick 0 (realtime on CAN): its length,
    // from the same resolved setup the bridge gets.
    let spool_up_sim_us = can_setup
        .as_ref()
        .and_then(|can| run.scenario.esc_setup(Some(can.clone())).spool_up())
        .map(|timing| timing.total_us);
    let config = ipc::rig_config(&run.plan.rig_id)?;
    ipc::check_shared_memory_space()?;
    // Held until this function returns, after every child is reaped.
    let _rig_lock = lock_rig(&run.plan.rig_id)?;
    // Dropped before the lock, after every node and port of the launcher:
    // whichever way the launch ends, nothing of the rig stays behind.
    let _leftovers = Leftovers(&run.plan.rig_id);
    match ipc::cleanup_dead_nodes(&config) {
        Ok(0) => {}
        Ok(cleaned) => eprintln!(
            "rig: removed {cleaned} dead iceoryx2 node(s) left by an earlier run of rig id `{}`",
            run.plan.rig_id
        ),
        // The files go below, once no live node is found.
        Err(error) => eprintln!(
            "rig: iceoryx2 could not clean a dead node of rig id `{}` ({error}): removing its files",
            run.plan.rig_id
        ),
    }
    let mut alive = 0;
    Node::<Transport>::list(&config, |state| {
        if let NodeState::Alive(_) = state {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|source| ipc::IpcError::ListNodes { source })?;
    if alive > 0 {
        return Err(LaunchError::RigInUse {
            rig_id: run.plan.rig_id.clone(),
            alive,
            prefix: ipc::rig_prefix(&run.plan.rig_id),
        });
    }
    // Nothing of the rig runs: what a process killed mid-creation left
    // (a service no one could open again) goes before the first node.
    match ipc::remove_leftovers(&run.plan.rig_id) {
        Ok(0) => {}
        Ok(removed) => eprintln!(
            "rig: removed {removed} file(s) left in shared memory by an earlier run of rig id `{}`",
            run.plan.rig_id
        ),
        // Another user's file, say: a clash shows when the node is made.
        Err(error) => eprintln!("rig: warning: {error}"),
    }

    std::fs::create_dir_all(options.out_dir).map_err(output_error(options.out_dir))?;
    let logs_dir = options.out_dir.join("logs");
    std::fs::create_dir_all(&logs_dir).map_err(output_error(&logs_dir))?;

    let node = RigNode::new(&run.plan.rig_id, ProcessRole::Launcher)?;
    // Its node made the domain's world-writable node counter: the rig's
    // other processes are this user's.
    if let Err(error) = ipc::restrict_to_owner(&run.plan.rig_id) {
        eprintln!("rig: warning: {error}");
    }
    let mut recorder = Recorder::new(&node)?;
    let health = node.subscriber::<Health>(services::HEALTH, SUBSCRIBER_BUFFER)?;
    let control = node.publisher::<RunControl>(services::RUN_CONTROL)?;
    let progress_out = node.publisher::<RecorderProgress>(services::RECORDER_PROGRESS)?;
    let inbox = node.inbox(ProcessRole::Launcher)?;
    let wakers = ProcessRole::PROCESSES
        .iter()
        .map(|role| node.waker(*role))
        .collect::<Result<Vec<_>, _>>()?;

    rig_ipc::signals::catch_stop_signals(false)?;
    let can = options.can.cloned();
    let interface = can.as_ref().and_then(|can| can.can.can.clone());
    let mut emulator = match (&can, &interface) {
        (Some(can), Some(interface)) if can.emulator => Some(start_emulator(
            &run,
            can,
            interface,
            &logs_dir,
            options.ready_timeout,
        )?),
        _ => None,
    };
    let mut processes = Vec::with_capacity(4);
    for role in ProcessRole::PROCESSES {
        match spawn(role, &run, can_setup.clone(), &logs_dir) {
            Ok(process) => processes.push(process),
            Err(error) => {
                stop_and_reap(&control, &wakers, &mut processes, 0);
                if let Some(emulator) = emulator.as_mut() {
                    emulator.stop();
                }
                return Err(error);
            }
        }
    }

    let options_out_dir = options.out_dir.to_path_buf();
    let result = supervise(
        &run,
        &mut recorder,
        &health,
        &control,
        &progress_out,
        &inbox,
        &wakers,
        &mut processes,
        options,
        spool_up_sim_us,
    );
    let last_tick = recorder.next_tick;
    stop_and_reap(&control, &wakers, &mut processes, last_tick);
    let mut result = result;
    if let Some(emulator) = emulator.as_mut() {
        // Exited on its own before being stopped: part of the diagnosis.
        emulator.poll_exit();
        let died = emulator
            .exit
            .map(|status| (status, emulator.last_log_line()));
        emulator.stop();
        if let Some((status, last_line)) = died {
            result = result.map_err(|error| match error.is_run_failure() {
                true => LaunchError::EmulatorDied {
                    run: Box::new(error),
                    status,
                    last_line,
                },
                false => error,
            });
        }
    }
    if let (Ok(outcome), Some(interface)) = (result.as_mut(), &interface)
        && let Some(link) = outcome.timing.esc_link.as_mut()
    {
        link.interface = interface.clone();
    }
    match &result {
        Ok(outcome) => write_json(&options_out_dir.join("timing.json"), &outcome.timing)?,
        // For scripts and campaigns: who failed and when, as the error line
        // says it. Not writing it must not hide the failure itself.
        Err(LaunchError::RunFailed(diagnosis)) => {
            write_failure(&options_out_dir, diagnosis);
        }
        Err(LaunchError::Stalled(stall)) => write_failure(&options_out_dir, stall),
        Err(_) => {}
    }
    surface_warnings(&processes);
    result
}

/// On drop, [`ipc::remove_leftovers`] of the rig id: killed children
/// leave dead nodes behind, and every run the domain's node counter; both
/// go now rather than stay until the next run of this id (or for ever).
struct Leftovers<'a>(&'a str);

impl Drop for Leftovers<'_> {
    fn drop(&mut self) {
        if let Err(error) = ipc::remove_leftovers(self.0) {
            eprintln!("rig: warning: cleaning up the rig's shared memory: {error}");
        }
    }
}

/// `failure.json` of a failed run; a write error is a warning, since the
/// run's own error is what the launcher exits with.
fn write_failure(out_dir: &Path, failure: &impl Serialize) {
    if let Err(error) = write_json(&out_dir.join("failure.json"), failure) {
        eprintln!("rig: warning: {error}");
    }
}

pub(super) fn write_json(path: &Path, value: &impl Serialize) -> Result<(), LaunchError> {
    let json = serde_json::to_string_pretty(value).map_err(|error| LaunchError::Output {
        path: path.to_path_buf(),
        source: std::io::Error::other(error),
    })?;
    std::fs::write(path, format!("{json}\n")).map_err(output_error(path))
}
