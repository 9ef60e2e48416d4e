//! The run itself: every process ready with our configuration, the start,
//! and the recording loop until every tick is in or something goes wrong.

use std::fs::File;
use std::io::BufWriter;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use rig_ipc::ipc::{self, SUBSCRIBER_BUFFER, Transport};
use rig_ipc::realtime::monotonic_now_ns;
use rig_msgs::{
    Health, ProcessState, RecorderProgress, RunCommand, RunControl, RunMode, Stamp, TimingReport,
};

use crate::metrics::MetricsAccumulator;
use crate::rerun::{RecordSummary, RerunRecorder};
use crate::resolve::ResolvedRun;
use crate::sim::TickRecord;
use crate::telemetry::TelemetryWriter;

use super::children::{Process, send_control};
use super::diagnosis::{
    all_settled, diagnose, read_health, reported_failure, settle_time, something_wrong,
    stall_report,
};
use super::memory::{RssJson, Sampler, rss_kib};
use super::recorder::Recorder;
use super::report::{EscLinkJson, ProcessTimingJson, RunTiming, latency_json};
use super::{
    LaunchError, LaunchOptions, RunOutcome, interrupted, output_error, rerun_failed, write_json,
};

/// Realtime: tick 0 is released this long after the start message, so every
/// process is waiting when it comes.
pub(super) const REALTIME_START_DELAY: Duration = Duration::from_millis(50);

/// The recorder publishes its progress every this many ticks.
pub(super) const PROGRESS_EVERY_TICKS: u64 = 32;

