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

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use plant_proc::{PlantNode, PlantSetup};
use rig_ipc::handover::RunPlan;
use rig_ipc::ipc::{self, CHAIN_BUFFER, RECORD_WINDOW_TICKS};
use rig_ipc::ipc::{Transport, Waker};
use rig_ipc::process::{ProcessError, run_process};
use rig_ipc::realtime::{Pacer, monotonic_now_ns, spin_to_release};
use rig_ipc::shell::{PLANT_TIMER_MARGIN, Shell};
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

    /// Realtime: the producer is declared dead or stalled when no input of
    /// its own tick has arrived for the peer timeout (wall time, so a plant
    /// that is itself catching up does not blame its peers).
    fn check_alive(&self, tick: u64, timeout: Duration) -> Result<(), ProcessError> {
        if self.last_fresh.elapsed() >= timeout {
            return Err(ProcessError::InputTimeout {
                peer: self.peer,
                tick,
                waited_ms: timeout.as_millis() as u64,
            });
        }
        Ok(())
    }
}

/// Realtime: a tick whose release has already passed (the plant is catching
/// up after a stall) still waits this long for its inputs, so the chain can
/// answer instead of every catch-up tick missing.
const REALTIME_MIN_INPUT_WAIT: Duration = Duration::from_micros(300);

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
    progress: Subscriber<Transport, RecorderProgress, ()>,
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
        progress: shell
            .node
            .subscriber::<RecorderProgress>(services::RECORDER_PROGRESS, CHAIN_BUFFER)?,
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
    let Built {
        plant,
        states,
        disturbances,
        feedbacks,
        progress,
        wake_disturbance,
        wake_controller,
    } = built;
    let pacer = Pacer::new(start.start_monotonic_ns, run.period_ns);
    // No margin without a spin budget (see `--spin-us`).
    let early_ns = if run.spin_us == 0 {
        0
    } else {
        PLANT_TIMER_MARGIN.as_nanos() as u64
    };
    let early = Pacer::new(
        start.start_monotonic_ns.saturating_sub(early_ns),
        run.period_ns,
    );
    let mut timing = ProcessTiming::new(run, start, ROLE);
    let mut recorded_through: Option<u64> = None;
    // A producer's silence counts from tick 0's release, not from the start
    // message (which comes a fixed 50 ms before it): at a slowed period the
    // peer timeout is only a few periods long.
    let silent_since = match run.mode {
        RunMode::Lockstep => Instant::now(),
        RunMode::Realtime => {
            Instant::now()
                + Duration::from_nanos(start.start_monotonic_ns.saturating_sub(monotonic_now_ns()))
        }
    };
    let mut disturbance = InputSlot::<Disturbance>::new(ProcessRole::Disturbance, silent_since);
    let mut feedback = InputSlot::<EscFeedback>::new(ProcessRole::EscBridge, silent_since);
    // The previous tick's execution (its wake-up to the end of the
    // integration that produced the coming state), for the state's timing.
    let mut step_ns = 0;

    for tick in 0..start.ticks {
        let release = match run.mode {
            RunMode::Lockstep => {
                // Backpressure: stay within the recorder's window.
                let waiting_since = monotonic_now_ns();
                let started = Instant::now();
                let deadline = started + shell.input_timeout();
                loop {
                    while let Some(sample) = ipc::receive(progress, "recorder progress")? {
                        recorded_through = Some(sample.stamp.tick);
                    }
                    let allowed = recorded_through
                        .map_or(RECORD_WINDOW_TICKS, |done| done + 1 + RECORD_WINDOW_TICKS);
                    if tick < allowed {
                        break;
                    }
                    if Instant::now() >= deadline {
                        return Err(ProcessError::InputTimeout {
                            peer: ProcessRole::Launcher,
                            tick,
                            waited_ms: shell.input_timeout().as_millis() as u64,
                        });
                    }
                    shell.idle(started, deadline)?;
                }
                timing.release(tick, waiting_since)
            }
            RunMode::Realtime => {
                // Sleep until shortly before the release, then spin to it.
                spin_to_release(&early, &pacer, tick)?.1
            }
        };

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
        let deadline = match run.mode {
            RunMode::Lockstep => started + shell.input_timeout(),
            RunMode::Realtime => {
                let until_next_release = Duration::from_nanos(
                    pacer
                        .release_ns(tick + 1)
                        .saturating_sub(monotonic_now_ns()),
                );
                started + until_next_release.max(REALTIME_MIN_INPUT_WAIT)
            }
        };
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
            match run.mode {
                RunMode::Lockstep => shell.idle(started, deadline)?,
                // The answer is due within the tick: poll (an inbox wait
                // would round up to the kernel's clock tick, 1–4 ms).
                RunMode::Realtime => {
                    shell.check_stop()?;
                    std::thread::yield_now();
                }
            }
        }

        let (disturbance_now, feedback_now) = match (disturbance.current, feedback.current) {
            (Some(d), Some(f)) => (d, f),
            (d, f) => {
                if run.mode == RunMode::Lockstep {
                    let missing = if d.is_none() {
                        disturbance.peer
                    } else {
                        feedback.peer
                    };
                    return Err(ProcessError::InputTimeout {
                        peer: missing,
                        tick,
                        waited_ms: shell.input_timeout().as_millis() as u64,
                    });
                }
                // Realtime miss: integrate with what we have, unless a
                // producer has been silent for the peer timeout.
                disturbance.check_alive(tick, shell.input_timeout())?;
                feedback.check_alive(tick, shell.input_timeout())?;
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
