//! The dynamic node ID allocation server (`docs/can.md`, Node IDs): the
//! spec's centralised allocator for classic CAN, as ArduPilot's DNA server
//! and pydronecan's run it, on transfers and time passed in.
//!
//! An anonymous node sends its unique ID in three stages (6, 6 and 4
//! bytes). After each stage the allocator echoes the bytes received so far,
//! which tells the node to send the next ones; once all 16 are in, the echo
//! carries the granted node ID. A first stage always starts over, and a
//! stage that does not follow within `FOLLOWUP_TIMEOUT_MS` is forgotten.
//!
//! The node ID granted is the one the table already has for that unique
//! ID; otherwise the spec's search: from the preferred ID upward to 125,
//! then downward, or from 125 downward with no preference. IDs taken are
//! the table's, every node seen on the bus, the allocator's own, and 126
//! and 127 (reserved for maintenance tools).
//!
//! Two allocators must never both answer. The allocator listens for
//! `discovery_us` first (long enough for every node with an ID to publish
//! NodeStatus once, and for a rival allocator to show itself), and the
//! first Allocation it sees from any other node with an ID, which can only
//! be another allocator's answer, makes it stand down for good.

use crate::dronecan::protocol::{Allocation, BoundedBytes, UniqueId};
use crate::dronecan::{Message, NodeId, Port, ReceivedTransfer};

use super::table::AllocationTable;

/// Highest node ID the allocator grants (126 and 127 are for tools).
pub const MAX_ALLOCATED_NODE_ID: u8 = 125;

/// Default listening time before the first answer, µs: NodeStatus's
/// longest period (1 s) and a margin.
pub const DEFAULT_DISCOVERY_US: u64 = 1_500_000;

/// What the allocator is and knows at start.
#[derive(Clone, Debug)]
pub struct AllocatorConfig {
    /// The allocator's own node ID (never granted).
    pub own_node_id: NodeId,
    /// Listen this long before answering, µs.
    pub discovery_us: u64,
}

/// What a received transfer led to, beyond the answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AllocatorEvent {
    /// A node was granted `node_id`; `new`: the table did not have it yet
    /// (the shell saves the table).
    Granted {
        /// The node's unique ID.
        unique_id: UniqueId,
        /// The node ID granted.
        node_id: NodeId,
        /// First time this unique ID got an ID.
        new: bool,
    },
    /// An Allocation from node `other`: another allocator is on the bus,
    /// and this one no longer answers.
    StoodDown {
        /// The other allocator's node ID.
        other: NodeId,
    },
    /// A whole unique ID arrived but every ID up to 125 is taken.
    NoFreeId {
        /// The node's unique ID.
        unique_id: UniqueId,
    },
}

/// The result of one received transfer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AllocatorOutput {
    /// The Allocation to broadcast from the allocator's node, if any.
    pub answer: Option<Allocation>,
    /// What happened, if anything worth reporting.
    pub event: Option<AllocatorEvent>,
}

/// The allocation server.
#[derive(Clone, Debug)]
pub struct Allocator {
    config: AllocatorConfig,
    table: AllocationTable,
    /// Node IDs seen on the bus.
    seen: [bool; 128],
    started_us: u64,
    /// The unique ID received so far and when its last part came.
    query: BoundedBytes<16>,
    query_us: u64,
    stood_down: Option<NodeId>,
}

impl Allocator {
    /// An allocator with `table` (read from its file), listening from
    /// `now_us`.
    pub fn new(config: AllocatorConfig, table: AllocationTable, now_us: u64) -> Self {
        Self {
            config,
            table,
            seen: [false; 128],
            started_us: now_us,
            query: BoundedBytes::EMPTY,
            query_us: now_us,
            stood_down: None,
        }
    }

    /// The table, with every grant so far.
    pub fn table(&self) -> &AllocationTable {
        &self.table
    }

    /// The other allocator this one stood down for, if it did.
    pub fn stood_down_for(&self) -> Option<NodeId> {
        self.stood_down
    }

    /// Notes a node ID in use (any transfer from it, NodeStatus above all).
    pub fn note_node(&mut self, node: NodeId) {
        if let Some(seen) = self.seen.get_mut(usize::from(node.get())) {
            *seen = true;
        }
    }

