//! DroneCAN addressing: node IDs, priorities, transfer IDs, the 29-bit CAN
//! ID layouts and the tail byte (`docs/can.md`, CAN ID; Tail byte and transfer IDs).
//!
//! The small integers are newtypes checked at construction, so a `CanId`
//! built from them always packs into a valid identifier and the transport
//! code never has to re-validate them.

use core::fmt;

use super::{DecodeError, EncodeError};

/// Largest value of the 29-bit extended identifier.
const EXTENDED_ID_MASK: u32 = 0x1FFF_FFFF;

/// A node ID of a node that has one: 1..=127 (0 means "anonymous" on the
/// wire and is represented by [`CanId::Anonymous`] instead).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// Lowest node ID a node can have.
    pub const MIN: u8 = 1;
    /// Highest node ID (7 bits).
    pub const MAX: u8 = 127;

    /// The node ID `value`; [`EncodeError::OutOfRange`] outside 1..=127.
    pub const fn new(value: u8) -> Result<Self, EncodeError> {
        if value >= Self::MIN && value <= Self::MAX {
            Ok(Self(value))
        } else {
            Err(EncodeError::OutOfRange {
                what: "node ID",
                value: value as u32,
                allowed: "1..=127",
            })
        }
    }

    /// The node ID, 1..=127.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// Transfer priority, 0 (highest, wins arbitration) ..= 31 (lowest).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Priority(u8);

impl Priority {
    /// libcanard's named levels (`CANARD_TRANSFER_PRIORITY_*`).
    pub const HIGHEST: Self = Self(0);
    /// `CANARD_TRANSFER_PRIORITY_HIGH`.
    pub const HIGH: Self = Self(8);
    /// `CANARD_TRANSFER_PRIORITY_MEDIUM`.
    pub const MEDIUM: Self = Self(16);
    /// `CANARD_TRANSFER_PRIORITY_LOW`.
    pub const LOW: Self = Self(24);
    /// `CANARD_TRANSFER_PRIORITY_LOWEST`.
    pub const LOWEST: Self = Self(31);

    /// The priority `value`; [`EncodeError::OutOfRange`] above 31.
    pub const fn new(value: u8) -> Result<Self, EncodeError> {
        if value <= 31 {
            Ok(Self(value))
        } else {
            Err(EncodeError::OutOfRange {
                what: "priority",
                value: value as u32,
                allowed: "0..=31",
            })
        }
    }

    /// The priority, 0..=31 (bits 28..24 of the CAN ID).
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for Priority {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// The 5-bit transfer ID of the tail byte; wraps 31 → 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct TransferId(u8);

impl TransferId {
    /// The ID of a descriptor's first transfer.
    pub const ZERO: Self = Self(0);
    /// Largest transfer ID (5 bits).
    pub const MAX: u8 = 31;

    /// The transfer ID `value`; [`EncodeError::OutOfRange`] above 31.
    pub const fn new(value: u8) -> Result<Self, EncodeError> {
        if value <= Self::MAX {
            Ok(Self(value))
        } else {
            Err(EncodeError::OutOfRange {
                what: "transfer ID",
                value: value as u32,
                allowed: "0..=31",
            })
        }
    }

    /// The transfer ID carried in the low five bits of `bits`; the tail
    /// byte has no other encoding of it, so this cannot fail.
    pub(crate) const fn from_low_bits(bits: u8) -> Self {
        Self(bits & Self::MAX)
    }

    /// The transfer ID, 0..=31.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// The ID of the next transfer of the same descriptor.
    #[must_use]
    pub const fn next(self) -> Self {
        Self::from_low_bits(self.0.wrapping_add(1))
    }

    /// How many transfers `self` is behind `later`, modulo 32
    /// (libcanard's `computeTransferIDForwardDistance(later, self)`).
    pub(crate) const fn distance_to(self, later: Self) -> u8 {
        later.0.wrapping_sub(self.0) & Self::MAX
    }
}

impl fmt::Display for TransferId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// Which of the three CAN ID layouts a frame uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TransferKind {
    /// Message broadcast from a node with a node ID.
    Message,
    /// Message broadcast from a node without a node ID (source 0).
    Anonymous,
    /// Service request or response (bit 7 set).
    Service,
}

/// Which of a node's ports a transfer belongs to: with the source node, the
/// key of its transfer-ID state (`docs/can.md`, Tail byte and transfer IDs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Port {
    /// A message broadcast of this data type ID. An anonymous broadcast
    /// carries only the low two bits of its data type ID, and is this port
    /// with those bits (`uavcan.protocol.dynamic_node_id.Allocation`, ID 1,
    /// is the one anonymous type in use).
    Message(u16),
    /// A request of this service type ID.
    Request(u8),
    /// A response of this service type ID.
    Response(u8),
}

