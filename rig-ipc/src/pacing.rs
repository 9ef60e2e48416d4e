//! How a run's ticks are paced: the one place where lockstep and realtime
//! differ.
//!
//! A [`Pacing`] owns a tick's release, its deadline, how a process idles
//! while an input is missing and what a missing input means. Every tick
//! loop (the relays of [`crate::process::relay_loop`], the plant, the ESC
//! bridge) is generic over it and is started once with [`Lockstep`] or
//! [`Realtime`], so no loop branches on the mode inside its ticks.
//!
//! - [`Lockstep`]: a tick is released when its inputs are there; nothing
//!   has a deadline; an input that does not come within the input timeout
//!   means its producer is dead or stalled, and the run stops.
//! - [`Realtime`]: tick k is released at t0 + k·period; a tick done after
//!   the next release is a deadline miss; a consumer skips ahead to the
//!   newest input, and the plant flies on with the last input it has until
//!   its producer has been silent for the input timeout.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use rig_msgs::{ProcessRole, RecorderProgress, RunControl};

use crate::handover::RunPlan;
use crate::ipc::{self, RECORD_WINDOW_TICKS, Transport};
use crate::process::ProcessError;
use crate::realtime::{self, Pacer, Release, spin_to_release};
use crate::shell::{PLANT_TIMER_MARGIN, REALTIME_EARLY_WAKE, Shell, WAIT_SLICE};

/// A pacing strategy; see the module documentation.
pub trait Pacing {
    /// A consumer's release of `tick`, observed now (its input has just
    /// arrived after it started waiting at `waiting_since_ns`).
    fn consumer_release(&self, tick: u64, waiting_since_ns: u64) -> Release;

    /// How long after its release a tick must be done, ns.
    fn deadline_ns(&self) -> u64;

    /// Whether an input stamped `received` may answer a wait for `tick`
    /// (older stamps are already skipped): `Ok` takes it, and a consumer
    /// that is given a later tick skips ahead to it.
    fn accept_stamp(&self, peer: ProcessRole, tick: u64, received: u64)
    -> Result<(), ProcessError>;

    /// A consumer waiting for `tick`'s input since `started`, at most until
    /// `until`: blocks until something may have arrived.
    fn idle_for_input(
        &self,
        shell: &Shell,
        tick: u64,
        started: Instant,
        until: Instant,
    ) -> Result<(), ProcessError>;

    /// The clock master (the plant): waits until `tick` may be released.
    fn master_release(
        &mut self,
        shell: &Shell,
        tick: u64,
        window: &mut RecordWindow,
    ) -> Result<Release, ProcessError>;

    /// Since when a producer that has sent nothing counts as silent (the
    /// clock master's inputs, and every consumer's input).
    fn silent_since(&self) -> Instant;

    /// The clock master: until when it collects `tick`'s inputs, having
    /// started at `started`.
    fn inputs_until(&self, tick: u64, started: Instant) -> Instant;

    /// The clock master, collecting inputs: blocks until something may have
    /// arrived.
    fn idle_for_inputs(
        &self,
        shell: &Shell,
        started: Instant,
        until: Instant,
    ) -> Result<(), ProcessError>;

    /// The clock master: `peer`'s input of `tick` is missing at the end of
    /// collection, and its last fresh one came at `last_fresh`. `Ok`: fly
    /// on with the last input held.
    fn on_missing_input(
        &self,
        peer: ProcessRole,
        tick: u64,
        last_fresh: Instant,
        timeout: Duration,
    ) -> Result<(), ProcessError>;

    /// The ESC bridge: collects the telemetry answering a command
    /// (`timeout`: the input timeout).
    fn collect_telemetry(
        &self,
        telemetry: &mut impl Telemetry,
        timeout: Duration,
    ) -> Result<(), ProcessError>;
}

