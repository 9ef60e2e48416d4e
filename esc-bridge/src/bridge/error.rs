//! Why the bridge stops: the errors of [`super::CanEscBridge`].

use crate::dronecan::NodeId;

/// What stops the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// A message could not be serialised or segmented, or the tick's
    /// frames would exceed [`super::MAX_FRAMES_PER_TICK`].
    #[error("cannot encode {what}: {detail}")]
    Encode {
        /// What was being encoded, e.g. `RawCommand`.
        what: &'static str,
        /// The underlying error.
        detail: String,
    },
    /// An ESC's telemetry is older than `offline_after_ticks`: the plant has
    /// no rotor speed for that motor.
    #[error(
        "ESC of motor {motor} (ESC index {esc_index}) offline: no esc.Status for {silent_ticks} ticks (limit {limit_ticks})",
        motor = motor + 1
    )]
    EscOffline {
        /// The motor, 0-based (the message shows it 1-based).
        motor: usize,
        /// Its RawCommand slot.
        esc_index: u8,
        /// Ticks since its last esc.Status (since the start if none came).
        silent_ticks: u64,
        /// `offline_after_ticks`; [`super::FIRST_REPORT_TICKS`] at least for an ESC
        /// that never reported.
        limit_ticks: u64,
    },
    /// The controller reported a bus-off, unacknowledged frames or a
    /// transceiver fault: the ESCs cannot hear the bridge.
    #[error("CAN controller error: {report}{hint}")]
    Bus {
        /// The decoded error frame.
        report: crate::can_error::ErrorReport,
        /// What to do about bus-off recovery, from the interface's
        /// settings (empty when nothing to add).
        hint: String,
    },
    /// A frame came from our own node ID: another node has it.
    #[error(
        "another node on the bus uses node ID {node_id}, the bridge's: give the bridge another one (--node-id) or that node another ID"
    )]
    NodeIdConflict {
        /// The contested node ID.
        node_id: NodeId,
    },
    /// Nodes on the bus have no node ID and ask for one: ESCs out of the
    /// box, which ignore commands until they have one.
    #[error(
        "{count} allocation request(s) on the bus: a node without a node ID (unique ID starting {first}) waits for one and ignores commands; give the ESCs IDs with `rig can-scan IFACE` (it runs the allocator) or set their CAN_NODE"
    )]
    WaitingForNodeId {
        /// First 6 bytes of the first requester's unique ID.
        first: UniquePrefix,
        /// Requests seen.
        count: u64,
    },
}

/// The first 6 bytes of a unique ID (what an allocation request's first
/// stage carries), printed as hex.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UniquePrefix(pub [u8; 6]);

impl std::fmt::Display for UniquePrefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        crate::dronecan::node::HexBytes(&self.0).fmt(f)
    }
}