impl fmt::Display for Port {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Message(id) => write!(f, "message type {id}"),
            Self::Request(id) => write!(f, "request of service {id}"),
            Self::Response(id) => write!(f, "response of service {id}"),
        }
    }
}

/// A decoded 29-bit DroneCAN CAN ID (`docs/can.md`, CAN ID).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CanId {
    /// Broadcast from a node with an ID: `prio << 24 | dtid << 8 | src`.
    Message {
        /// Bits 28..24.
        priority: Priority,
        /// Bits 23..8: the message data type ID.
        data_type_id: u16,
        /// Bits 6..0: the sending node.
        source: NodeId,
    },
    /// Broadcast from a node without an ID (single frame only). Only the
    /// low two bits of the data type ID travel; the 14-bit discriminator
    /// tells colliding anonymous senders apart.
    Anonymous {
        /// Bits 28..24.
        priority: Priority,
        /// 14 bits (bits 23..10 of the ID); higher bits are dropped by
        /// [`CanId::to_raw`].
        discriminator: u16,
        /// 2 bits (bits 9..8 of the ID); higher bits are dropped by
        /// [`CanId::to_raw`].
        data_type_id_low: u8,
    },
    /// Service request (`request == true`) or response.
    Service {
        /// Bits 28..24.
        priority: Priority,
        /// Bits 23..16: the service data type ID.
        service_type_id: u8,
        /// Bit 15: 1 for a request, 0 for a response.
        request: bool,
        /// Bits 14..8: the node the request or response is addressed to.
        destination: NodeId,
        /// Bits 6..0: the sending node.
        source: NodeId,
    },
}

impl CanId {
    const SERVICE_NOT_MESSAGE: u32 = 1 << 7;
    const REQUEST_NOT_RESPONSE: u32 = 1 << 15;
    const DISCRIMINATOR_MASK: u16 = 0x3FFF;
    /// The bits of a data type ID an anonymous frame carries.
    pub(crate) const ANONYMOUS_DTID_MASK: u8 = 0x3;

    /// Packs the fields into the 29-bit identifier.
    pub const fn to_raw(&self) -> u32 {
        match *self {
            Self::Message {
                priority,
                data_type_id,
                source,
            } => (priority.get() as u32) << 24 | (data_type_id as u32) << 8 | source.get() as u32,
            Self::Anonymous {
                priority,
                discriminator,
                data_type_id_low,
            } => {
                (priority.get() as u32) << 24
                    | ((discriminator & Self::DISCRIMINATOR_MASK) as u32) << 10
                    | ((data_type_id_low & Self::ANONYMOUS_DTID_MASK) as u32) << 8
            }
            Self::Service {
                priority,
                service_type_id,
                request,
                destination,
                source,
            } => {
                let request_bit = if request {
                    Self::REQUEST_NOT_RESPONSE
                } else {
                    0
                };
                (priority.get() as u32) << 24
                    | (service_type_id as u32) << 16
                    | request_bit
                    | (destination.get() as u32) << 8
                    | Self::SERVICE_NOT_MESSAGE
                    | source.get() as u32
            }
        }
    }

    /// Decodes an identifier with the rule libcanard and pydronecan share:
    /// the service bit selects the service layout, otherwise source 0 means
    /// anonymous. Fails only for IDs wider than 29 bits and for service
    /// frames addressed from or to node 0, which no valid node sends.
    pub fn from_raw(raw: u32) -> Result<Self, DecodeError> {
        if raw > EXTENDED_ID_MASK {
            return Err(DecodeError::CanIdOutOfRange { raw });
        }
        let priority = Priority(((raw >> 24) & 0x1F) as u8);
        let source_bits = (raw & 0x7F) as u8;
        if raw & Self::SERVICE_NOT_MESSAGE != 0 {
            let destination_bits = ((raw >> 8) & 0x7F) as u8;
            let invalid = DecodeError::InvalidServiceAddress {
                source_node: source_bits,
                destination_node: destination_bits,
            };
            let (Ok(source), Ok(destination)) =
                (NodeId::new(source_bits), NodeId::new(destination_bits))
            else {
                return Err(invalid);
            };
            Ok(Self::Service {
                priority,
                service_type_id: ((raw >> 16) & 0xFF) as u8,
                request: raw & Self::REQUEST_NOT_RESPONSE != 0,
                destination,
                source,
            })
        } else {
            match NodeId::new(source_bits) {
                Ok(source) => Ok(Self::Message {
                    priority,
                    data_type_id: ((raw >> 8) & 0xFFFF) as u16,
                    source,
                }),
                // Source 0 is the only value NodeId rejects here.
                Err(_) => Ok(Self::Anonymous {
                    priority,
                    discriminator: ((raw >> 10) & 0x3FFF) as u16,
                    data_type_id_low: ((raw >> 8) & 0x3) as u8,
                }),
            }
        }
    }

