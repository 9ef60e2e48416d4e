//! A census of the bus (`rig can-scan`), sans-IO: transfers and time in,
//! GetNodeInfo requests out, a report at the end.
//!
//! Every node with an ID publishes NodeStatus at least once a second, so a
//! few seconds of listening finds them all. Each node found is asked
//! GetNodeInfo (name, unique ID, versions), up to [`INFO_ATTEMPTS`] times.
//! ESC telemetry is counted per (node, ESC index) for its rate. Nodes that
//! send RawCommand or answer allocation requests are noted: a flight
//! controller left on the bench does both, and its commands would fight
//! ours. Anonymous allocation requests are nodes still waiting for an ID.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::dronecan::protocol::{Allocation, GetNodeInfoResponse};
use crate::dronecan::{
    EscStatus, GetNodeInfoRequest, Message, NodeHealth, NodeId, NodeMode, NodeStatus, Port,
    RawCommand, ReceivedTransfer, RpmCommand, ServicePayload, TransferId,
};

use super::table::{HexBytes, HexId};

/// How often a node is asked GetNodeInfo before it is reported without.
pub const INFO_ATTEMPTS: u8 = 3;
/// How long a GetNodeInfo answer is waited for, µs.
pub const INFO_TIMEOUT_US: u64 = 500_000;

/// Telemetry of one ESC index from one node.
#[derive(Clone, Debug, Default)]
struct EscTrack {
    count: u64,
    first_us: u64,
    last_us: u64,
    last_rpm: i32,
}

#[derive(Clone, Debug)]
struct NodeTrack {
    status: NodeStatus,
    info: Option<GetNodeInfoResponse>,
    attempts: u8,
    pending: Option<(TransferId, u64)>,
    escs: BTreeMap<u8, EscTrack>,
    raw_commands: u64,
}

impl NodeTrack {
    /// The status of a node heard only through other transfers.
    const UNHEARD: NodeStatus = NodeStatus {
        uptime_s: 0,
        health: NodeHealth::Ok,
        mode: NodeMode::Offline,
        sub_mode: 0,
        vendor_specific_status_code: 0,
    };

    fn new(status: NodeStatus) -> Self {
        Self {
            status,
            info: None,
            attempts: 0,
            pending: None,
            escs: BTreeMap::new(),
            raw_commands: 0,
        }
    }
}

/// The census so far.
#[derive(Clone, Debug, Default)]
pub struct Census {
    nodes: BTreeMap<u8, NodeTrack>,
    allocators: BTreeMap<u8, u64>,
    waiting: BTreeMap<[u8; 6], u64>,
}

/// One ESC index a node reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EscReport {
    /// The ESC index (`esc.Status.esc_index`).
    pub esc_index: u8,
    /// esc.Status transfers seen.
    pub count: u64,
    /// Their rate, Hz (none from fewer than two).
    pub rate_hz: Option<f64>,
    /// The last rpm reported.
    pub rpm: i32,
}

/// What the census knows of one node.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeReport {
    /// Node ID.
    pub node_id: u8,
    /// Name from GetNodeInfo (none when it never answered).
    pub name: Option<String>,
    /// Unique ID from GetNodeInfo, 32 hex digits.
    pub unique_id: Option<String>,
    /// Software version `major.minor`, and the VCS commit when given.
    pub software_version: Option<String>,
    /// NodeStatus health: ok, warning, error, critical.
    pub health: &'static str,
    /// NodeStatus mode: operational, initialization, maintenance,
    /// software-update, offline, reserved.
    pub mode: &'static str,
    /// Uptime it reports, s.
    pub uptime_s: u32,
    /// ESC indices it reports.
    pub escs: Vec<EscReport>,
    /// RawCommand and RPMCommand transfers it sent.
    pub raw_commands: u64,
}

/// The census's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CensusReport {
    /// Every node heard, by node ID.
    pub nodes: Vec<NodeReport>,
    /// Node IDs that sent RawCommand or RPMCommand (their commands reach
    /// the ESCs).
    pub raw_command_senders: Vec<u8>,
    /// Node IDs that answered allocation requests (other allocators).
    pub allocators: Vec<u8>,
    /// First 6 bytes of the unique IDs of nodes asking for an ID, hex.
    pub waiting_for_id: Vec<String>,
}

fn health_name(health: NodeHealth) -> &'static str {
    match health {
        NodeHealth::Ok => "ok",
        NodeHealth::Warning => "warning",
        NodeHealth::Error => "error",
        NodeHealth::Critical => "critical",
    }
}

fn mode_name(mode: NodeMode) -> &'static str {
    match mode {
        NodeMode::Operational => "operational",
        NodeMode::Initialization => "initialization",
        NodeMode::Maintenance => "maintenance",
        NodeMode::SoftwareUpdate => "software-update",
        NodeMode::Offline => "offline",
        NodeMode::Reserved(_) => "reserved",
    }
}

