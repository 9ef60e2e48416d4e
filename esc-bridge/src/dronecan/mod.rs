//! DroneCAN (UAVCAN v0) on classic CAN 2.0B, sans-IO.
//!
//! This module turns messages into CAN frames and frames back into messages;
//! it never touches a socket or a clock (the caller passes `now_us`), so the
//! same code runs against SocketCAN, a candump log or an in-process channel.
//! Encoding, decoding, segmentation and reassembly never allocate: every
//! buffer is a fixed-size array sized for the largest transfer this codec
//! handles ([`MAX_TRANSFER_PAYLOAD_BYTES`]), because the bridge runs them in
//! a 1 kHz loop under a counting allocator. Only candump *parsing* allocates
//! (it is for tests and tools).
//!
//! Layers, bottom up (`docs/can.md`, section DroneCAN on the wire, whose
//! subsections are named below, and the primary sources it names):
//!
//! - [`CanFrame`]: an extended (29-bit) frame, plus candump `-L` lines.
//! - [`CanId`], [`NodeId`], [`Priority`], [`TransferId`], [`TailByte`]: the
//!   DroneCAN addressing carried in the CAN ID and the last data byte (CAN ID;
//!   Tail byte and transfer IDs).
//! - [`TransferCrc`]: CRC-16-CCITT-FALSE seeded with the data type signature
//!   (Multi-frame transfers and the CRC).
//! - [`BitWriter`] / [`BitReader`] and the libcanard float16 routines: the
//!   v0 serialisation rules (Bit packing; float16), which differ from Cyphal v1.
//! - [`Message`] and the message types the bridge speaks (Data types); their
//!   data type IDs and short names in one table ([`data_type_name`]).
//! - [`ServicePayload`] and the node services' types: dynamic node ID
//!   [`Allocation`], GetNodeInfo, and the parameter services `param.GetSet`
//!   and `param.ExecuteOpcode` (Node services).
//! - [`encode_transfer`] / [`Transmitter`] (segmentation, transfer-ID
//!   counters) and [`Receiver`] (reassembly with libcanard's rules; Tail byte
//!   and transfer IDs).
//!
//! Bytes that come off the bus are untrusted: every malformed frame or
//! payload yields an error value, never a panic.

mod bits;
mod crc;
mod error;
mod float16;
mod frame;
mod ids;
mod messages;
pub mod node;
mod param;
mod protocol;
mod reassembly;
mod received;
mod transport;

pub use bits::{BitReader, BitWriter};
pub use crc::{TransferCrc, crc16_ccitt_false};
pub use error::{DecodeError, EncodeError};
pub use float16::{FLOAT16_MAX, f16_bits_to_f32, f32_to_f16_bits, saturate_to_f16_range};
pub use frame::{
    CAN_MAX_DATA_BYTES, CAN_MAX_EXTENDED_ID, CanFrame, CandumpLine, FrameError, parse_candump_line,
};
pub use ids::{CanId, NodeId, Port, Priority, TailByte, TransferId, TransferKind};
pub use messages::{
    ArmingStatus, EscStatus, EscStatusExtended, Message, NodeHealth, NodeMode, NodeStatus,
    RawCommand, RpmCommand, SafetyState, ServicePayload, data_type_name,
};
pub use param::{
    ExecuteOpcodeRequest, ExecuteOpcodeResponse, GetSetRequest, GetSetResponse, NumericValue,
    ParamValue,
};
pub use protocol::{
    Allocation, BoundedBytes, GetNodeInfoRequest, GetNodeInfoResponse, HardwareVersion,
    SoftwareVersion, UniqueId,
};
pub use reassembly::Receiver;
pub use received::{ReceivedTransfer, ReceiverConfigError, RxError};
pub use transport::{
    MAX_RECEIVED_DATA_TYPES, MAX_TRANSFER_FRAMES, MAX_TRANSFER_PAYLOAD_BYTES, RX_SLOT_COUNT,
    TRANSFER_ID_TIMEOUT_US, TRANSMITTER_CAPACITY, TransferFrames, Transmitter, encode_anonymous,
    encode_service, encode_transfer, segment_transfer,
};