    /// Which layout this ID uses.
    pub const fn kind(&self) -> TransferKind {
        match self {
            Self::Message { .. } => TransferKind::Message,
            Self::Anonymous { .. } => TransferKind::Anonymous,
            Self::Service { .. } => TransferKind::Service,
        }
    }

    /// The priority field, bits 28..24 of every layout.
    pub const fn priority(&self) -> Priority {
        match *self {
            Self::Message { priority, .. }
            | Self::Anonymous { priority, .. }
            | Self::Service { priority, .. } => priority,
        }
    }

    /// The sending node, `None` for anonymous frames.
    pub const fn source(&self) -> Option<NodeId> {
        match *self {
            Self::Message { source, .. } | Self::Service { source, .. } => Some(source),
            Self::Anonymous { .. } => None,
        }
    }

    /// The node a service transfer is addressed to; `None` for broadcasts.
    pub const fn destination(&self) -> Option<NodeId> {
        match *self {
            Self::Service { destination, .. } => Some(destination),
            Self::Message { .. } | Self::Anonymous { .. } => None,
        }
    }

    /// The port the transfer belongs to.
    pub const fn port(&self) -> Port {
        match *self {
            Self::Message { data_type_id, .. } => Port::Message(data_type_id),
            Self::Anonymous {
                data_type_id_low, ..
            } => Port::Message((data_type_id_low & Self::ANONYMOUS_DTID_MASK) as u16),
            Self::Service {
                service_type_id,
                request: true,
                ..
            } => Port::Request(service_type_id),
            Self::Service {
                service_type_id, ..
            } => Port::Response(service_type_id),
        }
    }
}

/// The last data byte of every frame (`docs/can.md`, Tail byte and transfer IDs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TailByte {
    /// Bit 7: first frame of a transfer.
    pub start_of_transfer: bool,
    /// Bit 6: last frame of a transfer.
    pub end_of_transfer: bool,
    /// 0 on the first frame of a transfer, alternating after that (v0; the
    /// opposite of Cyphal v1).
    pub toggle: bool,
    /// Bits 4..0.
    pub transfer_id: TransferId,
}

impl TailByte {
    const START_OF_TRANSFER: u8 = 1 << 7;
    const END_OF_TRANSFER: u8 = 1 << 6;
    const TOGGLE: u8 = 1 << 5;

    /// The tail of a single-frame transfer: SOT, EOT, toggle 0.
    pub const fn single_frame(transfer_id: TransferId) -> Self {
        Self {
            start_of_transfer: true,
            end_of_transfer: true,
            toggle: false,
            transfer_id,
        }
    }

    /// The tail byte: SOT in bit 7, EOT in bit 6, toggle in bit 5, transfer
    /// ID in bits 4..0.
    pub const fn pack(self) -> u8 {
        let mut byte = self.transfer_id.get();
        if self.start_of_transfer {
            byte |= Self::START_OF_TRANSFER;
        }
        if self.end_of_transfer {
            byte |= Self::END_OF_TRANSFER;
        }
        if self.toggle {
            byte |= Self::TOGGLE;
        }
        byte
    }

