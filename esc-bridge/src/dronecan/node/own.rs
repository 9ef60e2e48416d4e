//! Our own node on the bus: its NodeStatus, its answer to GetNodeInfo, and
//! the node-ID conflict check (a NodeStatus carrying our node ID as its
//! source was sent by someone else: SocketCAN does not hand a socket its
//! own frames).

use crate::dronecan::protocol::{
    BoundedBytes, GetNodeInfoResponse, HardwareVersion, SoftwareVersion, UniqueId,
};
use crate::dronecan::{Message, NodeHealth, NodeId, NodeMode, NodeStatus, ReceivedTransfer};

/// Who our node is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OwnNode {
    /// Our node ID.
    pub node_id: NodeId,
    /// Our unique ID (derived from the machine, see the shell).
    pub unique_id: UniqueId,
    /// Our name, e.g. `org.quadrig.can-scan`.
    pub name: BoundedBytes<80>,
    /// Our version.
    pub software_version: SoftwareVersion,
}

/// Another node sends with our node ID.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "another node on the bus uses node ID {node_id}, ours: give this tool another node ID, or the other node another one"
)]
pub struct NodeIdConflict {
    /// The contested node ID.
    pub node_id: NodeId,
}

impl OwnNode {
    /// Our NodeStatus after `uptime_s` seconds: healthy and operational.
    pub fn status(&self, uptime_s: u32) -> NodeStatus {
        NodeStatus {
            uptime_s,
            health: NodeHealth::Ok,
            mode: NodeMode::Operational,
            sub_mode: 0,
            vendor_specific_status_code: 0,
        }
    }

    /// Our answer to GetNodeInfo.
    pub fn info(&self, uptime_s: u32) -> GetNodeInfoResponse {
        GetNodeInfoResponse {
            status: self.status(uptime_s),
            software_version: self.software_version,
            hardware_version: HardwareVersion {
                major: 0,
                minor: 0,
                unique_id: self.unique_id,
                certificate_of_authenticity: BoundedBytes::EMPTY,
            },
            name: self.name,
        }
    }

    /// Refuses a NodeStatus whose source is our node ID: every node sends
    /// one at least once a second, so a node on our ID is seen within a
    /// second, while a lone frame with our ID as its source (1 in 128 random
    /// 29-bit identifiers on a noisy bus) is not taken for a node.
    pub fn check(&self, transfer: &ReceivedTransfer) -> Result<(), NodeIdConflict> {
        if transfer.source() == Some(self.node_id)
            && transfer.data_type_id() == Some(NodeStatus::DATA_TYPE_ID)
        {
            Err(NodeIdConflict {
                node_id: self.node_id,
            })
        } else {
            Ok(())
        }
    }
}
