//! The allocatee side of dynamic node ID allocation (the spec's rules A to
//! E; `docs/can.md`, Node IDs): what an ESC out of the box does, on
//! messages and time passed in. `esc-sim --node-id dynamic` runs it, so the
//! allocator is tested against the behaviour of real firmware.
//!
//! - A: start the request timer with a random period in 600..=1000 ms.
//! - B: on its expiry, restart it and send a first stage (preferred node ID
//!   and the first 6 bytes of the unique ID).
//! - C: any Allocation restarts the timer (and cancels a pending follow-up).
//! - D: an allocator's echo that is a strict prefix of our unique ID
//!   schedules the next stage (up to 6 more bytes) after a random
//!   0..=400 ms follow-up delay.
//! - E: an allocator's echo of the whole unique ID with a node ID grants
//!   it.
//!
//! The random delays come from a generator seeded by the unique ID, so a
//! run is reproducible and two nodes still draw different delays.

use rig_msgs::noise::{SplitMix64, splitmix64};

use crate::dronecan::NodeId;
use crate::dronecan::protocol::{Allocation, BoundedBytes, UniqueId};

/// A node asking for its node ID.
#[derive(Clone, Debug)]
pub struct Allocatee {
    unique_id: UniqueId,
    preferred: u8,
    rng: SplitMix64,
    request_at_us: u64,
    /// The next stage to send: when, and from which byte of the unique ID.
    followup: Option<(u64, usize)>,
    granted: Option<NodeId>,
}

impl Allocatee {
    /// A node with `unique_id` that prefers `preferred` (0: no preference),
    /// starting at `now_us` (rule A).
    pub fn new(unique_id: UniqueId, preferred: u8, now_us: u64) -> Self {
        let seed = unique_id.chunks(8).fold(0u64, |acc, chunk| {
            let mut word = [0u8; 8];
            word.iter_mut().zip(chunk).for_each(|(w, &b)| *w = b);
            splitmix64(acc ^ u64::from_le_bytes(word))
        });
        let mut node = Self {
            unique_id,
            preferred: preferred & 0x7F,
            rng: SplitMix64(seed),
            request_at_us: 0,
            followup: None,
            granted: None,
        };
        node.restart_request_timer(now_us);
        node
    }

    /// The node ID granted, once it is.
    pub fn granted(&self) -> Option<NodeId> {
        self.granted
    }

    /// The unique ID.
    pub fn unique_id(&self) -> &UniqueId {
        &self.unique_id
    }

    /// When [`Self::poll`] next has something to send, µs (none once
    /// granted).
    pub fn next_event_us(&self) -> Option<u64> {
        if self.granted.is_some() {
            return None;
        }
        Some(match self.followup {
            Some((at_us, _)) => at_us.min(self.request_at_us),
            None => self.request_at_us,
        })
    }

    fn restart_request_timer(&mut self, now_us: u64) {
        let span = u64::from(Allocation::MAX_REQUEST_PERIOD_MS - Allocation::MIN_REQUEST_PERIOD_MS);
        let period_ms = u64::from(Allocation::MIN_REQUEST_PERIOD_MS) + self.rng.below(span + 1);
        self.request_at_us = now_us + period_ms * 1000;
    }

    fn stage(&self, from: usize, first: bool) -> Option<Allocation> {
        let end = (from + Allocation::MAX_LENGTH_OF_UNIQUE_ID_IN_REQUEST).min(16);
        let part = self.unique_id.get(from..end)?;
        Some(Allocation {
            node_id: self.preferred,
            first_part_of_unique_id: first,
            unique_id: BoundedBytes::new(part).ok()?,
        })
    }

    /// The request due at `now_us`, if any (rules B and D.2), to be sent
    /// as an anonymous broadcast.
    pub fn poll(&mut self, now_us: u64) -> Option<Allocation> {
        if self.granted.is_some() {
            return None;
        }
        if let Some((at_us, from)) = self.followup
            && now_us >= at_us
        {
            self.followup = None;
            return self.stage(from, false);
        }
        if now_us >= self.request_at_us {
            self.restart_request_timer(now_us);
            return self.stage(0, true);
        }
        None
    }

    /// Takes in an Allocation seen on the bus from `source` (`None`:
    /// another anonymous node's request) at `now_us` (rules C, D, E).
    pub fn handle(&mut self, message: &Allocation, source: Option<NodeId>, now_us: u64) {
        if self.granted.is_some() {
            return;
        }
        self.restart_request_timer(now_us);
        self.followup = None;
        if source.is_none() {
            return;
        }
        let echo = message.unique_id.as_slice();
        if !self.unique_id.starts_with(echo) {
            return;
        }
        if echo.len() == self.unique_id.len() {
            if let Ok(node) = NodeId::new(message.node_id) {
                self.granted = Some(node);
            }
            return;
        }
        let max_delay_ms = u64::from(Allocation::MAX_FOLLOWUP_DELAY_MS);
        let delay_us = self.rng.below(max_delay_ms + 1) * 1000;
        self.followup = Some((now_us + delay_us, echo.len()));
    }
}
