//! `plant-proc`: the simulated quadrotor as a rig process, and the clock
//! master of the tick chain.
//!
//! Per tick k: (lockstep) wait until the recorder is within its window, or
//! (realtime) sleep until the absolute release t0 + k·1 ms; publish plant
//! state k and wake the disturbance and controller processes; collect
//! disturbance k and ESC feedback k; integrate to k+1 with exactly those.
//!
//! Realtime: inputs not in by the next release are a deadline miss; the
//! plant then integrates with the last inputs it has (the physical world does
//! not wait) and counts the miss. An input missing for 100 consecutive ticks
//! (100 ms) means its producer died or stalled: the plant stops and names it.

use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use plant_proc::{PlantNode, PlantSetup};
use rig_ipc::handover::RunPlan;
use rig_ipc::ipc::{self, CHAIN_BUFFER, Transport, Waker};
use rig_ipc::pacing::{Lockstep, Pacing, Realtime, RecordWindow};
use rig_ipc::process::{ProcessError, run_process};
use rig_ipc::realtime::monotonic_now_ns;
use rig_ipc::shell::Shell;
use rig_ipc::tick_timing::ProcessTiming;
use rig_msgs::{
    Disturbance, EscFeedback, PlantState, ProcessRole, RecorderProgress, RunMode, Stamp, Stamped,
    TickTiming, services,
};
use rig_msgs::{RunControl, TimingReport};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

/// Latest sample of one input and when a fresh one last arrived.
struct InputSlot<T> {
    peer: ProcessRole,
    current: Option<T>,
    held: Option<T>,
    /// Wall time of the last input that arrived for its own tick.
    last_fresh: Instant,
}

impl<T: Stamped + Copy> InputSlot<T> {
    fn new(peer: ProcessRole, silent_since: Instant) -> Self {
        Self {
            peer,
            current: None,
            held: None,
            last_fresh: silent_since,
        }
    }

    /// Takes a received sample for `tick`; older ones are late (realtime) and
    /// dropped, newer ones break the chain.
    fn offer(&mut self, sample: T, tick: u64) -> Result<(), ProcessError> {
        let received = sample.stamp().tick;
        if received == tick {
            self.current = Some(sample);
            self.last_fresh = Instant::now();
        } else if received > tick {
            return Err(ProcessError::StaleInput {
                peer: self.peer,
                expected: tick,
                received,
            });
        }
        Ok(())
    }
}

const ROLE: ProcessRole = ProcessRole::Plant;

fn main() -> std::process::ExitCode {
    run_process(ROLE, setup, tick_loop)
}

/// Everything the plant builds before it reports ready.
struct Built {
    plant: PlantNode,
    states: Publisher<Transport, PlantState, ()>,
    disturbances: Subscriber<Transport, Disturbance, ()>,
    feedbacks: Subscriber<Transport, EscFeedback, ()>,
    window: RecordWindow,
    wake_disturbance: Waker,
    wake_controller: Waker,
}

fn setup(shell: &Shell, _run: &RunPlan, setup: PlantSetup) -> Result<Built, ProcessError> {
    Ok(Built {
        plant: PlantNode::from_setup(&setup)?,
        states: shell.node.publisher::<PlantState>(services::PLANT_STATE)?,
        disturbances: shell
            .node
            .subscriber::<Disturbance>(services::DISTURBANCE, CHAIN_BUFFER)?,
        feedbacks: shell
            .node
            .subscriber::<EscFeedback>(services::ESC_FEEDBACK, CHAIN_BUFFER)?,
        window: RecordWindow::new(
            shell
                .node
                .subscriber::<RecorderProgress>(services::RECORDER_PROGRESS, CHAIN_BUFFER)?,
        ),
        wake_disturbance: shell.node.waker(ProcessRole::Disturbance)?,
        wake_controller: shell.node.waker(ProcessRole::Controller)?,
    })
}

