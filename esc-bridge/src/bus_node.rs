//! Our node on a CAN bus, for the bench tools (`rig can-scan`, and the
//! tools and the bridge after it): the shell around the sans-IO node
//! services. It publishes our NodeStatus once a second, answers
//! GetNodeInfo, runs the allocation server when asked to (saving its table
//! on every new grant), refuses to share its node ID, and hands every
//! other transfer to the caller.
//!
//! It works on any [`CanBus`] and a clock passed in, so the tests drive it
//! through the in-process loopback with a simulated clock.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::can_error::{ErrorFrame, ErrorReport};
use crate::dronecan::node::{
    AllocationTable, Allocator, AllocatorConfig, AllocatorEvent, NodeIdConflict, OwnNode,
    TableError,
};
use crate::dronecan::{
    Allocation, ArmingStatus, BoundedBytes, EncodeError, EscStatus, ExecuteOpcodeResponse,
    GetNodeInfoRequest, GetNodeInfoResponse, GetSetResponse, Message, NodeId, NodeStatus, Port,
    Priority, RawCommand, ReceivedTransfer, Receiver, RpmCommand, SafetyState, ServicePayload,
    SoftwareVersion, TransferId, Transmitter, UniqueId,
};
use crate::link::{CanBus, ForeignFrame, LinkError, Received};
use crate::state_file::{read_if_present, write_whole};

/// Priority of our NodeStatus (libcanard's lowest-but-one, as AP_Periph).
const NODE_STATUS_PRIORITY: Priority = Priority::LOW;
/// Priority of service requests and Allocation answers.
const SERVICE_PRIORITY: Priority = Priority::MEDIUM;

/// The allocation server's part: its table and where it is kept.
#[derive(Clone, Debug)]
pub struct AllocatorSetup {
    /// The table as read at start.
    pub table: AllocationTable,
    /// Written whole after every new grant.
    pub path: PathBuf,
    /// Listening time before the first answer, µs.
    pub discovery_us: u64,
}

/// Why the node stopped.
#[derive(Debug, thiserror::Error)]
pub enum BusNodeError {
    /// The bus failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Another node has our node ID.
    #[error(transparent)]
    Conflict(#[from] NodeIdConflict),
    /// A message could not be encoded (a value out of its field's range).
    #[error("cannot encode a transfer: {0}")]
    Encode(#[from] EncodeError),
    /// The allocation table could not be saved.
    #[error("cannot save the allocation table {path}: {source}")]
    SaveTable {
        /// The table file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Why an allocation table file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LoadTableError {
    /// The file exists but cannot be read.
    #[error("cannot read the allocation table {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a table.
    #[error("{path}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong, with its line.
        #[source]
        source: TableError,
    },
}

/// Reads a table file; a missing file is an empty table (the first run).
pub fn load_table(path: &Path) -> Result<AllocationTable, LoadTableError> {
    let text = read_if_present(path).map_err(|source| LoadTableError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    match text {
        Some(text) => AllocationTable::parse(&text).map_err(|source| LoadTableError::Parse {
            path: path.to_path_buf(),
            source,
        }),
        None => Ok(AllocationTable::default()),
    }
}

/// Writes a table file whole ([`write_whole`]).
pub fn save_table(path: &Path, table: &AllocationTable) -> std::io::Result<()> {
    write_whole(path, &table.to_text())
}

/// Our node on the bus for a tool (`rig can-scan`, `rig can-param`, the
/// bridge): named `org.quadrig.<tool>`, with a unique ID stable on this
/// machine ([`machine_unique_id`]) and the rig's version.
pub fn quadrig_node(node_id: NodeId, tool: &str) -> Result<OwnNode, EncodeError> {
    let mut parts = env!("CARGO_PKG_VERSION").split('.');
    let mut next = || parts.next().and_then(|p| p.parse().ok()).unwrap_or(0);
    Ok(OwnNode {
        node_id,
        unique_id: machine_unique_id(&format!("rig {tool}")),
        name: BoundedBytes::new(format!("org.quadrig.{tool}").as_bytes())?,
        software_version: SoftwareVersion {
            major: next(),
            minor: next(),
            ..SoftwareVersion::default()
        },
    })
}

/// The default allocation table of an interface: in the user's state
/// folder (`$XDG_STATE_HOME`, else `~/.local/state`), so every tool and
/// the bridge hand out the same IDs.
pub fn default_allocation_table(interface: &str) -> PathBuf {
    let state = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".local/state")))
        .unwrap_or_else(|| PathBuf::from("."));
    state
        .join("quadrig")
        .join(format!("allocation-{interface}.txt"))
}

