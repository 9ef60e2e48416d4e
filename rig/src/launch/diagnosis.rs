//! What went wrong, and who: health reports, the culprit of a failed run,
//! and the report of a stalled chain.

use std::time::Duration;

use iceoryx2::port::subscriber::Subscriber;
use rig_ipc::ipc::{self, Transport};
use rig_msgs::{FailureKind, Health, ProcessRole, ProcessState};

use super::LaunchError;
use super::children::Process;
use super::recorder::Recorder;

pub(super) fn read_health(
    health: &Subscriber<Transport, Health, ()>,
    processes: &mut [Process],
) -> Result<(), LaunchError> {
    while let Some(report) = ipc::receive(health, "health")? {
        let role = ProcessRole::from_code(report.process).map_err(LaunchError::MalformedHealth)?;
        ProcessState::from_code(report.state).map_err(|source| {
            LaunchError::MalformedHealthFrom {
                process: role.name(),
                source,
            }
        })?;
        if let Some(process) = processes.iter_mut().find(|process| process.role == role) {
            process.health = Some(report);
        }
    }
    Ok(())
}

/// A failure as a process reported it.
#[derive(Clone, Copy, Debug)]
pub(super) struct ReportedFailure {
    pub(super) kind: FailureKind,
    /// The producer whose input was missing, if that was the failure.
    pub(super) peer: Option<ProcessRole>,
    pub(super) tick: u64,
}

pub(super) fn reported_failure(process: &Process) -> Option<ReportedFailure> {
    let health = process.health?;
    if ProcessState::from_code(health.state).ok()? != ProcessState::Failed {
        return None;
    }
    Some(ReportedFailure {
        kind: FailureKind::from_code(health.failure).unwrap_or(FailureKind::Transport),
        peer: ProcessRole::from_code(health.peer).ok(),
        tick: health.failed_tick,
    })
}

/// How long, after the first sign of trouble, other processes get at least
/// to report (the launcher waits up to the input timeout if that is longer;
/// see [`settle_time`]).
pub(super) const DIAGNOSIS_SETTLE: Duration = Duration::from_millis(300);

/// How long the other processes get to report after the first sign of
/// trouble. A process nearer the fault started its wait for the missing
/// input later than the plant did, by the chain's hops, and reports up to
/// that much later (a missing ESC: the plant times out waiting for the
/// bridge, the bridge a few hops later waiting for the ESC). A hop longer
/// than the input timeout would itself have timed out, so waiting the
/// input timeout always lets the culprit's own report in; the wait ends as
/// soon as every process has reported or exited.
pub(super) fn settle_time(input_timeout: Duration) -> Duration {
    DIAGNOSIS_SETTLE.max(input_timeout)
}

/// A child died before finishing, or a process reported a failure.
pub(super) fn something_wrong(processes: &[Process]) -> bool {
    processes.iter().any(|process| {
        (process.exit.is_some() && process.state() != Some(ProcessState::Done))
            || reported_failure(process).is_some()
    })
}

/// Every process has exited or reported how it ended.
pub(super) fn all_settled(processes: &[Process]) -> bool {
    processes.iter().all(|process| {
        process.exit.is_some()
            || matches!(
                process.state(),
                Some(ProcessState::Done | ProcessState::Failed | ProcessState::Stopped)
            )
    })
}

