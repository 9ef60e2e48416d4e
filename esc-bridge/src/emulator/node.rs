//! One emulated ESC as a DroneCAN node: its identity (a static node ID, or
//! none yet and the allocatee's rules until it gets one), its parameters
//! (AP_Periph's `CAN_NODE` and `ESC_NUMBER`, and a direction) and the
//! services it answers: GetNodeInfo, param.GetSet and param.ExecuteOpcode.
//! Like AP_Periph, a node without an ID answers and sends nothing but its
//! allocation requests, and its motor ignores commands.

use serde::{Deserialize, Serialize};

use crate::dronecan::node::Allocatee;
use crate::dronecan::{
    Allocation, BoundedBytes, CanFrame, EncodeError, ExecuteOpcodeRequest, ExecuteOpcodeResponse,
    GetNodeInfoRequest, GetNodeInfoResponse, GetSetRequest, GetSetResponse, HardwareVersion,
    NodeId, NodeStatus, NumericValue, ParamValue, Port, Priority, Receiver, ServicePayload,
    SoftwareVersion, TransferFrames, TransferId, Transmitter, UniqueId, encode_anonymous,
};

/// The name emulated ESCs give in GetNodeInfo.
pub const EMULATED_NODE_NAME: &[u8] = b"org.quadrig.esc-sim";

/// The unique ID of emulated ESC number `serial` (its node ID when static):
/// fixed, so a census and an allocation table see the same node every run.
pub fn emulated_unique_id(serial: u8) -> UniqueId {
    let mut id = *b"quadrig-esc-sim\0";
    if let Some(last) = id.last_mut() {
        *last = serial;
    }
    id
}

/// What an emulated ESC keeps across restarts (`esc-sim --state`), written
/// when it is told to save (param.ExecuteOpcode SAVE).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedParams {
    /// `ESC_NUMBER`: the RawCommand slot it follows and reports, 0..=19.
    pub esc_index: u8,
    /// `ESC_REVERSE`: 1 spins the motor the other way. esc.Status carries
    /// no direction, so only the parameter shows it.
    pub reversed: bool,
    /// `CAN_NODE`: a static node ID, or 0 to ask for one.
    pub node_id: u8,
}

/// The parameters in their index order (param.GetSet walks them by index).
const PARAM_NAMES: [&str; 3] = ["CAN_NODE", "ESC_NUMBER", "ESC_REVERSE"];

/// The services an emulated node answers.
fn service_ports() -> [(Port, u64); 3] {
    [
        (
            Port::Request(GetNodeInfoRequest::SERVICE_TYPE_ID),
            GetNodeInfoRequest::SIGNATURE,
        ),
        (
            Port::Request(GetSetRequest::SERVICE_TYPE_ID),
            GetSetRequest::SIGNATURE,
        ),
        (
            Port::Request(ExecuteOpcodeRequest::SERVICE_TYPE_ID),
            ExecuteOpcodeRequest::SIGNATURE,
        ),
    ]
}

/// The node's bus identity once it has a node ID.
#[derive(Clone, Debug)]
struct Online {
    node: NodeId,
    transmitter: Transmitter,
    services: Receiver,
}

impl Online {
    fn new(node: NodeId) -> Self {
        Self {
            node,
            transmitter: Transmitter::new(node),
            services: Receiver::for_node_fixed(node, &service_ports()),
        }
    }
}

/// One emulated ESC node.
#[derive(Clone, Debug)]
pub(super) struct EmulatedNode {
    unique_id: UniqueId,
    online: Option<Online>,
    allocatee: Option<Allocatee>,
    params: SavedParams,
    defaults: SavedParams,
    /// Set by an ExecuteOpcode SAVE or ERASE, cleared by the shell.
    save_requested: bool,
}

impl EmulatedNode {
    /// A node with `params`; without a static node ID (`params.node_id` 0)
    /// it starts asking for one at `now_us`.
    pub(super) fn new(unique_id: UniqueId, params: SavedParams, defaults: SavedParams) -> Self {
        let online = NodeId::new(params.node_id).ok().map(Online::new);
        let allocatee = online.is_none().then(|| Allocatee::new(unique_id, 0, 0));
        Self {
            unique_id,
            online,
            allocatee,
            params,
            defaults,
            save_requested: false,
        }
    }

    pub(super) fn unique_id(&self) -> &UniqueId {
        &self.unique_id
    }

    pub(super) fn node_id(&self) -> Option<NodeId> {
        self.online.as_ref().map(|online| online.node)
    }

    pub(super) fn esc_index(&self) -> u8 {
        self.params.esc_index
    }

    pub(super) fn params(&self) -> SavedParams {
        self.params
    }

    /// True once since the last ExecuteOpcode SAVE or ERASE.
    pub(super) fn take_save_request(&mut self) -> bool {
        std::mem::take(&mut self.save_requested)
    }

    pub(super) fn transmitter(&mut self) -> Option<&mut Transmitter> {
        self.online.as_mut().map(|online| &mut online.transmitter)
    }

    /// The allocation request due at `now_us`, as frames.
    pub(super) fn poll_allocation(
        &mut self,
        now_us: u64,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), EncodeError> {
        let Some(request) = self.allocatee.as_mut().and_then(|a| a.poll(now_us)) else {
            return Ok(());
        };
        let frames = encode_anonymous(&request, Priority::LOW, TransferId::ZERO)?;
        frames.iter().for_each(out);
        Ok(())
    }

