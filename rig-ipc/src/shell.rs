//! The connected process: its iceoryx2 node, its inbox, the launcher's
//! run control and its own health channel, and the bounded waits every
//! tick loop is built from.
//!
//! Every wait is bounded: inputs by the input timeout (lockstep
//! `--timeout-ms`, realtime `--peer-timeout-ms`), the start by
//! [`START_TIMEOUT`]. A process that waits never spins unboundedly: it may
//! yield-poll for its spin budget, then blocks on its inbox in slices so it
//! can notice a `Stop`.

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use rig_msgs::{
    FailureKind, Health, ProcessRole, ProcessState, RunCommand, RunControl, Stamp, Stamped,
    TimingReport, services,
};

use crate::handover::RunPlan;
use crate::ipc::{self, CHAIN_BUFFER, Inbox, IpcError, RigNode, Transport, Waker};
use crate::pacing::Pacing;
use crate::process::ProcessError;

/// How long a process waits for the launcher's start after reporting ready:
/// longer than the launcher waits for the last one, `--ready-timeout-s`
/// (at most 25 s) plus the bridge's listening before a realtime run on CAN
/// ESCs (8 s of simulated time, 80 s at the slowest period).
pub const START_TIMEOUT: Duration = Duration::from_secs(120);

/// Realtime: the plant's timer fires this long before each release and the
/// rest is spun, so timer wake-up lateness does not delay the tick (none
/// with `--spin-us 0`).
pub const PLANT_TIMER_MARGIN: Duration = Duration::from_micros(200);

/// Realtime: consumers stop sleeping this long before a tick's release and
/// poll until this long after it, so the plant's state reaches them without
/// an event wake-up. A timed sleep itself wakes 50–200 µs late on a VM
/// without SCHED_FIFO, hence the margin.
pub const REALTIME_EARLY_WAKE: Duration = Duration::from_micros(200);

/// Longest single block on the inbox, so a `Stop` is seen promptly even
/// when no producer notifies.
pub(crate) const WAIT_SLICE: Duration = Duration::from_millis(20);

/// How much longer than the launcher's own wait for the last report (the
/// input timeout plus 1 s) a finished process waits to be released.
const LINGER_MARGIN: Duration = Duration::from_secs(2);

/// A connected process.
pub struct Shell {
    /// Which process this is.
    pub role: ProcessRole,
    /// Its iceoryx2 node, for the process's own ports.
    pub node: RigNode,
    /// Where its producers' wake-ups arrive.
    pub inbox: Inbox,
    control: Subscriber<Transport, RunControl, ()>,
    health: Publisher<Transport, Health, ()>,
    launcher: Waker,
    config_hash: u64,
    input_timeout: Duration,
    spin: Duration,
}

impl Shell {
    /// Connects `role` to its rig (the caller reports `Ready` once its own
    /// ports and models are built).
    pub fn connect(role: ProcessRole, run: &RunPlan) -> Result<Self, IpcError> {
        let node = RigNode::new(&run.rig_id, role)?;
        let shell = Self {
            role,
            inbox: node.inbox(role)?,
            control: node.subscriber::<RunControl>(services::RUN_CONTROL, CHAIN_BUFFER)?,
            health: node.publisher::<Health>(services::HEALTH)?,
            launcher: node.waker(ProcessRole::Launcher)?,
            node,
            config_hash: run.config_hash,
            input_timeout: run.input_timeout(),
            spin: run.spin(),
        };
        Ok(shell)
    }

    /// Publishes this process's health and wakes the launcher.
    pub fn report(
        &self,
        state: ProcessState,
        tick: u64,
        error: Option<&ProcessError>,
        timing: TimingReport,
    ) -> Result<(), IpcError> {
        let (failure, peer, failed_tick) =
            error.map_or((FailureKind::None, 0, 0), ProcessError::failure);
        let health = Health {
            stamp: Stamp::new(tick, tick),
            process: self.role.code(),
            state: state as u32,
            pid: std::process::id(),
            failure: failure as u32,
            failed_tick,
            peer,
            _pad: 0,
            config_hash: self.config_hash,
            timing,
        };
        ipc::send(&self.health, health, "health")?;
        self.launcher.wake()
    }