impl Census {
    /// An empty census.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes in a transfer received at `now_us`.
    pub fn accept(&mut self, transfer: &ReceivedTransfer, now_us: u64) {
        let source = transfer.source().map(NodeId::get);
        match (transfer.port(), source) {
            (Port::Message(NodeStatus::DATA_TYPE_ID), Some(node)) => {
                if let Ok(status) = transfer.decode::<NodeStatus>() {
                    let track = self
                        .nodes
                        .entry(node)
                        .or_insert_with(|| NodeTrack::new(status));
                    track.status = status;
                }
            }
            (Port::Message(EscStatus::DATA_TYPE_ID), Some(node)) => {
                if let (Ok(status), Some(track)) =
                    (transfer.decode::<EscStatus>(), self.nodes.get_mut(&node))
                {
                    let esc = track.escs.entry(status.esc_index).or_default();
                    if esc.count == 0 {
                        esc.first_us = now_us;
                    }
                    esc.count += 1;
                    esc.last_us = now_us;
                    esc.last_rpm = status.rpm;
                }
            }
            (Port::Message(RawCommand::DATA_TYPE_ID | RpmCommand::DATA_TYPE_ID), Some(node)) => {
                // A sender is worth reporting even before its NodeStatus;
                // RPMCommand reaches speed-controlled ESCs as surely.
                let track = self
                    .nodes
                    .entry(node)
                    .or_insert_with(|| NodeTrack::new(NodeTrack::UNHEARD));
                track.raw_commands += 1;
            }
            (Port::Message(Allocation::DATA_TYPE_ID), Some(node)) => {
                *self.allocators.entry(node).or_insert(0) += 1;
            }
            (Port::Message(Allocation::DATA_TYPE_ID), None) => {
                if let Ok(request) = transfer.decode::<Allocation>()
                    && request.first_part_of_unique_id
                {
                    let mut prefix = [0u8; 6];
                    for (slot, byte) in prefix.iter_mut().zip(request.unique_id.as_slice()) {
                        *slot = *byte;
                    }
                    *self.waiting.entry(prefix).or_insert(0) += 1;
                }
            }
            (Port::Response(GetNodeInfoRequest::SERVICE_TYPE_ID), Some(node)) => {
                if let (Ok(info), Some(track)) = (
                    transfer.decode_service::<GetNodeInfoResponse>(),
                    self.nodes.get_mut(&node),
                ) && track
                    .pending
                    .is_some_and(|(tid, _)| tid == transfer.transfer_id())
                {
                    track.info = Some(info);
                    track.pending = None;
                }
            }
            _ => {}
        }
    }

    /// A node got its ID (from our allocator): it no longer waits. Nodes
    /// are told apart by the first 6 bytes of their unique ID here, all an
    /// allocation request's first stage carries.
    pub fn allocated(&mut self, unique_id: &[u8; 16]) {
        let mut prefix = [0u8; 6];
        prefix.copy_from_slice(&unique_id[..6]);
        self.waiting.remove(&prefix);
    }

    /// The nodes to ask GetNodeInfo now; the shell reports each request it
    /// sent with [`Self::sent`].
    pub fn due_requests(&mut self, now_us: u64) -> Vec<NodeId> {
        let mut due = Vec::new();
        for (&node, track) in &mut self.nodes {
            if track.info.is_some() || track.attempts >= INFO_ATTEMPTS {
                continue;
            }
            let waiting = track
                .pending
                .is_some_and(|(_, sent_us)| now_us.saturating_sub(sent_us) < INFO_TIMEOUT_US);
            if !waiting && let Ok(id) = NodeId::new(node) {
                track.pending = None;
                due.push(id);
            }
        }
        due
    }

    /// Records that GetNodeInfo went to `node` with `transfer_id`.
    pub fn sent(&mut self, node: NodeId, transfer_id: TransferId, now_us: u64) {
        if let Some(track) = self.nodes.get_mut(&node.get()) {
            track.attempts += 1;
            track.pending = Some((transfer_id, now_us));
        }
    }

    /// True when every node found has answered GetNodeInfo or used up its
    /// attempts.
    pub fn settled(&self) -> bool {
        self.nodes.values().all(|track| {
            track.info.is_some() || (track.attempts >= INFO_ATTEMPTS && track.pending.is_none())
        })
    }

    /// What the census found.
    pub fn report(&self) -> CensusReport {
        let nodes = self
            .nodes
            .iter()
            .map(|(&node_id, track)| {
                let info = track.info.as_ref();
                NodeReport {
                    node_id,
                    name: info.map(|info| info.name.to_text()),
                    unique_id: info.map(|info| HexId(info.hardware_version.unique_id).to_string()),
                    software_version: info.map(|info| {
                        let version = &info.software_version;
                        let mut text = format!("{}.{}", version.major, version.minor);
                        if version.optional_field_flags & 1 != 0 {
                            text.push_str(&format!(" ({:08x})", version.vcs_commit));
                        }
                        text
                    }),
                    health: health_name(track.status.health),
                    mode: mode_name(track.status.mode),
                    uptime_s: track.status.uptime_s,
                    escs: track
                        .escs
                        .iter()
                        .map(|(&esc_index, esc)| EscReport {
                            esc_index,
                            count: esc.count,
                            rate_hz: (esc.count > 1 && esc.last_us > esc.first_us).then(|| {
                                (esc.count - 1) as f64 * 1e6 / (esc.last_us - esc.first_us) as f64
                            }),
                            rpm: esc.last_rpm,
                        })
                        .collect(),
                    raw_commands: track.raw_commands,
                }
            })
            .collect();
        CensusReport {
            nodes,
            raw_command_senders: self
                .nodes
                .iter()
                .filter(|(_, track)| track.raw_commands > 0)
                .map(|(&node, _)| node)
                .collect(),
            allocators: self.allocators.keys().copied().collect(),
            waiting_for_id: self
                .waiting
                .keys()
                .map(|prefix| HexBytes(prefix).to_string())
                .collect(),
        }
    }
}