#[allow(clippy::too_many_arguments)]
pub(super) fn supervise(
    run: &ResolvedRun,
    recorder: &mut Recorder,
    health: &Subscriber<Transport, Health, ()>,
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    progress_out: &iceoryx2::port::publisher::Publisher<Transport, RecorderProgress, ()>,
    inbox: &ipc::Inbox,
    wakers: &[ipc::Waker],
    processes: &mut [Process],
    mut options: LaunchOptions<'_>,
    spool_up_sim_us: Option<u64>,
) -> Result<RunOutcome, LaunchError> {
    let ticks = run.scenario.ticks();

    await_ready(run, health, inbox, processes, options.ready_timeout)?;
    // Realtime on CAN ESCs: the bridge spools the motors up from rest
    // before tick 0, which is released that much later.
    let spool_up = match (run.plan.mode, spool_up_sim_us) {
        (RunMode::Realtime, Some(sim_us)) => Duration::from_nanos(
            (sim_us as f64 * 1000.0 * run.plan.period_ns as f64 / rig_msgs::TICK_PERIOD_NS as f64)
                as u64,
        ),
        _ => Duration::ZERO,
    };
    let started = start(run, control, wakers, ticks, spool_up)?;
    // 3. Record.
    let telemetry_path = options.out_dir.join("telemetry.csv");
    let mut telemetry = if options.telemetry {
        let file = File::create(&telemetry_path).map_err(output_error(&telemetry_path))?;
        Some(
            TelemetryWriter::new(
                BufWriter::with_capacity(1 << 20, file),
                &run.scenario.vehicle,
            )
            .map_err(output_error(&telemetry_path))?,
        )
    } else {
        None
    };
    let onset = run.scenario.disturbance.onset_s();
    let mut metrics =
        MetricsAccumulator::new(&run.scenario, run.scenario.controller.kind.name(), onset);
    // Written once, as the recorder's queues are (`recorder::touched`).
    let mut complete = vec![TickRecord::default(); 2 * SUBSCRIBER_BUFFER];
    complete.clear();
    let mut last_link: Option<rig_msgs::EscLinkStats> = None;
    let mut last_published_progress: Option<u64> = None;
    let stall_timeout = run.plan.input_timeout() + Duration::from_millis(500);
    let mut last_advance = started;
    let mut last_recorded = 0;
    let mut wall_s: Option<f64> = None;
    let mut all_recorded_at: Option<Instant> = None;
    let done_timeout = run.plan.input_timeout() + Duration::from_secs(1);
    let mut rss_sampler = Sampler::new();
    let mut launcher_rss = RssJson::default();
    loop {
        complete.clear();
        recorder.collect(run.plan.mode, &mut complete)?;
        for record in &complete {
            if let Some(telemetry) = telemetry.as_mut() {
                telemetry
                    .write(record)
                    .map_err(output_error(&telemetry_path))?;
            }
            metrics.push(record);
            last_link = Some(record.esc.link);
            if let Some(rerun) = options.rerun.as_mut() {
                rerun.push(record).map_err(rerun_failed)?;
            }
        }
        let recorded = recorder.next_tick;
        if recorded > last_recorded {
            last_recorded = recorded;
            last_advance = Instant::now();
            if let Some(progress) = options.progress.as_mut() {
                progress(recorded);
            }
        }
        if recorded > 0 {
            let through = recorded - 1;
            let due = last_published_progress
                .is_none_or(|published| through >= published + PROGRESS_EVERY_TICKS);
            if due || recorded == ticks {
                ipc::send(
                    progress_out,
                    RecorderProgress {
                        stamp: Stamp::new(through, through),
                    },
                    "recorder progress",
                )?;
                wakers[0].wake()?;
                last_published_progress = Some(through);
            }
        }
        if rss_sampler.due() {
            for process in processes
                .iter_mut()
                .filter(|process| process.exit.is_none())
            {
                if let Some(kib) = rss_kib(process.child.id()) {
                    process.rss.push(kib, recorded);
                }
            }
            if let Some(kib) = rss_kib(std::process::id()) {
                launcher_rss.push(kib, recorded);
            }
        }
        // Exits first, then health: a process that reported and exited in
        // between is then seen with its report, never as a crash.
        for process in processes.iter_mut() {
            process.poll_exit();
        }
        read_health(health, processes)?;
        if recorded >= ticks {
            wall_s.get_or_insert_with(|| started.elapsed().as_secs_f64());
            let finished_at = *all_recorded_at.get_or_insert_with(Instant::now);
            if processes
                .iter()
                .all(|process| process.state() == Some(ProcessState::Done))
            {
                break;
            }
            if finished_at.elapsed() > done_timeout {
                let missing: Vec<&str> = processes
                    .iter()
                    .filter(|process| process.state() != Some(ProcessState::Done))
                    .map(|process| process.role.name())
                    .collect();
                return Err(LaunchError::NotDone {
                    missing: missing.join(", "),
                    waited_ms: done_timeout.as_millis(),
                });
            }
        }
        if something_wrong(processes) {
            let detected_monotonic_ns = monotonic_now_ns();
            // Give the other processes a moment to report too: the first
            // report is often a downstream symptom, not the cause.
            let settle_until = Instant::now() + settle_time(run.plan.input_timeout());
            while Instant::now() < settle_until && !all_settled(processes) {
                inbox.wait(Duration::from_millis(2))?;
                for process in processes.iter_mut() {
                    process.poll_exit();
                }
                read_health(health, processes)?;
            }
            if let Some(writer) = telemetry.take() {
                let _ = writer.finish();
            }
            return Err(LaunchError::RunFailed(Box::new(diagnose(
                processes,
                recorder,
                recorded,
                ticks,
                detected_monotonic_ns,
            ))));
        }
        if last_advance.elapsed() > stall_timeout && recorded < ticks {
            if let Some(writer) = telemetry.take() {
                let _ = writer.finish();
            }
            return Err(LaunchError::Stalled(Box::new(stall_report(
                processes,
                recorder,
                recorded,
                stall_timeout,
            ))));
        }
        if let Some(signal) = interrupted() {
            // Both files end at the last recorded tick, both complete.
            if let Some(writer) = telemetry.take() {
                writer.finish().map_err(output_error(&telemetry_path))?;
            }
            let rerun = options
                .rerun
                .take()
                .map(|rerun| rerun.finish().map_err(rerun_failed))
                .transpose()?;
            return Err(LaunchError::Interrupted {
                tick: recorded,
                signal,
                rerun,
            });
        }
        inbox.wait(Duration::from_millis(1))?;
    }
    let wall_s = wall_s.unwrap_or_else(|| started.elapsed().as_secs_f64());
    if let Some(writer) = telemetry.take() {
        writer.finish().map_err(output_error(&telemetry_path))?;
    }
    let rerun = options
        .rerun
        .take()
        .map(RerunRecorder::finish)
        .transpose()
        .map_err(rerun_failed)?;

    let metrics = metrics.finish();
    let metrics_path = options.out_dir.join("metrics.json");
    write_json(&metrics_path, &metrics)?;
    // timing.json is written by `launch` once the ESC emulator is stopped.
    let timing = run_timing(
        run,
        ticks,
        wall_s,
        recorder,
        rerun,
        processes,
        last_link,
        launcher_rss,
        &options,
    );
    Ok(RunOutcome { metrics, timing })
}