/// Where the ESC bridge's telemetry comes from (its CAN bus and bridge
/// core, for one command).
pub trait Telemetry {
    /// Whether every ESC has answered the command.
    fn all_in(&self) -> bool;
    /// Takes at most one frame, waiting at most `wait`; whether one came.
    fn receive(&mut self, wait: Duration) -> Result<bool, ProcessError>;
    /// The error of an ESC that did not answer within `waited`.
    fn missing(&self, waited: Duration) -> ProcessError;
}

/// The recorder's window the clock master must stay in (lockstep
/// backpressure: the launcher records every tick, so the plant may run at
/// most [`RECORD_WINDOW_TICKS`] ahead of it).
pub struct RecordWindow {
    progress: Subscriber<Transport, RecorderProgress, ()>,
    recorded_through: Option<u64>,
}

impl RecordWindow {
    /// The window over the recorder's progress reports.
    pub fn new(progress: Subscriber<Transport, RecorderProgress, ()>) -> Self {
        Self {
            progress,
            recorded_through: None,
        }
    }

    /// Takes the recorder's latest reports; whether `tick` is in the window.
    fn admits(&mut self, tick: u64) -> Result<bool, ProcessError> {
        while let Some(sample) = ipc::receive(&self.progress, "recorder progress")? {
            self.recorded_through = Some(sample.stamp.tick);
        }
        let allowed = self
            .recorded_through
            .map_or(RECORD_WINDOW_TICKS, |done| done + 1 + RECORD_WINDOW_TICKS);
        Ok(tick < allowed)
    }
}

/// `peer`'s input stamped `received` answered a wait for `tick`, and may not.
fn stale(peer: ProcessRole, tick: u64, received: u64) -> ProcessError {
    ProcessError::StaleInput {
        peer,
        expected: tick,
        received,
    }
}

/// Lockstep pacing.
pub struct Lockstep {
    ticks: u64,
    input_timeout: Duration,
}

impl Lockstep {
    /// The pacing of a lockstep run of `start.ticks` ticks.
    pub fn new(run: &RunPlan, start: &RunControl) -> Self {
        Self {
            ticks: start.ticks,
            input_timeout: run.input_timeout(),
        }
    }
}

impl Pacing for Lockstep {
    /// The release is when the process started waiting, so "lateness" is
    /// the time spent blocked on the chain.
    fn consumer_release(&self, _tick: u64, waiting_since_ns: u64) -> Release {
        let woke_ns = realtime::monotonic_now_ns();
        Release {
            release_ns: waiting_since_ns,
            woke_ns,
            lateness_ns: woke_ns.saturating_sub(waiting_since_ns),
        }
    }

    /// No deadlines in lockstep.
    fn deadline_ns(&self) -> u64 {
        u64::MAX / 2
    }

    /// Exactly `tick`: a later stamp means the chain broke.
    fn accept_stamp(
        &self,
        peer: ProcessRole,
        tick: u64,
        received: u64,
    ) -> Result<(), ProcessError> {
        if received >= self.ticks || received > tick {
            return Err(stale(peer, tick, received));
        }
        Ok(())
    }

    fn idle_for_input(
        &self,
        shell: &Shell,
        _tick: u64,
        started: Instant,
        until: Instant,
    ) -> Result<(), ProcessError> {
        shell.idle(started, until)
    }

    /// Backpressure: stay within the recorder's window.
    fn master_release(
        &mut self,
        shell: &Shell,
        tick: u64,
        window: &mut RecordWindow,
    ) -> Result<Release, ProcessError> {
        let waiting_since = realtime::monotonic_now_ns();
        let started = Instant::now();
        let deadline = started + self.input_timeout;
        while !window.admits(tick)? {
            if Instant::now() >= deadline {
                return Err(ProcessError::InputTimeout {
                    peer: ProcessRole::Launcher,
                    tick,
                    waited_ms: self.input_timeout.as_millis() as u64,
                });
            }
            shell.idle(started, deadline)?;
        }
        Ok(self.consumer_release(tick, waiting_since))
    }