/// A 16-byte unique ID for one of our nodes on this machine: a hash of the
/// machine's ID (`/etc/machine-id`, else the host name) and `role`, so each
/// tool keeps its unique ID across runs and two machines differ.
pub fn machine_unique_id(role: &str) -> UniqueId {
    let machine = std::fs::read_to_string("/etc/machine-id")
        .or_else(|_| std::fs::read_to_string("/proc/sys/kernel/hostname"))
        .unwrap_or_default();
    let mut state = 0x7175_6164_7269_6700u64; // "quadrig"
    let mut mix = |bytes: &[u8]| {
        for &byte in bytes {
            state = rig_msgs::noise::splitmix64(state ^ u64::from(byte));
        }
    };
    mix(machine.trim().as_bytes());
    mix(role.as_bytes());
    let mut id = [0u8; 16];
    let (low, high) = id.split_at_mut(8);
    low.copy_from_slice(&state.to_le_bytes());
    high.copy_from_slice(&rig_msgs::noise::splitmix64(state).to_le_bytes());
    id
}

/// Why a service call got no answer.
#[derive(Debug, thiserror::Error)]
pub enum CallError {
    /// The bus or our node failed.
    #[error(transparent)]
    Node(#[from] BusNodeError),
    /// No answer in time, after every attempt.
    #[error("node {node} did not answer {service} ({attempts} attempts, {timeout_ms} ms each)")]
    NoAnswer {
        /// The node asked.
        node: NodeId,
        /// The service, e.g. `param.GetSet`.
        service: &'static str,
        /// Requests sent.
        attempts: u8,
        /// Wait for each, ms.
        timeout_ms: u64,
    },
    /// An answer that does not decode.
    #[error("node {node} answered {service} with a malformed response: {source}")]
    Malformed {
        /// The node asked.
        node: NodeId,
        /// The service.
        service: &'static str,
        /// Why it does not decode.
        #[source]
        source: crate::dronecan::DecodeError,
    },
}

/// What happened on the bus that the caller should tell the user.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BusEvent {
    /// The allocator's news (grants, standing down, a full table).
    Allocator(AllocatorEvent),
}

/// Our node on a bus.
pub struct BusNode<B: CanBus, C: FnMut() -> u64> {
    bus: B,
    clock: C,
    own: OwnNode,
    started_us: u64,
    next_status_us: u64,
    receiver: Receiver,
    transmitter: Transmitter,
    allocator: Option<(Allocator, PathBuf)>,
    events: Vec<BusEvent>,
    bus_errors: Vec<(String, u64)>,
}

/// The ports every bench tool listens to.
fn listened_ports() -> [(Port, u64); 11] {
    [
        (
            Port::Message(NodeStatus::DATA_TYPE_ID),
            NodeStatus::SIGNATURE,
        ),
        (Port::Message(EscStatus::DATA_TYPE_ID), EscStatus::SIGNATURE),
        (
            Port::Message(RawCommand::DATA_TYPE_ID),
            RawCommand::SIGNATURE,
        ),
        (
            Port::Message(RpmCommand::DATA_TYPE_ID),
            RpmCommand::SIGNATURE,
        ),
        (
            Port::Message(Allocation::DATA_TYPE_ID),
            Allocation::SIGNATURE,
        ),
        (
            Port::Message(ArmingStatus::DATA_TYPE_ID),
            ArmingStatus::SIGNATURE,
        ),
        (
            Port::Message(SafetyState::DATA_TYPE_ID),
            SafetyState::SIGNATURE,
        ),
        (
            Port::Request(GetNodeInfoRequest::SERVICE_TYPE_ID),
            GetNodeInfoRequest::SIGNATURE,
        ),
        (
            Port::Response(GetNodeInfoResponse::SERVICE_TYPE_ID),
            GetNodeInfoResponse::SIGNATURE,
        ),
        (
            Port::Response(GetSetResponse::SERVICE_TYPE_ID),
            GetSetResponse::SIGNATURE,
        ),
        (
            Port::Response(ExecuteOpcodeResponse::SERVICE_TYPE_ID),
            ExecuteOpcodeResponse::SIGNATURE,
        ),
    ]
}