fn tick_loop(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    built: &mut Built,
) -> Result<TimingReport, ProcessError> {
    // The one place the mode is looked at: the loop is built for it.
    match run.mode {
        RunMode::Lockstep => plant_ticks(shell, run, start, Lockstep::new(run, start), built),
        RunMode::Realtime => plant_ticks(shell, run, start, Realtime::new(run, start), built),
    }
}

/// The plant's ticks on `pacing`: release, publish state k, collect
/// disturbance k and ESC feedback k, integrate to k+1.
fn plant_ticks<P: Pacing>(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    mut pacing: P,
    built: &mut Built,
) -> Result<TimingReport, ProcessError> {
    let Built {
        plant,
        states,
        disturbances,
        feedbacks,
        window,
        wake_disturbance,
        wake_controller,
    } = built;
    let mut timing = ProcessTiming::new(run, &pacing, ROLE);
    let silent_since = pacing.silent_since();
    let mut disturbance = InputSlot::<Disturbance>::new(ProcessRole::Disturbance, silent_since);
    let mut feedback = InputSlot::<EscFeedback>::new(ProcessRole::EscBridge, silent_since);
    // The previous tick's execution (its wake-up to the end of the
    // integration that produced the coming state), for the state's timing.
    let mut step_ns = 0;

    for tick in 0..start.ticks {
        let release = pacing.master_release(shell, tick, window)?;

        let mut state = plant.publish();
        state.timing = TickTiming {
            lateness_ns: release.lateness_ns,
            execution_ns: step_ns,
        };
        ipc::send(states, state, "plant state")?;
        wake_disturbance.wake()?;
        wake_controller.wake()?;

        // Collect the inputs of this tick.
        disturbance.current = None;
        feedback.current = None;
        let started = Instant::now();
        let deadline = pacing.inputs_until(tick, started);
        loop {
            while let Some(sample) = ipc::receive(disturbances, "disturbance")? {
                disturbance.offer(sample, tick)?;
            }
            while let Some(sample) = ipc::receive(feedbacks, "ESC feedback")? {
                feedback.offer(sample, tick)?;
            }
            if disturbance.current.is_some() && feedback.current.is_some() {
                break;
            }
            if Instant::now() >= deadline {
                break;
            }
            pacing.idle_for_inputs(shell, started, deadline)?;
        }

        let (disturbance_now, feedback_now) = match (disturbance.current, feedback.current) {
            (Some(d), Some(f)) => (d, f),
            (d, f) => {
                // A missing input: the pacing says whether the run stops
                // (lockstep) or flies on with the last input held
                // (realtime, until its producer has been silent too long).
                let timeout = shell.input_timeout();
                if d.is_none() {
                    pacing.on_missing_input(
                        disturbance.peer,
                        tick,
                        disturbance.last_fresh,
                        timeout,
                    )?;
                }
                if f.is_none() {
                    pacing.on_missing_input(feedback.peer, tick, feedback.last_fresh, timeout)?;
                }
                let mut d = d.or(disturbance.held).unwrap_or_default();
                let mut f = f.or(feedback.held).unwrap_or_else(|| EscFeedback {
                    rotor_speed_rad_s: state.rotor_speed_rad_s,
                    ..Default::default()
                });
                d.stamp = Stamp::new(tick, d.stamp.source_tick);
                f.stamp = Stamp::new(tick, f.stamp.source_tick);
                (d, f)
            }
        };
        disturbance.held = Some(disturbance_now);
        feedback.held = Some(feedback_now);
        plant
            .advance(&disturbance_now, &feedback_now)
            .map_err(|stale| ProcessError::StaleInput {
                peer: if stale.input == "disturbance" {
                    ProcessRole::Disturbance
                } else {
                    ProcessRole::EscBridge
                },
                expected: stale.expected,
                received: stale.received,
            })?;
        let done_ns = monotonic_now_ns();
        step_ns = done_ns.saturating_sub(release.woke_ns);
        timing.record(tick, &release, done_ns)?;
    }
    Ok(timing.report())
}