/// Waits until every process reports ready with our configuration hash
/// (bounded by `ready_timeout`); a process that fails, exits or resolved
/// another configuration first ends the run.
fn await_ready(
    run: &ResolvedRun,
    health: &Subscriber<Transport, Health, ()>,
    inbox: &ipc::Inbox,
    processes: &mut [Process],
    ready_timeout: Duration,
) -> Result<(), LaunchError> {
    let ready_deadline = Instant::now() + ready_timeout;
    loop {
        if let Some(signal) = interrupted() {
            return Err(LaunchError::Interrupted {
                tick: 0,
                signal,
                rerun: None,
            });
        }
        for process in processes.iter_mut() {
            process.poll_exit();
        }
        read_health(health, processes)?;
        if let Some(process) = processes
            .iter()
            .find(|process| reported_failure(process).is_some())
        {
            return Err(LaunchError::FailedBeforeStart {
                process: process.role.name(),
                last_line: process.last_log_line(),
            });
        }
        for process in processes.iter_mut() {
            if let Some(report) = process.health
                && report.config_hash != run.plan.config_hash
            {
                return Err(LaunchError::ConfigMismatch {
                    process: process.role.name(),
                    theirs: report.config_hash,
                    ours: run.plan.config_hash,
                });
            }
            if process.exit.is_some() {
                return Err(LaunchError::ExitedBeforeStart {
                    process: process.role.name(),
                    exit: process.describe_exit(),
                    last_line: process.last_log_line(),
                });
            }
        }
        if processes
            .iter()
            .all(|process| process.state() == Some(ProcessState::Ready))
        {
            break;
        }
        let now = Instant::now();
        let late: Vec<&Process> = processes
            .iter()
            .filter(|process| {
                process.state() != Some(ProcessState::Ready)
                    && now >= ready_deadline + process.listening
            })
            .collect();
        if let Some(last) = late.iter().map(|process| process.listening).max() {
            let missing: Vec<&str> = late.iter().map(|process| process.role.name()).collect();
            return Err(LaunchError::NotReady {
                missing: missing.join(", "),
                waited_s: (ready_timeout + last).as_secs(),
            });
        }
        inbox.wait(Duration::from_millis(5))?;
    }

    Ok(())
}

/// Sends the start (realtime: tick 0 released [`REALTIME_START_DELAY`]
/// plus `spool_up` from now) and returns when the run's wall time begins:
/// when the start went out, after the spool-up.
fn start(
    run: &ResolvedRun,
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    wakers: &[ipc::Waker],
    ticks: u64,
    spool_up: Duration,
) -> Result<Instant, LaunchError> {
    let start_monotonic_ns = match run.plan.mode {
        RunMode::Lockstep => 0,
        RunMode::Realtime => {
            monotonic_now_ns() + (REALTIME_START_DELAY + spool_up).as_nanos() as u64
        }
    };
    let started = Instant::now();
    send_control(
        control,
        wakers,
        RunControl {
            stamp: Stamp::new(0, 0),
            command: RunCommand::Start as u32,
            mode: run.plan.mode as u32,
            config_hash: run.plan.config_hash,
            ticks,
            start_monotonic_ns,
        },
    )?;

    Ok(started + spool_up)
}

/// `timing.json`'s content (without the ESC link's interface name, which
/// `launch` fills in).
#[allow(clippy::too_many_arguments)]
fn run_timing(
    run: &ResolvedRun,
    ticks: u64,
    wall_s: f64,
    recorder: &Recorder,
    rerun: Option<RecordSummary>,
    processes: &[Process],
    last_link: Option<rig_msgs::EscLinkStats>,
    launcher_rss: RssJson,
    options: &LaunchOptions<'_>,
) -> RunTiming {
    RunTiming {
        mode: run.plan.mode.name(),
        ticks,
        wall_s,
        ticks_per_s: ticks as f64 / wall_s.max(1e-9),
        real_time_factor: ticks as f64 * rig_msgs::TICK_PERIOD_S / wall_s.max(1e-9),
        period_us: (run.plan.mode == RunMode::Realtime).then_some(run.plan.period_ns / 1000),
        recorder_dropped_ticks: recorder.dropped_ticks,
        launcher_rss,
        rerun,
        processes: processes
            .iter()
            .map(|process| {
                let report: TimingReport = process
                    .health
                    .map(|health| health.timing)
                    .unwrap_or_default();
                ProcessTimingJson {
                    process: process.role.name(),
                    ticks: report.ticks,
                    misses: report.misses,
                    grace_misses: report.grace_misses,
                    first_miss_tick: (report.first_miss_tick != u64::MAX)
                        .then_some(report.first_miss_tick),
                    loop_allocations: report.loop_allocations,
                    lateness: latency_json(&report.lateness),
                    execution: latency_json(&report.execution),
                    rss: process.rss,
                }
            })
            .collect(),
        esc_link: last_link
            .filter(|_| options.can.is_some())
            .map(|counters| EscLinkJson {
                interface: String::new(),
                counters,
            }),
    }
}