impl<B: CanBus, C: FnMut() -> u64> BusNode<B, C> {
    /// Our node `own` on `bus`, with the allocation server when `allocator`
    /// is given; `clock` is a monotonic time in µs.
    pub fn new(bus: B, mut clock: C, own: OwnNode, allocator: Option<AllocatorSetup>) -> Self {
        let now_us = clock();
        let receiver = Receiver::for_node_fixed(own.node_id, &listened_ports());
        let allocator = allocator.map(|setup| {
            let config = AllocatorConfig {
                own_node_id: own.node_id,
                discovery_us: setup.discovery_us,
            };
            (Allocator::new(config, setup.table, now_us), setup.path)
        });
        Self {
            bus,
            clock,
            transmitter: Transmitter::new(own.node_id),
            own,
            started_us: now_us,
            next_status_us: now_us,
            receiver,
            allocator,
            events: Vec::new(),
            bus_errors: Vec::new(),
        }
    }

    /// Now on the node's clock, µs.
    pub fn now_us(&mut self) -> u64 {
        (self.clock)()
    }

    /// Our node ID.
    pub fn node_id(&self) -> NodeId {
        self.own.node_id
    }

    /// The bus's name.
    pub fn interface(&self) -> &str {
        self.bus.interface()
    }

    /// The allocator's table, when it runs.
    pub fn allocation_table(&self) -> Option<&AllocationTable> {
        self.allocator
            .as_ref()
            .map(|(allocator, _)| allocator.table())
    }

    /// Each controller error condition the bus reported (error frames,
    /// decoded), with how many frames reported it.
    pub fn bus_errors(&self) -> &[(String, u64)] {
        &self.bus_errors
    }

    fn note_bus_error(&mut self, error: &ErrorFrame) {
        // The counters change with every frame: group without them.
        let report = ErrorReport {
            counters: None,
            ..error.decode()
        }
        .to_string();
        if let Some((_, count)) = self.bus_errors.iter_mut().find(|(text, _)| *text == report) {
            *count += 1;
        } else if self.bus_errors.len() < 32 {
            self.bus_errors.push((report, 1));
        }
    }

    /// What happened since the last call.
    pub fn take_events(&mut self) -> Vec<BusEvent> {
        std::mem::take(&mut self.events)
    }

    fn send_all(&mut self, frames: &[crate::dronecan::CanFrame]) -> Result<(), BusNodeError> {
        for frame in frames {
            self.bus.send(frame)?;
        }
        Ok(())
    }

    /// Broadcasts `message` from our node.
    pub fn broadcast<M: Message>(
        &mut self,
        message: &M,
        priority: Priority,
    ) -> Result<(), BusNodeError> {
        let frames = self.transmitter.broadcast(message, priority)?;
        self.send_all(frames.as_slice())
    }

    /// Sends `request` to `destination`; returns its transfer ID, which
    /// the response carries.
    pub fn request<S: ServicePayload>(
        &mut self,
        destination: NodeId,
        request: &S,
    ) -> Result<TransferId, BusNodeError> {
        let (transfer_id, frames) =
            self.transmitter
                .request(destination, request, SERVICE_PRIORITY)?;
        self.send_all(frames.as_slice())?;
        Ok(transfer_id)
    }