    /// Every byte is a valid tail byte, so this cannot fail.
    pub const fn unpack(byte: u8) -> Self {
        Self {
            start_of_transfer: byte & Self::START_OF_TRANSFER != 0,
            end_of_transfer: byte & Self::END_OF_TRANSFER != 0,
            toggle: byte & Self::TOGGLE != 0,
            transfer_id: TransferId::from_low_bits(byte),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(id: u8) -> NodeId {
        NodeId::new(id).expect("valid node id")
    }

    fn priority(value: u8) -> Priority {
        Priority::new(value).expect("valid priority")
    }

    #[test]
    fn small_integers_are_range_checked() {
        assert!(NodeId::new(0).is_err());
        assert_eq!(NodeId::new(1).map(NodeId::get), Ok(1));
        assert_eq!(NodeId::new(127).map(NodeId::get), Ok(127));
        assert_eq!(
            NodeId::new(128),
            Err(EncodeError::OutOfRange {
                what: "node ID",
                value: 128,
                allowed: "1..=127"
            })
        );
        assert_eq!(Priority::new(31), Ok(Priority::LOWEST));
        assert!(Priority::new(32).is_err());
        assert_eq!(TransferId::new(31).map(TransferId::get), Ok(31));
        assert!(TransferId::new(32).is_err());
    }

    #[test]
    fn transfer_id_wraps_from_31_to_0() {
        let mut tid = TransferId::ZERO;
        for expected in 1..=31 {
            tid = tid.next();
            assert_eq!(tid.get(), expected);
        }
        assert_eq!(tid.next(), TransferId::ZERO);
        assert_eq!(
            TransferId::from_low_bits(30).distance_to(TransferId::ZERO),
            2
        );
        assert_eq!(
            TransferId::ZERO.distance_to(TransferId::from_low_bits(31)),
            31
        );
    }

    #[test]
    fn golden_message_ids_match_the_reference() {
        let raw_command = CanId::Message {
            priority: Priority::LOWEST,
            data_type_id: 1030,
            source: node(10),
        };
        assert_eq!(raw_command.to_raw(), 0x1F04_060A);
        assert_eq!(CanId::from_raw(0x1F04_060A), Ok(raw_command));
        let node_status = CanId::Message {
            priority: Priority::LOWEST,
            data_type_id: 341,
            source: node(20),
        };
        assert_eq!(node_status.to_raw(), 0x1F01_5514);
    }

    #[test]
    fn every_layout_round_trips() {
        let ids = [
            CanId::Message {
                priority: priority(0),
                data_type_id: 0xFFFF,
                source: node(127),
            },
            CanId::Message {
                priority: priority(7),
                data_type_id: 20000,
                source: node(1),
            },
            CanId::Anonymous {
                priority: priority(31),
                discriminator: 0x3FFF,
                data_type_id_low: 3,
            },
            CanId::Anonymous {
                priority: priority(5),
                discriminator: 0x1234,
                data_type_id_low: 1,
            },
            CanId::Service {
                priority: priority(30),
                service_type_id: 1,
                request: true,
                destination: node(42),
                source: node(10),
            },
            CanId::Service {
                priority: priority(1),
                service_type_id: 255,
                request: false,
                destination: node(127),
                source: node(127),
            },
        ];
        for id in ids {
            let raw = id.to_raw();
            assert!(raw <= EXTENDED_ID_MASK);
            assert_eq!(CanId::from_raw(raw), Ok(id), "{raw:#010x}");
        }
        assert_eq!(ids[2].kind(), TransferKind::Anonymous);
        assert_eq!(ids[2].source(), None);
        assert_eq!(ids[4].kind(), TransferKind::Service);
        assert_eq!(ids[4].source(), Some(node(10)));
        assert_eq!(ids[4].priority(), priority(30));
    }

    #[test]
    fn anonymous_fields_are_masked_to_their_width() {
        let id = CanId::Anonymous {
            priority: priority(0),
            discriminator: 0xFFFF,
            data_type_id_low: 0xFF,
        };
        assert_eq!(id.to_raw(), 0x00FF_FF00);
    }

    #[test]
    fn decode_rejects_wide_ids_and_unaddressed_services() {
        assert_eq!(
            CanId::from_raw(0x2000_0000),
            Err(DecodeError::CanIdOutOfRange { raw: 0x2000_0000 })
        );
        // Service bit set, source 0.
        assert_eq!(
            CanId::from_raw(0x0001_8A80),
            Err(DecodeError::InvalidServiceAddress {
                source_node: 0,
                destination_node: 10
            })
        );
        // Service bit set, destination 0.
        assert_eq!(
            CanId::from_raw(0x0001_8085),
            Err(DecodeError::InvalidServiceAddress {
                source_node: 5,
                destination_node: 0
            })
        );
    }

    #[test]
    fn tail_byte_packs_and_unpacks_every_value() {
        for byte in 0..=u8::MAX {
            assert_eq!(TailByte::unpack(byte).pack(), byte);
        }
        let tail = TailByte::unpack(0xA3);
        assert!(tail.start_of_transfer && !tail.end_of_transfer && tail.toggle);
        assert_eq!(tail.transfer_id.get(), 3);
        assert_eq!(TailByte::single_frame(TransferId::ZERO).pack(), 0xC0);
        assert_eq!(
            TailByte::single_frame(TransferId::from_low_bits(31)).pack(),
            0xDF
        );
    }
}
