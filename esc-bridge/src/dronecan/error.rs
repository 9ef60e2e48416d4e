//! Error values shared by the serialisation layers.
//!
//! Frame-level and reception errors live beside their code
//! ([`super::FrameError`], [`super::RxError`]); the errors here are the ones
//! several layers return: serialising (including building the addressing
//! values a frame carries) and deserialising. All of them are `Copy` and
//! carry no heap data, so returning one from the hot path never allocates.

/// Why a message or transfer could not be serialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A node ID, priority or transfer ID outside what its field carries.
    #[error("{what} {value} is out of range (allowed: {allowed})")]
    OutOfRange {
        /// The quantity, e.g. `node ID`.
        what: &'static str,
        /// The value given.
        value: u32,
        /// Its valid range, for the message.
        allowed: &'static str,
    },
    /// The output buffer cannot hold the next field or the whole payload.
    #[error("output buffer too small: {needed} bytes needed, {available} available")]
    BufferTooSmall {
        /// Bytes the serialisation needs so far.
        needed: usize,
        /// Bytes the buffer has.
        available: usize,
    },
    /// A scalar field width outside 1..=64 bits was asked for.
    #[error("bit length {bits} is not in 1..=64")]
    InvalidBitLength {
        /// The width asked for, bits.
        bits: u8,
    },
    /// A dynamic array holds more items than its DSDL capacity (e.g. more
    /// than 20 RawCommand slots).
    #[error("array of {len} items exceeds its capacity of {capacity}")]
    ArrayTooLong {
        /// Items given.
        len: usize,
        /// The array's DSDL capacity.
        capacity: usize,
    },
    /// An enumerated field holds a code the DSDL does not allow there (e.g.
    /// a `NodeStatus` mode `Reserved` outside 4..=6).
    #[error("{field} value {value} is not a valid code for that field")]
    InvalidEnumValue {
        /// The field, e.g. `NodeStatus.mode`.
        field: &'static str,
        /// The code given.
        value: u8,
    },
    /// A payload longer than the inline transfer buffer
    /// ([`super::MAX_TRANSFER_PAYLOAD_BYTES`]) was to be segmented.
    #[error("payload of {len} bytes exceeds the {capacity}-byte transfer buffer")]
    PayloadTooLong {
        /// Payload length, bytes.
        len: usize,
        /// Largest payload a transfer can carry, bytes.
        capacity: usize,
    },
    /// An anonymous transfer's payload does not fit one frame (7 bytes).
    #[error("anonymous transfers are single-frame only, but the payload has {len} bytes (max 7)")]
    AnonymousMultiFrame {
        /// Payload length, bytes.
        len: usize,
    },
    /// A [`super::Transmitter`] already keeps as many transfer-ID counters
    /// as it can hold (one per message type, one per service and
    /// destination) and was asked to send a new kind of transfer.
    #[error("transfer-ID table is full ({capacity} message types and requests already in use)")]
    TransferIdTableFull {
        /// Counters a transmitter can keep.
        capacity: usize,
    },
}

/// Why a CAN ID or a payload could not be deserialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A raw CAN ID wider than 29 bits.
    #[error("CAN ID {raw:#x} does not fit in 29 bits")]
    CanIdOutOfRange {
        /// The identifier received.
        raw: u32,
    },
    /// A service frame whose source or destination node ID is 0, which no
    /// valid node sends.
    #[error(
        "service frame from node {source_node} to node {destination_node} (both must be 1..=127)"
    )]
    InvalidServiceAddress {
        /// Source node ID from bits 6..0.
        source_node: u8,
        /// Destination node ID from bits 14..8.
        destination_node: u8,
    },
    /// A scalar field width outside 1..=64 bits was asked for.
    #[error("bit length {bits} is not in 1..=64")]
    InvalidBitLength {
        /// The width asked for, bits.
        bits: u8,
    },
    /// The payload ends before the field being read.
    #[error("payload too short: {needed_bits} bits needed, {available_bits} available")]
    PayloadTooShort {
        /// Bits up to the end of the field being read.
        needed_bits: usize,
        /// Bits in the payload.
        available_bits: usize,
    },
    /// A payload whose length the type cannot have: not exactly the size of
    /// a fixed-size type, or a RawCommand length that no command count
    /// produces.
    #[error("payload is {actual} bytes, the type needs exactly {expected}")]
    PayloadLengthMismatch {
        /// Bytes the type needs.
        expected: usize,
        /// Bytes received.
        actual: usize,
    },
    /// A received dynamic array holds more items than its DSDL capacity.
    #[error("array of {len} items exceeds its capacity of {capacity}")]
    ArrayTooLong {
        /// Items the payload carries.
        len: usize,
        /// The array's DSDL capacity.
        capacity: usize,
    },
    /// A transfer decoded as a type other than the one it carries.
    #[error("transfer carries data type {actual}, expected {expected}")]
    WrongDataType {
        /// DTID of the type asked for.
        expected: u16,
        /// DTID the transfer carries (`u16::MAX` for a non-message transfer).
        actual: u16,
    },
    /// A union's tag selects no field.
    #[error("{union} tag {tag} selects no field")]
    InvalidUnionTag {
        /// The union type, e.g. `param.Value`.
        union: &'static str,
        /// The tag read.
        tag: u8,
    },
    /// [`super::ReceivedTransfer::decode_service`] on a transfer of
    /// another port.
    #[error(
        "transfer is not a {} of service {expected_service}",
        if *expected_request { "request" } else { "response" }
    )]
    WrongService {
        /// The service type ID expected.
        expected_service: u8,
        /// A request was expected (else a response).
        expected_request: bool,
    },
}