    fn silent_since(&self) -> Instant {
        Instant::now()
    }

    fn inputs_until(&self, _tick: u64, started: Instant) -> Instant {
        started + self.input_timeout
    }

    fn idle_for_inputs(
        &self,
        shell: &Shell,
        started: Instant,
        until: Instant,
    ) -> Result<(), ProcessError> {
        shell.idle(started, until)
    }

    /// Every tick needs every input: a missing one stops the run.
    fn on_missing_input(
        &self,
        peer: ProcessRole,
        tick: u64,
        _last_fresh: Instant,
        timeout: Duration,
    ) -> Result<(), ProcessError> {
        Err(ProcessError::InputTimeout {
            peer,
            tick,
            waited_ms: timeout.as_millis() as u64,
        })
    }

    /// Until every ESC has answered (bounded by the input timeout): the
    /// run is a function of the commands.
    fn collect_telemetry(
        &self,
        telemetry: &mut impl Telemetry,
        timeout: Duration,
    ) -> Result<(), ProcessError> {
        let deadline = Instant::now() + timeout;
        while !telemetry.all_in() {
            let now = Instant::now();
            if now >= deadline {
                return Err(telemetry.missing(timeout));
            }
            telemetry.receive(deadline - now)?;
        }
        Ok(())
    }
}

/// Realtime pacing: absolute releases t0 + k·period.
pub struct Realtime {
    pacer: Pacer,
    /// The plant's timer: [`PLANT_TIMER_MARGIN`] before each release, the
    /// rest is spun (no margin without a spin budget).
    early: Pacer,
    spin: Duration,
    ticks: u64,
}

/// Realtime: a tick whose release has already passed (the plant is catching
/// up after a stall) still waits this long for its inputs, so the chain can
/// answer instead of every catch-up tick missing.
const REALTIME_MIN_INPUT_WAIT: Duration = Duration::from_micros(300);

impl Realtime {
    /// The pacing of the realtime run `start` began.
    pub fn new(run: &RunPlan, start: &RunControl) -> Self {
        let early_ns = if run.spin_us == 0 {
            0
        } else {
            PLANT_TIMER_MARGIN.as_nanos() as u64
        };
        Self {
            pacer: Pacer::new(start.start_monotonic_ns, run.period_ns),
            early: Pacer::new(
                start.start_monotonic_ns.saturating_sub(early_ns),
                run.period_ns,
            ),
            spin: run.spin(),
            ticks: start.ticks,
        }
    }
}

impl Pacing for Realtime {
    fn consumer_release(&self, tick: u64, _waiting_since_ns: u64) -> Release {
        let woke_ns = realtime::monotonic_now_ns();
        let release_ns = self.pacer.release_ns(tick);
        Release {
            release_ns,
            woke_ns,
            lateness_ns: woke_ns.saturating_sub(release_ns),
        }
    }

    fn deadline_ns(&self) -> u64 {
        self.pacer.period_ns()
    }

    /// The chain does not wait for a slow consumer, so after a stall the
    /// queue may hold later ticks: the newest at or after `tick` is taken
    /// (the caller counts the skipped ticks as misses). A stamp the
    /// producer cannot have reached is a broken peer, not a reason to skip
    /// ahead (or to loop for 2^64 ticks).
    fn accept_stamp(
        &self,
        peer: ProcessRole,
        tick: u64,
        received: u64,
    ) -> Result<(), ProcessError> {
        let elapsed_ns = realtime::monotonic_now_ns().saturating_sub(self.pacer.release_ns(0));
        let reachable = (elapsed_ns / self.pacer.period_ns() + 2).min(self.ticks);
        if received >= reachable {
            return Err(stale(peer, tick, received));
        }
        Ok(())
    }