    /// Takes in a received transfer: any transfer's source is noted as in
    /// use; an Allocation may be answered.
    pub fn handle(&mut self, transfer: &ReceivedTransfer, now_us: u64) -> AllocatorOutput {
        if let Some(source) = transfer.source() {
            self.note_node(source);
        }
        if transfer.port() != Port::Message(Allocation::DATA_TYPE_ID) {
            return AllocatorOutput::default();
        }
        let Ok(message) = transfer.decode::<Allocation>() else {
            return AllocatorOutput::default();
        };
        match transfer.source() {
            Some(other) => self.rival(other),
            None => self.request(&message, now_us),
        }
    }

    fn rival(&mut self, other: NodeId) -> AllocatorOutput {
        if self.stood_down.is_some() || other == self.config.own_node_id {
            return AllocatorOutput::default();
        }
        self.stood_down = Some(other);
        AllocatorOutput {
            answer: None,
            event: Some(AllocatorEvent::StoodDown { other }),
        }
    }

    fn request(&mut self, message: &Allocation, now_us: u64) -> AllocatorOutput {
        let listening = now_us.saturating_sub(self.started_us) < self.config.discovery_us;
        if self.stood_down.is_some() || listening {
            return AllocatorOutput::default();
        }
        let timeout_us = u64::from(Allocation::FOLLOWUP_TIMEOUT_MS) * 1000;
        if now_us.saturating_sub(self.query_us) > timeout_us {
            self.query = BoundedBytes::EMPTY;
        }
        if message.first_part_of_unique_id {
            // A node that saw another allocation exchange starts over with a
            // first stage, so a first stage always wins over a half query.
            self.query = BoundedBytes::EMPTY;
        } else if self.query.is_empty() {
            return AllocatorOutput::default();
        }
        let query_so_far = self.query;
        let so_far = query_so_far.as_slice();
        let part = message.unique_id.as_slice();
        let total = so_far.len() + part.len();
        let mut received = [0u8; 16];
        let (Some(head), Some(rest)) = (
            received.get_mut(..so_far.len()),
            // `None` past 16 bytes: not a request of this protocol.
            (total <= 16).then_some(part),
        ) else {
            self.query = BoundedBytes::EMPTY;
            return AllocatorOutput::default();
        };
        head.copy_from_slice(so_far);
        if let Some(destination) = received.get_mut(so_far.len()..total) {
            destination.copy_from_slice(rest);
        }
        let Ok(query) = BoundedBytes::new(received.get(..total).unwrap_or(&[])) else {
            self.query = BoundedBytes::EMPTY;
            return AllocatorOutput::default();
        };
        self.query = query;
        self.query_us = now_us;
        if total < 16 {
            return AllocatorOutput {
                answer: Some(Allocation {
                    node_id: 0,
                    first_part_of_unique_id: false,
                    unique_id: self.query,
                }),
                event: None,
            };
        }
        self.query = BoundedBytes::EMPTY;
        self.grant(received, message.node_id)
    }

    fn grant(&mut self, unique_id: UniqueId, preferred: u8) -> AllocatorOutput {
        let known = self.table.node_of(&unique_id);
        let Some(node_id) = known.or_else(|| self.find_free(preferred)) else {
            return AllocatorOutput {
                answer: None,
                event: Some(AllocatorEvent::NoFreeId { unique_id }),
            };
        };
        self.table.assign(unique_id, node_id);
        self.note_node(node_id);
        AllocatorOutput {
            answer: BoundedBytes::new(&unique_id).ok().map(|echo| Allocation {
                node_id: node_id.get(),
                first_part_of_unique_id: false,
                unique_id: echo,
            }),
            event: Some(AllocatorEvent::Granted {
                unique_id,
                node_id,
                new: known.is_none(),
            }),
        }
    }

    fn is_taken(&self, candidate: u8) -> bool {
        let Ok(node) = NodeId::new(candidate) else {
            return true;
        };
        candidate > MAX_ALLOCATED_NODE_ID
            || node == self.config.own_node_id
            || self.table.unique_id_of(node).is_some()
            || self
                .seen
                .get(usize::from(candidate))
                .copied()
                .unwrap_or(true)
    }

    /// The spec's `findFreeNodeID`: up from the preferred ID (125 without
    /// one) to 125, then down from it to 1.
    fn find_free(&self, preferred: u8) -> Option<NodeId> {
        let start = if (1..=MAX_ALLOCATED_NODE_ID).contains(&preferred) {
            preferred
        } else {
            MAX_ALLOCATED_NODE_ID
        };
        (start..=MAX_ALLOCATED_NODE_ID)
            .chain((1..start).rev())
            .find(|&candidate| !self.is_taken(candidate))
            .and_then(|candidate| NodeId::new(candidate).ok())
    }
}