    /// An Allocation seen on the bus.
    pub(super) fn on_allocation(
        &mut self,
        message: &Allocation,
        source: Option<NodeId>,
        now_us: u64,
    ) {
        let Some(allocatee) = self.allocatee.as_mut() else {
            return;
        };
        allocatee.handle(message, source, now_us);
        if let Some(node) = allocatee.granted() {
            self.online = Some(Online::new(node));
            self.allocatee = None;
        }
    }

    /// A service frame addressed to this node: the answer, once a whole
    /// request is in.
    pub(super) fn serve(
        &mut self,
        frame: &CanFrame,
        now_us: u64,
        status: NodeStatus,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), EncodeError> {
        let Some(online) = self.online.as_mut() else {
            return Ok(());
        };
        let Ok(Some(request)) = online.services.accept(frame, now_us) else {
            return Ok(());
        };
        let Some(source) = request.source() else {
            return Ok(());
        };
        let (tid, priority) = (request.transfer_id(), request.priority());
        let frames = match request.port() {
            Port::Request(GetNodeInfoRequest::SERVICE_TYPE_ID) => {
                let info = self.info(status)?;
                self.respond(source, tid, &info, priority)?
            }
            Port::Request(GetSetRequest::SERVICE_TYPE_ID) => {
                let Ok(get_set) = request.decode_service::<GetSetRequest>() else {
                    return Ok(());
                };
                let answer = self.get_set(&get_set)?;
                self.respond(source, tid, &answer, priority)?
            }
            Port::Request(ExecuteOpcodeRequest::SERVICE_TYPE_ID) => {
                let Ok(opcode) = request.decode_service::<ExecuteOpcodeRequest>() else {
                    return Ok(());
                };
                let answer = self.execute(&opcode);
                self.respond(source, tid, &answer, priority)?
            }
            _ => None,
        };
        frames.iter().flatten().for_each(out);
        Ok(())
    }

    /// The frames of a response from this node (none without a node ID).
    fn respond<S: ServicePayload>(
        &self,
        destination: NodeId,
        transfer_id: TransferId,
        response: &S,
        priority: Priority,
    ) -> Result<Option<TransferFrames>, EncodeError> {
        self.online
            .as_ref()
            .map(|online| {
                online
                    .transmitter
                    .respond(destination, transfer_id, response, priority)
            })
            .transpose()
    }

    fn info(&self, status: NodeStatus) -> Result<GetNodeInfoResponse, EncodeError> {
        Ok(GetNodeInfoResponse {
            status,
            software_version: SoftwareVersion::default(),
            hardware_version: HardwareVersion {
                major: 0,
                minor: 0,
                unique_id: self.unique_id,
                certificate_of_authenticity: BoundedBytes::EMPTY,
            },
            name: BoundedBytes::new(EMULATED_NODE_NAME)?,
        })
    }

    fn value_of(&self, index: usize) -> i64 {
        match index {
            0 => i64::from(self.params.node_id),
            1 => i64::from(self.params.esc_index),
            _ => i64::from(self.params.reversed),
        }
    }

    fn default_of(&self, index: usize) -> i64 {
        match index {
            0 => i64::from(self.defaults.node_id),
            1 => i64::from(self.defaults.esc_index),
            _ => i64::from(self.defaults.reversed),
        }
    }

    /// Sets parameter `index` when `value` is an integer in its range;
    /// anything else leaves it as it is (the answer shows the value kept).
    fn set(&mut self, index: usize, value: &ParamValue) {
        let ParamValue::Integer(value) = *value else {
            return;
        };
        match index {
            0 if (0..=127).contains(&value) => self.params.node_id = value as u8,
            1 if (0..=19).contains(&value) => self.params.esc_index = value as u8,
            2 if (0..=1).contains(&value) => self.params.reversed = value == 1,
            _ => {}
        }
    }

    fn get_set(&mut self, request: &GetSetRequest) -> Result<GetSetResponse, EncodeError> {
        let index = if request.name.is_empty() {
            Some(usize::from(request.index))
        } else {
            PARAM_NAMES
                .iter()
                .position(|name| name.as_bytes() == request.name.as_slice())
        };
        let Some((index, name)) = index.and_then(|i| PARAM_NAMES.get(i).map(|n| (i, *n))) else {
            // No such parameter: the empty answer.
            return Ok(GetSetResponse {
                value: ParamValue::Empty,
                default_value: ParamValue::Empty,
                max_value: NumericValue::Empty,
                min_value: NumericValue::Empty,
                name: BoundedBytes::EMPTY,
            });
        };
        if request.value != ParamValue::Empty {
            self.set(index, &request.value);
        }
        let max = [127, 19, 1][index];
        Ok(GetSetResponse {
            value: ParamValue::Integer(self.value_of(index)),
            default_value: ParamValue::Integer(self.default_of(index)),
            max_value: NumericValue::Integer(max),
            min_value: NumericValue::Integer(0),
            name: BoundedBytes::new(name.as_bytes())?,
        })
    }

    fn execute(&mut self, request: &ExecuteOpcodeRequest) -> ExecuteOpcodeResponse {
        let ok = match request.opcode {
            ExecuteOpcodeRequest::OPCODE_SAVE => true,
            ExecuteOpcodeRequest::OPCODE_ERASE => {
                self.params = self.defaults;
                true
            }
            _ => false,
        };
        self.save_requested |= ok;
        ExecuteOpcodeResponse { argument: 0, ok }
    }
}
