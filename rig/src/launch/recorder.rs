//! The recorder: pairs the four messages of each tick from their topics.

use std::collections::VecDeque;

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rig_ipc::ipc::{self, RigNode, SUBSCRIBER_BUFFER, Transport};
use rig_msgs::{Disturbance, EscFeedback, MotorCommand, PlantState, RunMode, Stamped, services};

use crate::sim::TickRecord;

use super::LaunchError;

/// Per-topic queues that pair the four messages of each tick.
pub(super) struct Recorder {
    pub(super) plant: Subscriber<Transport, PlantState, ()>,
    pub(super) disturbance: Subscriber<Transport, Disturbance, ()>,
    pub(super) command: Subscriber<Transport, MotorCommand, ()>,
    pub(super) esc: Subscriber<Transport, EscFeedback, ()>,
    pub(super) queues: (
        VecDeque<PlantState>,
        VecDeque<Disturbance>,
        VecDeque<MotorCommand>,
        VecDeque<EscFeedback>,
    ),
    pub(super) next_tick: u64,
    pub(super) dropped_ticks: u64,
    /// Newest tick received per topic (plant, disturbance, command, ESC).
    pub(super) last_seen: [Option<u64>; 4],
}

pub(super) fn drain<T: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static>(
    subscriber: &Subscriber<Transport, T, ()>,
    queue: &mut VecDeque<T>,
    last_seen: &mut Option<u64>,
    what: &'static str,
) -> Result<(), ipc::IpcError> {
    while let Some(sample) = ipc::receive(subscriber, what)? {
        *last_seen = Some(sample.stamp().tick);
        queue.push_back(sample);
    }
    Ok(())
}

/// An empty queue of `capacity` whose memory is already written: a burst
/// that fills it later (the launcher behind by hundreds of ticks) then
/// neither allocates nor faults in fresh pages, which a long run would
/// show as resident memory creeping up.
fn touched<T: Default + Clone>(capacity: usize) -> VecDeque<T> {
    let mut queue = VecDeque::with_capacity(capacity);
    queue.resize(capacity, T::default());
    queue.clear();
    queue
}

impl Recorder {
    pub(super) fn new(node: &RigNode) -> Result<Self, ipc::IpcError> {
        let capacity = 2 * SUBSCRIBER_BUFFER;
        Ok(Self {
            plant: node.subscriber(services::PLANT_STATE, SUBSCRIBER_BUFFER)?,
            disturbance: node.subscriber(services::DISTURBANCE, SUBSCRIBER_BUFFER)?,
            command: node.subscriber(services::MOTOR_COMMAND, SUBSCRIBER_BUFFER)?,
            esc: node.subscriber(services::ESC_FEEDBACK, SUBSCRIBER_BUFFER)?,
            queues: (
                touched(capacity),
                touched(capacity),
                touched(capacity),
                touched(capacity),
            ),
            next_tick: 0,
            dropped_ticks: 0,
            last_seen: [None; 4],
        })
    }

    /// Moves everything received into the queues and returns every tick
    /// that is now complete, in order.
    pub(super) fn collect(
        &mut self,
        mode: RunMode,
        complete: &mut Vec<TickRecord>,
    ) -> Result<(), LaunchError> {
        let seen = &mut self.last_seen;
        drain(&self.plant, &mut self.queues.0, &mut seen[0], "plant state")?;
        drain(
            &self.disturbance,
            &mut self.queues.1,
            &mut seen[1],
            "disturbance",
        )?;
        drain(
            &self.command,
            &mut self.queues.2,
            &mut seen[2],
            "motor command",
        )?;
        drain(&self.esc, &mut self.queues.3, &mut seen[3], "ESC feedback")?;
        loop {
            let (plant, disturbance, command, esc) = &mut self.queues;
            // Drop anything older than the tick being assembled (realtime
            // leftovers after a gap).
            let next = self.next_tick;
            while plant.front().is_some_and(|m| m.stamp.tick < next) {
                plant.pop_front();
            }
            while disturbance.front().is_some_and(|m| m.stamp.tick < next) {
                disturbance.pop_front();
            }
            while command.front().is_some_and(|m| m.stamp.tick < next) {
                command.pop_front();
            }
            while esc.front().is_some_and(|m| m.stamp.tick < next) {
                esc.pop_front();
            }
            let (Some(p), Some(d), Some(c), Some(e)) = (
                plant.front(),
                disturbance.front(),
                command.front(),
                esc.front(),
            ) else {
                return Ok(());
            };
            let ticks = [p.stamp.tick, d.stamp.tick, c.stamp.tick, e.stamp.tick];
            if ticks.iter().all(|tick| *tick == next) {
                complete.push(TickRecord {
                    plant: *p,
                    disturbance: *d,
                    command: *c,
                    esc: *e,
                });
                plant.pop_front();
                disturbance.pop_front();
                command.pop_front();
                esc.pop_front();
                self.next_tick += 1;
                continue;
            }
            match mode {
                RunMode::Lockstep => {
                    return Err(LaunchError::OutOfOrder { tick: next, ticks });
                }
                RunMode::Realtime => {
                    // A sample of this tick was lost (queue overflow): skip it.
                    self.dropped_ticks += 1;
                    self.next_tick += 1;
                }
            }
        }
    }

    /// Newest tick of each topic received (for diagnosis).
    pub(super) fn last_ticks(&self) -> [Option<u64>; 4] {
        self.last_seen
    }
}