    /// The input cannot come before the tick's release, so sleep until
    /// shortly before it, then yield-poll for the spin budget (an event
    /// wake-up costs tens of µs, a poll ~1 µs), then sleep on the inbox.
    fn idle_for_input(
        &self,
        shell: &Shell,
        tick: u64,
        _started: Instant,
        until: Instant,
    ) -> Result<(), ProcessError> {
        let release_ns = self.pacer.release_ns(tick);
        let now_ns = realtime::monotonic_now_ns();
        let spin_ns = self.spin.as_nanos() as u64;
        // With no spin budget (`--spin-us 0`, e.g. under SCHED_FIFO where
        // spinning eats the real-time bandwidth) wake at the release and
        // block on the inbox.
        let margin_ns = if spin_ns == 0 {
            0
        } else {
            REALTIME_EARLY_WAKE.as_nanos() as u64
        };
        let wake_ns = release_ns.saturating_sub(margin_ns);
        if now_ns < wake_ns {
            // Nothing can arrive before the release, so sleep on the clock
            // (µs precision) rather than on the inbox, whose timed wait has
            // millisecond granularity. At most one tick, so a stop is still
            // seen promptly.
            shell.check_stop()?;
            Pacer::new(wake_ns.min(now_ns + WAIT_SLICE.as_nanos() as u64), 1)
                .wait_until_release(0)?;
            return Ok(());
        }
        if now_ns < release_ns + spin_ns.max(margin_ns) {
            std::thread::yield_now();
            return Ok(());
        }
        shell.wait_on_inbox(until)
    }

    /// Sleep until shortly before the release, then spin to it.
    fn master_release(
        &mut self,
        _shell: &Shell,
        tick: u64,
        _window: &mut RecordWindow,
    ) -> Result<Release, ProcessError> {
        Ok(spin_to_release(&self.early, &self.pacer, tick)?.1)
    }

    /// A producer's silence counts from tick 0's release, not from the
    /// start message (50 ms before it, and the CAN ESCs' spool-up more): at
    /// a slowed period the peer timeout is only a few periods long.
    fn silent_since(&self) -> Instant {
        Instant::now()
            + Duration::from_nanos(
                self.pacer
                    .release_ns(0)
                    .saturating_sub(realtime::monotonic_now_ns()),
            )
    }

    /// Until the next release, but at least [`REALTIME_MIN_INPUT_WAIT`].
    fn inputs_until(&self, tick: u64, started: Instant) -> Instant {
        let until_next_release = Duration::from_nanos(
            self.pacer
                .release_ns(tick + 1)
                .saturating_sub(realtime::monotonic_now_ns()),
        );
        started + until_next_release.max(REALTIME_MIN_INPUT_WAIT)
    }

    /// The answer is due within the tick: poll (an inbox wait would round
    /// up to the kernel's clock tick, 1–4 ms).
    fn idle_for_inputs(
        &self,
        shell: &Shell,
        _started: Instant,
        _until: Instant,
    ) -> Result<(), ProcessError> {
        shell.check_stop()?;
        std::thread::yield_now();
        Ok(())
    }

    /// A deadline miss: fly on with the last input, unless its producer
    /// has been silent for the input timeout (wall time, so a plant that is
    /// itself catching up does not blame its peers).
    fn on_missing_input(
        &self,
        peer: ProcessRole,
        tick: u64,
        last_fresh: Instant,
        timeout: Duration,
    ) -> Result<(), ProcessError> {
        if last_fresh.elapsed() >= timeout {
            return Err(ProcessError::InputTimeout {
                peer,
                tick,
                waited_ms: timeout.as_millis() as u64,
            });
        }
        Ok(())
    }

    /// Take what has arrived; never wait for telemetry in realtime.
    fn collect_telemetry(
        &self,
        telemetry: &mut impl Telemetry,
        _timeout: Duration,
    ) -> Result<(), ProcessError> {
        while telemetry.receive(Duration::ZERO)? {}
        Ok(())
    }
}