    /// Asks `node` and waits for its answer: up to `attempts` requests,
    /// `timeout_us` each. Other transfers meanwhile are served (our
    /// services) and dropped.
    pub fn call<Q: ServicePayload, R: ServicePayload>(
        &mut self,
        node: NodeId,
        request: &Q,
        service: &'static str,
        attempts: u8,
        timeout_us: u64,
    ) -> Result<R, CallError> {
        for _ in 0..attempts {
            let transfer_id = self.request(node, request)?;
            let until_us = self.now_us() + timeout_us;
            while let Some((transfer, _)) = self.next_transfer(until_us)? {
                if transfer.port() == Port::Response(R::SERVICE_TYPE_ID)
                    && transfer.source() == Some(node)
                    && transfer.transfer_id() == transfer_id
                {
                    return transfer
                        .decode_service::<R>()
                        .map_err(|source| CallError::Malformed {
                            node,
                            service,
                            source,
                        });
                }
            }
        }
        Err(CallError::NoAnswer {
            node,
            service,
            attempts,
            timeout_ms: timeout_us / 1000,
        })
    }

    fn publish_status_when_due(&mut self, now_us: u64) -> Result<(), BusNodeError> {
        if now_us < self.next_status_us {
            return Ok(());
        }
        self.next_status_us = now_us + 1_000_000;
        let uptime_s = ((now_us - self.started_us) / 1_000_000) as u32;
        let status = self.own.status(uptime_s);
        self.broadcast(&status, NODE_STATUS_PRIORITY)
    }

    /// Our services' share of a transfer: GetNodeInfo answered, the
    /// allocator fed.
    fn serve(&mut self, transfer: &ReceivedTransfer, now_us: u64) -> Result<(), BusNodeError> {
        if transfer.port() == Port::Request(GetNodeInfoRequest::SERVICE_TYPE_ID)
            && let Some(source) = transfer.source()
        {
            let uptime_s = ((now_us - self.started_us) / 1_000_000) as u32;
            let info = self.own.info(uptime_s);
            let frames = self.transmitter.respond(
                source,
                transfer.transfer_id(),
                &info,
                transfer.priority(),
            )?;
            self.send_all(frames.as_slice())?;
        }
        let Some((allocator, path)) = &mut self.allocator else {
            return Ok(());
        };
        let output = allocator.handle(transfer, now_us);
        if let Some(event) = output.event {
            if let AllocatorEvent::Granted { new: true, .. } = event {
                save_table(path, allocator.table()).map_err(|source| BusNodeError::SaveTable {
                    path: path.clone(),
                    source,
                })?;
            }
            self.events.push(BusEvent::Allocator(event));
        }
        if let Some(answer) = output.answer {
            self.broadcast(&answer, SERVICE_PRIORITY)?;
        }
        Ok(())
    }

    /// Runs the node until a transfer arrives or `until_us`: our
    /// NodeStatus goes out on time, our services are served, and the
    /// transfer (served or not) is returned with its reception time.
    pub fn next_transfer(
        &mut self,
        until_us: u64,
    ) -> Result<Option<(ReceivedTransfer, u64)>, BusNodeError> {
        loop {
            let now_us = self.now_us();
            self.publish_status_when_due(now_us)?;
            if now_us >= until_us {
                return Ok(None);
            }
            let wait_us = until_us.min(self.next_status_us).saturating_sub(now_us);
            let frame = match self
                .bus
                .receive(Duration::from_micros(wait_us.min(20_000)))?
            {
                Some(Received::Frame(frame)) => frame,
                Some(Received::Foreign(ForeignFrame::Error(error))) => {
                    self.note_bus_error(&error);
                    continue;
                }
                _ => continue,
            };
            let now_us = self.now_us();
            if let Ok(Some(transfer)) = self.receiver.accept(&frame, now_us) {
                self.own.check(&transfer)?;
                self.serve(&transfer, now_us)?;
                return Ok(Some((transfer, now_us)));
            }
        }
    }
}