    /// Waits for `Start` (bounded); refuses a launcher with another hash.
    pub fn await_start(&self) -> Result<RunControl, ProcessError> {
        let deadline = Instant::now() + START_TIMEOUT;
        loop {
            if let Some(signal) = crate::signals::received() {
                return Err(ProcessError::Signal { signal });
            }
            if let Some(control) = ipc::receive(&self.control, "run control")? {
                match RunCommand::from_code(control.command)? {
                    RunCommand::Start if control.config_hash != self.config_hash => {
                        return Err(ProcessError::ConfigMismatch {
                            launcher: control.config_hash,
                            ours: self.config_hash,
                        });
                    }
                    RunCommand::Start => return Ok(control),
                    RunCommand::Stop => return Err(ProcessError::Stopped),
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ProcessError::StartTimeout);
            }
            self.inbox.wait((deadline - now).min(WAIT_SLICE))?;
        }
    }

    /// After the last tick: waits until the launcher releases the rig (its
    /// stop once every process is done), at most the launcher's own wait
    /// for the last report plus a second, so a process whose launcher is
    /// gone still exits.
    pub fn linger(&self) -> Result<(), ProcessError> {
        let until = Instant::now() + self.input_timeout + LINGER_MARGIN;
        loop {
            match self.check_stop() {
                Err(ProcessError::Stopped) => return Ok(()),
                Err(error) => return Err(error),
                Ok(()) => {}
            }
            let now = Instant::now();
            if now >= until {
                return Err(ProcessError::NotReleased {
                    waited_ms: (self.input_timeout + LINGER_MARGIN).as_millis() as u64,
                });
            }
            self.inbox.wait((until - now).min(WAIT_SLICE))?;
        }
    }

    /// Returns `Err(Stopped)` if the launcher asked to stop, `Err(Signal)`
    /// if a caught stop signal arrived ([`crate::signals`]).
    pub fn check_stop(&self) -> Result<(), ProcessError> {
        if let Some(signal) = crate::signals::received() {
            return Err(ProcessError::Signal { signal });
        }
        while let Some(control) = ipc::receive(&self.control, "run control")? {
            if RunCommand::from_code(control.command)? == RunCommand::Stop {
                return Err(ProcessError::Stopped);
            }
        }
        Ok(())
    }

    /// Blocks until something may have arrived or `until` passes: yield-polls
    /// during the spin budget (measured from `started`), then sleeps on the
    /// inbox in slices. Also watches for `Stop`.
    pub fn idle(&self, started: Instant, until: Instant) -> Result<(), ProcessError> {
        let now = Instant::now();
        if now.duration_since(started) < self.spin {
            std::thread::yield_now();
            return Ok(());
        }
        self.check_stop()?;
        if now < until {
            self.inbox.wait((until - now).min(WAIT_SLICE))?;
        }
        Ok(())
    }

    /// Watches for `Stop`, then blocks on the inbox until something may
    /// have arrived or `until` passes (at most one slice).
    pub(crate) fn wait_on_inbox(&self, until: Instant) -> Result<(), ProcessError> {
        self.check_stop()?;
        let now = Instant::now();
        if now < until {
            self.inbox.wait((until - now).min(WAIT_SLICE))?;
        }
        Ok(())
    }

    /// How long an input may be missing before its producer is declared
    /// dead or stalled.
    pub fn input_timeout(&self) -> Duration {
        self.input_timeout
    }

    /// Waits for the sample of tick `tick` from `peer` (bounded by the input
    /// timeout). Older samples are skipped; `pacing` decides whether a later
    /// one is taken (realtime: the newest, and the caller skips ahead to its
    /// tick, counting the skipped ticks as misses) or breaks the chain
    /// (lockstep).
    pub fn await_input<T, P>(
        &self,
        subscriber: &Subscriber<Transport, T, ()>,
        tick: u64,
        peer: ProcessRole,
        pacing: &P,
    ) -> Result<T, ProcessError>
    where
        T: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static,
        P: Pacing,
    {
        // Silence counts from tick 0's release in realtime, not from the
        // start message: with CAN ESCs the motors spool up in between.
        let started = pacing.silent_since();
        let deadline = started + self.input_timeout;
        let mut newest: Option<T> = None;
        loop {
            while let Some(sample) = ipc::receive(subscriber, peer.name())? {
                let received = sample.stamp().tick;
                if received < tick {
                    continue;
                }
                pacing.accept_stamp(peer, tick, received)?;
                newest = Some(sample);
            }
            if let Some(sample) = newest {
                return Ok(sample);
            }
            if Instant::now() >= deadline {
                return Err(ProcessError::InputTimeout {
                    peer,
                    tick,
                    waited_ms: self.input_timeout.as_millis() as u64,
                });
            }
            pacing.idle_for_input(self, tick, started, deadline)?;
        }
    }
}