/// Names the culprit of a failed run.
///
/// A process that died without finishing is the culprit. Otherwise, of the
/// processes reporting a missing input, the blamed peer that does not itself
/// blame someone else is the root (a dead controller makes the ESC bridge
/// time out, which makes the plant time out: the controller is named).
pub(super) fn diagnose(
    processes: &[Process],
    recorder: &Recorder,
    recorded: u64,
    ticks: u64,
    detected_monotonic_ns: u64,
) -> Diagnosis {
    // Crashed: gone without saying how it ended (signal, panic, abort).
    let dead = processes.iter().find(|process| {
        process.exit.is_some()
            && !matches!(
                process.state(),
                Some(ProcessState::Done | ProcessState::Failed | ProcessState::Stopped)
            )
    });
    let failures: Vec<(&Process, ReportedFailure)> = processes
        .iter()
        .filter_map(|process| reported_failure(process).map(|failure| (process, failure)))
        .collect();
    let (process, culprit) = if let Some(process) = dead {
        (
            Some(process.role.name()),
            Some(format!(
                "{} {} at tick {} of {ticks}",
                process.role.name(),
                process.describe_exit(),
                recorded
            )),
        )
    } else {
        let blamed: Vec<ProcessRole> = failures
            .iter()
            .filter_map(|(_, failure)| failure.peer)
            .collect();
        let root = blamed
            .iter()
            .find(|peer| {
                !failures
                    .iter()
                    .any(|(process, failure)| process.role == **peer && failure.peer.is_some())
            })
            .copied()
            .or_else(|| failures.first().map(|(process, _)| process.role));
        (
            root.map(ProcessRole::name),
            root.map(|root| {
                format!(
                    "{} stalled or failed at tick {recorded} of {ticks}",
                    root.name()
                )
            }),
        )
    };
    let mut reports = Vec::new();
    for (process, failure) in &failures {
        let detail = process
            .last_log_line()
            .unwrap_or_else(|| failure.kind.describe().to_string());
        let peer = failure
            .peer
            .map(|peer| format!(" (waiting for {})", peer.name()))
            .unwrap_or_default();
        let tick = failure.tick;
        reports.push(format!(
            "{} failed at tick {tick}{peer}: {detail}",
            process.role.name()
        ));
    }
    Diagnosis {
        process,
        tick: recorded,
        culprit,
        reports,
        last_ticks: recorder.last_ticks(),
        detected_monotonic_ns,
    }
}

/// Who failed a run, as [`diagnose`] found it (also written to the run's
/// `failure.json`).
#[derive(Debug, serde::Serialize)]
pub struct Diagnosis {
    /// The culprit process, when one is known.
    pub process: Option<&'static str>,
    /// Ticks recorded when the failure was diagnosed: the tick it names.
    pub tick: u64,
    /// The culprit and the tick, e.g. `controller-proc was killed by
    /// signal 9 at tick 812 of 3000`.
    pub culprit: Option<String>,
    /// Each failed process's own report, e.g. `esc-bridge failed at tick
    /// 812 (waiting for controller-proc): …`.
    pub reports: Vec<String>,
    /// Newest tick seen per topic (plant, disturbance, command, ESC).
    pub last_ticks: [Option<u64>; 4],
    /// When the launcher first saw the failure (a child's exit, or a
    /// process's failure report), CLOCK_MONOTONIC ns: what a fault's own
    /// time is compared with to see how long detection took.
    pub detected_monotonic_ns: u64,
}

impl std::fmt::Display for Diagnosis {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for part in self.culprit.iter().chain(&self.reports) {
            write!(formatter, "{part}; ")?;
        }
        write_last_ticks(formatter, &self.last_ticks)
    }
}

/// The chain stopped advancing and nobody reported why.
#[derive(Debug, serde::Serialize)]
pub struct Stall {
    /// The first tick not recorded.
    pub tick: u64,
    /// How long nothing advanced, ms.
    pub waited_ms: u128,
    /// The processes still running.
    pub running: Vec<&'static str>,
    /// Newest tick seen per topic (plant, disturbance, command, ESC).
    pub last_ticks: [Option<u64>; 4],
    /// When the launcher gave up waiting, CLOCK_MONOTONIC ns.
    pub detected_monotonic_ns: u64,
}

impl std::fmt::Display for Stall {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            formatter,
            "the tick chain stopped at tick {} for {} ms with no process reporting why (running: {}); ",
            self.tick,
            self.waited_ms,
            self.running.join(", ")
        )?;
        write_last_ticks(formatter, &self.last_ticks)
    }
}

fn write_last_ticks(
    formatter: &mut std::fmt::Formatter<'_>,
    [plant, disturbance, command, esc]: &[Option<u64>; 4],
) -> std::fmt::Result {
    write!(
        formatter,
        "last ticks seen: plant {}, disturbance {}, controller {}, ESC {}",
        show(*plant),
        show(*disturbance),
        show(*command),
        show(*esc)
    )
}

pub(super) fn show(tick: Option<u64>) -> String {
    tick.map_or("-".to_string(), |tick| tick.to_string())
}

pub(super) fn stall_report(
    processes: &[Process],
    recorder: &Recorder,
    recorded: u64,
    timeout: Duration,
) -> Stall {
    Stall {
        tick: recorded,
        waited_ms: timeout.as_millis(),
        running: processes
            .iter()
            .filter(|process| process.exit.is_none())
            .map(|process| process.role.name())
            .collect(),
        last_ticks: recorder.last_ticks(),
        detected_monotonic_ns: rig_ipc::realtime::monotonic_now_ns(),
    }
}
