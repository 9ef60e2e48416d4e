//! What the [`super::Receiver`] hands out, a [`ReceivedTransfer`], and
//! why it refuses a frame or a configuration.

use super::DecodeError;
use super::ids::{CanId, NodeId, Port, Priority, TransferId};
use super::messages::{Message, ServicePayload};
use super::transport::MAX_TRANSFER_PAYLOAD_BYTES;

/// Why a received frame was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RxError {
    /// A frame with zero data bytes.
    #[error("frame has no data, so no tail byte")]
    EmptyFrame,
    /// The frame's ID does not decode ([`CanId::from_raw`]).
    #[error("invalid CAN ID: {0}")]
    InvalidCanId(DecodeError),
    /// A message of a data type (the DTID carried; its low two bits for an
    /// anonymous frame) not in the receiver's list.
    #[error("data type {0} is not one this receiver was configured with")]
    UnexpectedDataType(u16),
    /// A service request or response addressed to this node of a service
    /// not in the receiver's list.
    #[error("{0} is not one this receiver was configured with")]
    UnexpectedService(Port),
    /// A service transfer addressed to another node (every service frame,
    /// for a receiver without a node ID of its own).
    #[error("service transfer addressed to node {destination}, not to this node")]
    NotAddressedToUs {
        /// The node it is for.
        destination: NodeId,
    },
    /// An anonymous frame that is not a whole transfer (anonymous transfers
    /// are single-frame).
    #[error("anonymous frame that is not a single-frame transfer")]
    AnonymousMultiFrame,
    /// A start frame from a new (source, data type) while every slot is
    /// owned and none has been silent past the transfer-ID timeout.
    #[error("all {capacity} reassembly slots are in use")]
    SlotTableFull {
        /// Reassembly slots of a receiver ([`super::RX_SLOT_COUNT`]).
        capacity: usize,
    },
    /// A continuation frame with no transfer in progress for its (source,
    /// data type): its start frame was lost, or reception began mid-transfer.
    #[error("continuation frame without a transfer in progress")]
    MissingStartOfTransfer,
    /// A frame of a multi-frame transfer with the wrong toggle bit (a
    /// duplicate or a lost frame); dropped, the transfer continues.
    #[error("toggle bit is {}, expected {}", u8::from(!expected), u8::from(*expected))]
    ToggleMismatch {
        /// The toggle the next frame must carry.
        expected: bool,
    },
    /// A frame of a multi-frame transfer carrying another transfer ID than
    /// the expected one, e.g. a repeated start frame of the previous
    /// transfer; dropped.
    #[error("transfer ID {received}, expected {expected}")]
    TransferIdMismatch {
        /// The ID the slot expects.
        expected: TransferId,
        /// The ID in the frame's tail byte.
        received: TransferId,
    },
    /// The first frame of a multi-frame transfer is too short to hold the
    /// 2-byte CRC, a payload byte and the tail.
    #[error("first frame of a multi-frame transfer has {len} bytes, needs at least 4")]
    ShortStartFrame {
        /// Data bytes of the frame, tail included.
        len: usize,
    },
    /// The reassembled payload outgrew the buffer; the transfer is dropped.
    #[error("transfer payload exceeds the {capacity}-byte reassembly buffer")]
    PayloadTooLong {
        /// Largest payload a receiver reassembles, bytes
        /// ([`MAX_TRANSFER_PAYLOAD_BYTES`]).
        capacity: usize,
    },
    /// The CRC of a complete multi-frame transfer does not match the one it
    /// carries (corrupt or missing frames, or a different signature).
    #[error("transfer CRC {expected:#06x} carried, {computed:#06x} computed")]
    CrcMismatch {
        /// The CRC the start frame carried.
        expected: u16,
        /// The CRC of the signature and the reassembled payload.
        computed: u16,
    },
}

/// Why a [`super::Receiver`] could not be configured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReceiverConfigError {
    /// More data types than [`super::MAX_RECEIVED_DATA_TYPES`].
    #[error("{given} data types given, a receiver holds at most {capacity}")]
    TooManyDataTypes {
        /// Data types given.
        given: usize,
        /// Data types a receiver holds.
        capacity: usize,
    },
    /// The same port (message type, or service and direction) appears
    /// twice in the list.
    #[error("{port} is listed twice")]
    DuplicatePort {
        /// The repeated port.
        port: Port,
    },
}

/// A completely received (CRC-checked when multi-frame) transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReceivedTransfer {
    can_id: CanId,
    transfer_id: TransferId,
    /// Bytes past `payload_len` are zero.
    payload: [u8; MAX_TRANSFER_PAYLOAD_BYTES],
    payload_len: usize,
}

impl ReceivedTransfer {
    pub(super) fn new(can_id: CanId, transfer_id: TransferId, payload: &[u8]) -> Self {
        let mut stored = [0u8; MAX_TRANSFER_PAYLOAD_BYTES];
        for (destination, &byte) in stored.iter_mut().zip(payload) {
            *destination = byte;
        }
        Self {
            can_id,
            transfer_id,
            payload: stored,
            payload_len: payload.len().min(MAX_TRANSFER_PAYLOAD_BYTES),
        }
    }

    /// The CAN ID of the transfer's frames.
    pub fn can_id(&self) -> CanId {
        self.can_id
    }

    /// The transfer ID of the transfer's tail bytes.
    pub fn transfer_id(&self) -> TransferId {
        self.transfer_id
    }

    /// The priority of the transfer's CAN ID.
    pub fn priority(&self) -> Priority {
        self.can_id.priority()
    }

    /// The sending node; `None` for an anonymous transfer.
    pub fn source(&self) -> Option<NodeId> {
        self.can_id.source()
    }

    /// The node a service transfer was addressed to (this receiver's).
    pub fn destination(&self) -> Option<NodeId> {
        self.can_id.destination()
    }

    /// The port: message type, or service type and direction.
    pub fn port(&self) -> Port {
        self.can_id.port()
    }

    /// The message data type ID (its low two bits for an anonymous
    /// transfer); `None` for a service transfer.
    pub fn data_type_id(&self) -> Option<u16> {
        match self.port() {
            Port::Message(data_type_id) => Some(data_type_id),
            Port::Request(_) | Port::Response(_) => None,
        }
    }

    /// The payload, transfer CRC removed.
    pub fn payload(&self) -> &[u8] {
        self.payload.get(..self.payload_len).unwrap_or(&[])
    }

    /// Decodes the payload as `M`, checking the data type ID first.
    pub fn decode<M: Message>(&self) -> Result<M, DecodeError> {
        match self.data_type_id() {
            Some(id) if id == M::DATA_TYPE_ID => M::decode(self.payload()),
            actual => Err(DecodeError::WrongDataType {
                expected: M::DATA_TYPE_ID,
                actual: actual.unwrap_or(u16::MAX),
            }),
        }
    }

    /// Decodes the payload as the service half `S`, checking the service
    /// type and direction first.
    pub fn decode_service<S: ServicePayload>(&self) -> Result<S, DecodeError> {
        let expected = if S::IS_REQUEST {
            Port::Request(S::SERVICE_TYPE_ID)
        } else {
            Port::Response(S::SERVICE_TYPE_ID)
        };
        if self.port() == expected {
            S::decode(self.payload())
        } else {
            Err(DecodeError::WrongService {
                expected_service: S::SERVICE_TYPE_ID,
                expected_request: S::IS_REQUEST,
            })
        }
    }
}
