//! Transfers, sending side: splitting a payload into frames
//! (`docs/can.md`: Tail byte and transfer IDs; Multi-frame transfers and the
//! CRC), without allocation. Putting frames back together is
//! [`super::reassembly`].
//!
//! Transmit: a payload of ≤ 7 bytes is one frame. A longer one gets the
//! signature-seeded transfer CRC prepended (little-endian), the stream is
//! cut into 7-byte chunks, and each chunk is followed by a tail byte whose
//! toggle starts at 0 and alternates. [`Transmitter`] keeps one transfer-ID
//! counter per data type and increments it after every transfer, single
//! frame or not, because spec-conforming receivers drop a repeated ID.

use super::EncodeError;
use super::crc::TransferCrc;
use super::frame::{CAN_MAX_DATA_BYTES, CanFrame};
use super::ids::{CanId, NodeId, Port, Priority, TailByte, TransferId, TransferKind};
use super::messages::{Message, ServicePayload};

/// Frames a [`TransferFrames`] holds: a 20-ESC RawCommand needs 6, the
/// largest GetNodeInfo response (377 bytes) 55.
pub const MAX_TRANSFER_FRAMES: usize = 56;

/// Payload bytes of one frame (the eighth byte is the tail).
const FRAME_PAYLOAD_BYTES: usize = CAN_MAX_DATA_BYTES - 1;

/// Bytes of the transfer CRC at the start of a multi-frame transfer.
pub(super) const CRC_BYTES: usize = 2;

/// Largest payload segmented or reassembled: what [`MAX_TRANSFER_FRAMES`]
/// frames carry after the CRC (390 bytes). Covers every type in this codec,
/// the largest being `uavcan.protocol.GetNodeInfo`'s response (377).
pub const MAX_TRANSFER_PAYLOAD_BYTES: usize = MAX_TRANSFER_FRAMES * FRAME_PAYLOAD_BYTES - CRC_BYTES;

/// Transfer-ID timeout of the receiver (spec and libcanard: 2 s).
pub const TRANSFER_ID_TIMEOUT_US: u64 = 2_000_000;

/// Transfer-ID counters a [`Transmitter`] keeps: one per message type
/// broadcast and one per (service, destination node) requested.
pub const TRANSMITTER_CAPACITY: usize = 64;

/// Reassembly slots of a [`Receiver`], one per (source node, data type).
pub const RX_SLOT_COUNT: usize = 32;

/// Data types one [`Receiver`] can be configured with.
pub const MAX_RECEIVED_DATA_TYPES: usize = 16;

/// The frames of one transfer, in transmission order, stored inline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TransferFrames {
    frames: [CanFrame; MAX_TRANSFER_FRAMES],
    len: usize,
}

impl TransferFrames {
    const EMPTY_FRAME: CanFrame = CanFrame::from_parts(0, [0; CAN_MAX_DATA_BYTES], 0);

    /// The frames, first to last.
    pub fn as_slice(&self) -> &[CanFrame] {
        self.frames.get(..self.len).unwrap_or(&[])
    }

    /// Number of frames: 1 for a payload of ≤ 7 bytes, else ⌈(n + 2)/7⌉.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no frames.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The frames in transmission order.
    pub fn iter(&self) -> core::slice::Iter<'_, CanFrame> {
        self.as_slice().iter()
    }
}

impl<'a> IntoIterator for &'a TransferFrames {
    type Item = &'a CanFrame;
    type IntoIter = core::slice::Iter<'a, CanFrame>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Splits one transfer's payload into frames.
///
/// `signature` seeds the CRC of multi-frame transfers; it is unused for
/// payloads of ≤ 7 bytes. Anonymous transfers must fit one frame.
pub fn segment_transfer(
    can_id: CanId,
    signature: u64,
    transfer_id: TransferId,
    payload: &[u8],
) -> Result<TransferFrames, EncodeError> {
    if payload.len() > MAX_TRANSFER_PAYLOAD_BYTES {
        return Err(EncodeError::PayloadTooLong {
            len: payload.len(),
            capacity: MAX_TRANSFER_PAYLOAD_BYTES,
        });
    }
    let raw_id = can_id.to_raw();
    let mut frames = TransferFrames {
        frames: [TransferFrames::EMPTY_FRAME; MAX_TRANSFER_FRAMES],
        len: 0,
    };

    if payload.len() <= FRAME_PAYLOAD_BYTES {
        if let Some(first) = frames.frames.first_mut() {
            *first = frame_with_tail(raw_id, payload, TailByte::single_frame(transfer_id));
            frames.len = 1;
        }
        return Ok(frames);
    }
    if can_id.kind() == TransferKind::Anonymous {
        return Err(EncodeError::AnonymousMultiFrame { len: payload.len() });
    }

    let mut crc = TransferCrc::for_signature(signature);
    crc.add(payload);
    let mut stream = [0u8; CRC_BYTES + MAX_TRANSFER_PAYLOAD_BYTES];
    let stream_len = CRC_BYTES + payload.len();
    let (crc_part, payload_part) = stream.split_at_mut(CRC_BYTES);
    crc_part.copy_from_slice(&crc.value().to_le_bytes());
    for (destination, &byte) in payload_part.iter_mut().zip(payload) {
        *destination = byte;
    }
    let chunk_count = stream_len.div_ceil(FRAME_PAYLOAD_BYTES);
    let chunks = stream
        .get(..stream_len)
        .unwrap_or(&[])
        .chunks(FRAME_PAYLOAD_BYTES);
    for (index, (slot, chunk)) in frames.frames.iter_mut().zip(chunks).enumerate() {
        let tail = TailByte {
            start_of_transfer: index == 0,
            end_of_transfer: index + 1 == chunk_count,
            toggle: index % 2 == 1,
            transfer_id,
        };
        *slot = frame_with_tail(raw_id, chunk, tail);
        frames.len = index + 1;
    }
    Ok(frames)
}

/// A frame carrying `chunk` (≤ 7 bytes) and then the tail byte.
fn frame_with_tail(raw_id: u32, chunk: &[u8], tail: TailByte) -> CanFrame {
    let mut data = [0u8; CAN_MAX_DATA_BYTES];
    let chunk_len = chunk.len().min(FRAME_PAYLOAD_BYTES);
    for (destination, &byte) in data.iter_mut().zip(chunk.iter().take(chunk_len)) {
        *destination = byte;
    }
    if let Some(tail_slot) = data.get_mut(chunk_len) {
        *tail_slot = tail.pack();
    }
    CanFrame::from_parts(raw_id, data, chunk_len + 1)
}

/// Serialises `message` and splits it into the frames of one broadcast.
pub fn encode_transfer<M: Message>(
    message: &M,
    priority: Priority,
    source: NodeId,
    transfer_id: TransferId,
) -> Result<TransferFrames, EncodeError> {
    // Checked when the function is instantiated, so a message type too big
    // for the inline buffers is a compile error rather than a runtime one.
    const {
        assert!(
            M::MAX_PAYLOAD_BYTES <= MAX_TRANSFER_PAYLOAD_BYTES,
            "message type too large for MAX_TRANSFER_PAYLOAD_BYTES"
        );
    }
    let mut payload = [0u8; MAX_TRANSFER_PAYLOAD_BYTES];
    let len = message.encode(&mut payload)?;
    let payload = payload.get(..len).ok_or(EncodeError::BufferTooSmall {
        needed: len,
        available: MAX_TRANSFER_PAYLOAD_BYTES,
    })?;
    let can_id = CanId::Message {
        priority,
        data_type_id: M::DATA_TYPE_ID,
        source,
    };
    segment_transfer(can_id, M::SIGNATURE, transfer_id, payload)
}

/// Serialises a service request or response into the frames of one
/// transfer from `source` to `destination`.
pub fn encode_service<S: ServicePayload>(
    payload_value: &S,
    priority: Priority,
    source: NodeId,
    destination: NodeId,
    transfer_id: TransferId,
) -> Result<TransferFrames, EncodeError> {
    const {
        assert!(
            S::MAX_PAYLOAD_BYTES <= MAX_TRANSFER_PAYLOAD_BYTES,
            "service type too large for MAX_TRANSFER_PAYLOAD_BYTES"
        );
    }
    let mut payload = [0u8; MAX_TRANSFER_PAYLOAD_BYTES];
    let len = payload_value.encode(&mut payload)?;
    let payload = payload.get(..len).ok_or(EncodeError::BufferTooSmall {
        needed: len,
        available: MAX_TRANSFER_PAYLOAD_BYTES,
    })?;
    let can_id = CanId::Service {
        priority,
        service_type_id: S::SERVICE_TYPE_ID,
        request: S::IS_REQUEST,
        destination,
        source,
    };
    segment_transfer(can_id, S::SIGNATURE, transfer_id, payload)
}

/// Serialises `message` as an anonymous broadcast (a node without a node
/// ID): one frame, a data type ID below 4, and libcanard's discriminator,
/// the payload's CRC-16 (bits 14..1), so two nodes asking at once with
/// different payloads get different CAN IDs. Anonymous transfers carry no
/// transfer-ID state; `transfer_id` is the caller's.
pub fn encode_anonymous<M: Message>(
    message: &M,
    priority: Priority,
    transfer_id: TransferId,
) -> Result<TransferFrames, EncodeError> {
    if M::DATA_TYPE_ID > u16::from(CanId::ANONYMOUS_DTID_MASK) {
        return Err(EncodeError::OutOfRange {
            what: "anonymous data type ID",
            value: u32::from(M::DATA_TYPE_ID),
            allowed: "0..=3",
        });
    }
    let mut payload = [0u8; MAX_TRANSFER_PAYLOAD_BYTES];
    let len = message.encode(&mut payload)?;
    let payload = payload.get(..len).unwrap_or(&[]);
    let mut crc = TransferCrc::new();
    crc.add(payload);
    let can_id = CanId::Anonymous {
        priority,
        discriminator: (crc.value() & 0x7FFE) >> 1,
        data_type_id_low: M::DATA_TYPE_ID as u8,
    };
    segment_transfer(can_id, M::SIGNATURE, transfer_id, payload)
}

/// What a transfer-ID counter counts: the transfer descriptor without the
/// source (which is the transmitter's own node).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Descriptor {
    port: Port,
    /// The destination of a request; `None` for a broadcast.
    destination: Option<NodeId>,
}

/// Sends transfers from one node, with one transfer-ID counter per
/// descriptor: per data type for broadcasts, per (service type,
/// destination) for requests. A response carries its request's transfer
/// ID and needs no counter.
#[derive(Clone, Debug)]
pub struct Transmitter {
    source: NodeId,
    /// (descriptor, next transfer ID), first `counter_count` entries used.
    counters: [(Descriptor, TransferId); TRANSMITTER_CAPACITY],
    counter_count: usize,
}

impl Transmitter {
    /// A transmitter for node `source`; every data type starts at transfer ID 0.
    pub fn new(source: NodeId) -> Self {
        let unused = Descriptor {
            port: Port::Message(0),
            destination: None,
        };
        Self {
            source,
            counters: [(unused, TransferId::ZERO); TRANSMITTER_CAPACITY],
            counter_count: 0,
        }
    }

    /// The node the broadcasts come from.
    pub fn source(&self) -> NodeId {
        self.source
    }

    /// The transfer ID the next broadcast of `data_type_id` will carry.
    pub fn next_transfer_id(&self, data_type_id: u16) -> TransferId {
        self.next_id_of(Descriptor {
            port: Port::Message(data_type_id),
            destination: None,
        })
    }

    /// The transfer ID the next request of service `service_type_id` to
    /// `destination` will carry.
    pub fn next_request_id(&self, service_type_id: u8, destination: NodeId) -> TransferId {
        self.next_id_of(Descriptor {
            port: Port::Request(service_type_id),
            destination: Some(destination),
        })
    }

    fn next_id_of(&self, descriptor: Descriptor) -> TransferId {
        self.used_counters()
            .iter()
            .find(|(used, _)| *used == descriptor)
            .map_or(TransferId::ZERO, |&(_, tid)| tid)
    }

    /// Encodes `message` as the next transfer of its type; the counter
    /// advances only when the frames were produced.
    pub fn broadcast<M: Message>(
        &mut self,
        message: &M,
        priority: Priority,
    ) -> Result<TransferFrames, EncodeError> {
        let source = self.source;
        let counter = self.counter_for(Descriptor {
            port: Port::Message(M::DATA_TYPE_ID),
            destination: None,
        })?;
        let frames = encode_transfer(message, priority, source, *counter)?;
        *counter = counter.next();
        Ok(frames)
    }

    /// Encodes `request` to `destination` as the next request of its
    /// service there; returns its transfer ID (the response carries it) and
    /// the frames. The counter advances only when the frames were produced.
    pub fn request<S: ServicePayload>(
        &mut self,
        destination: NodeId,
        request: &S,
        priority: Priority,
    ) -> Result<(TransferId, TransferFrames), EncodeError> {
        const { assert!(S::IS_REQUEST, "request() takes the request half") };
        let source = self.source;
        let counter = self.counter_for(Descriptor {
            port: Port::Request(S::SERVICE_TYPE_ID),
            destination: Some(destination),
        })?;
        let transfer_id = *counter;
        let frames = encode_service(request, priority, source, destination, transfer_id)?;
        *counter = counter.next();
        Ok((transfer_id, frames))
    }

    /// Encodes `response` to the request `destination` sent with
    /// `transfer_id` and `priority` (a response mirrors both).
    pub fn respond<S: ServicePayload>(
        &self,
        destination: NodeId,
        transfer_id: TransferId,
        response: &S,
        priority: Priority,
    ) -> Result<TransferFrames, EncodeError> {
        const { assert!(!S::IS_REQUEST, "respond() takes the response half") };
        encode_service(response, priority, self.source, destination, transfer_id)
    }

    fn used_counters(&self) -> &[(Descriptor, TransferId)] {
        self.counters.get(..self.counter_count).unwrap_or(&[])
    }

    fn counter_for(&mut self, descriptor: Descriptor) -> Result<&mut TransferId, EncodeError> {
        let existing = self
            .used_counters()
            .iter()
            .position(|(used, _)| *used == descriptor);
        let index = match existing {
            Some(index) => index,
            None => {
                let index = self.counter_count;
                let entry =
                    self.counters
                        .get_mut(index)
                        .ok_or(EncodeError::TransferIdTableFull {
                            capacity: TRANSMITTER_CAPACITY,
                        })?;
                *entry = (descriptor, TransferId::ZERO);
                self.counter_count += 1;
                index
            }
        };
        self.counters
            .get_mut(index)
            .map(|(_, tid)| tid)
            .ok_or(EncodeError::TransferIdTableFull {
                capacity: TRANSMITTER_CAPACITY,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::super::float16::f16_bits_to_f32;
    use super::super::messages::{
        ArmingStatus, EscStatus, NodeHealth, NodeMode, NodeStatus, RawCommand, SafetyState,
    };
    use super::*;
    use crate::dronecan::DecodeError;
    use crate::dronecan::reassembly::Receiver;
    use crate::dronecan::received::{ReceivedTransfer, ReceiverConfigError, RxError};

    use rig_msgs::noise::SplitMix64;

    fn node(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    fn tid(value: u8) -> TransferId {
        TransferId::new(value).unwrap()
    }

    fn priority(value: u8) -> Priority {
        Priority::new(value).unwrap()
    }

    fn candump(frames: &TransferFrames) -> Vec<String> {
        frames
            .iter()
            .map(|frame| {
                let line = frame.to_candump_line(0.0, "vcan0").to_string();
                line["(0.000000) vcan0 ".len()..].to_owned()
            })
            .collect()
    }

    fn esc_status(index: u8) -> EscStatus {
        EscStatus {
            error_count: 7,
            voltage_v: 16.125,
            current_a: -3.25,
            temperature_k: 310.0,
            rpm: -4321,
            power_rating_pct: 55,
            esc_index: index,
        }
    }

    fn all_types_receiver() -> Receiver {
        Receiver::new(&[
            (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
            (EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE),
            (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
            (SafetyState::DATA_TYPE_ID, SafetyState::SIGNATURE),
            (ArmingStatus::DATA_TYPE_ID, ArmingStatus::SIGNATURE),
        ])
    }

    /// Feeds frames; returns the transfer completed by the last one.
    fn feed(receiver: &mut Receiver, frames: &[CanFrame], now_us: u64) -> ReceivedTransfer {
        let (last, rest) = frames.split_last().unwrap();
        for frame in rest {
            assert_eq!(receiver.accept(frame, now_us), Ok(None));
        }
        receiver.accept(last, now_us).unwrap().unwrap()
    }

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }

    #[test]
    fn golden_raw_command_frame() {
        let command = RawCommand::new(&[1000, 2000, 3000, 4000]).unwrap();
        let frames =
            encode_transfer(&command, Priority::LOWEST, node(10), TransferId::ZERO).unwrap();
        assert_eq!(candump(&frames), ["1F04060A#E80F407B82E80FC0"]);
    }

    #[test]
    fn golden_node_status_frame() {
        let status = NodeStatus {
            uptime_s: 123,
            health: NodeHealth::Ok,
            mode: NodeMode::Operational,
            sub_mode: 0,
            vendor_specific_status_code: 0,
        };
        let frames =
            encode_transfer(&status, Priority::LOWEST, node(20), TransferId::ZERO).unwrap();
        assert_eq!(candump(&frames), ["1F015514#7B000000000000C0"]);
    }

    #[test]
    fn esc_status_is_three_frames_with_crc_first() {
        let status = esc_status(2);
        let frames = encode_transfer(&status, priority(24), node(5), tid(9)).unwrap();
        let lengths: Vec<usize> = frames.iter().map(|f| f.data().len()).collect();
        assert_eq!(lengths, [8, 8, 3]);
        let tails: Vec<u8> = frames.iter().map(|f| *f.data().last().unwrap()).collect();
        // SOT+toggle 0, toggle 1, EOT+toggle 0; TID 9 on all.
        assert_eq!(tails, [0x89, 0x29, 0x49]);
        let mut payload = [0u8; 14];
        status.encode(&mut payload).unwrap();
        let mut crc = TransferCrc::for_signature(EscStatus::SIGNATURE);
        crc.add(&payload);
        assert_eq!(
            &frames.as_slice()[0].data()[..2],
            &crc.value().to_le_bytes()
        );
        assert_eq!(&frames.as_slice()[0].data()[2..7], &payload[..5]);
        assert_eq!(&frames.as_slice()[1].data()[..7], &payload[5..12]);
        assert_eq!(&frames.as_slice()[2].data()[..2], &payload[12..]);
        assert!(frames.iter().all(|f| f.id() == 0x1804_0A05));
    }

    #[test]
    fn raw_command_frame_counts() {
        for (escs, frames_expected) in [(1, 1), (4, 1), (5, 2), (8, 3), (20, 6)] {
            let commands = vec![1234i16; escs];
            let command = RawCommand::new(&commands).unwrap();
            let frames = encode_transfer(&command, priority(0), node(10), tid(3)).unwrap();
            assert_eq!(frames.len(), frames_expected, "{escs} ESCs");
        }
    }

    #[test]
    fn frame_count_formula_for_every_payload_length() {
        let can_id = CanId::Message {
            priority: priority(1),
            data_type_id: 1,
            source: node(1),
        };
        for len in 0..=MAX_TRANSFER_PAYLOAD_BYTES {
            let payload: Vec<u8> = (0..len).map(|byte| byte as u8).collect();
            let frames = segment_transfer(can_id, 42, tid(31), &payload).unwrap();
            let expected = if len <= 7 { 1 } else { (len + 2).div_ceil(7) };
            assert_eq!(frames.len(), expected, "payload {len}");
            for (index, frame) in frames.iter().enumerate() {
                let tail = TailByte::unpack(*frame.data().last().unwrap());
                assert_eq!(tail.start_of_transfer, index == 0);
                assert_eq!(tail.end_of_transfer, index + 1 == frames.len());
                assert_eq!(tail.toggle, index % 2 == 1);
                assert_eq!(tail.transfer_id, tid(31));
                if index + 1 < frames.len() {
                    assert_eq!(frame.data().len(), 8);
                }
            }
        }
        assert_eq!(
            segment_transfer(can_id, 42, tid(0), &[0; MAX_TRANSFER_PAYLOAD_BYTES + 1]),
            Err(EncodeError::PayloadTooLong {
                len: MAX_TRANSFER_PAYLOAD_BYTES + 1,
                capacity: MAX_TRANSFER_PAYLOAD_BYTES
            })
        );
        let anonymous = CanId::Anonymous {
            priority: priority(1),
            discriminator: 5,
            data_type_id_low: 1,
        };
        assert_eq!(
            segment_transfer(anonymous, 0, tid(0), &[1; 7])
                .unwrap()
                .len(),
            1
        );
        assert_eq!(
            segment_transfer(anonymous, 0, tid(0), &[1; 8]),
            Err(EncodeError::AnonymousMultiFrame { len: 8 })
        );
    }

    #[test]
    fn transmitter_counts_per_data_type_and_wraps() {
        let mut transmitter = Transmitter::new(node(10));
        let command = RawCommand::new(&[1, 2, 3, 4]).unwrap();
        let safety = SafetyState {
            status: SafetyState::SAFETY_OFF,
        };
        for round in 0..40u8 {
            let frames = transmitter.broadcast(&command, priority(7)).unwrap();
            let tail = TailByte::unpack(*frames.as_slice()[0].data().last().unwrap());
            assert_eq!(tail.transfer_id.get(), round % 32);
            if round % 4 == 0 {
                let frames = transmitter.broadcast(&safety, priority(20)).unwrap();
                let tail = TailByte::unpack(*frames.as_slice()[0].data().last().unwrap());
                assert_eq!(tail.transfer_id.get(), round / 4);
            }
        }
        assert_eq!(
            transmitter.next_transfer_id(RawCommand::DATA_TYPE_ID),
            tid(8)
        );
        assert_eq!(
            transmitter.next_transfer_id(SafetyState::DATA_TYPE_ID),
            tid(10)
        );
        assert_eq!(
            transmitter.next_transfer_id(ArmingStatus::DATA_TYPE_ID),
            tid(0)
        );
        assert_eq!(transmitter.source(), node(10));
    }

    #[test]
    fn transmitter_reports_a_full_table_and_keeps_counters_on_errors() {
        struct Numbered<const ID: u16>;
        impl<const ID: u16> Message for Numbered<ID> {
            const DATA_TYPE_ID: u16 = ID;
            const SIGNATURE: u64 = 0;
            const MAX_PAYLOAD_BYTES: usize = 0;
            fn encode(&self, _out: &mut [u8]) -> Result<usize, EncodeError> {
                Ok(0)
            }
            fn decode(_payload: &[u8]) -> Result<Self, DecodeError> {
                Ok(Self)
            }
        }
        struct Ping;
        impl ServicePayload for Ping {
            const SERVICE_TYPE_ID: u8 = 9;
            const SIGNATURE: u64 = 0;
            const IS_REQUEST: bool = true;
            const MAX_PAYLOAD_BYTES: usize = 0;
            fn encode(&self, _out: &mut [u8]) -> Result<usize, EncodeError> {
                Ok(0)
            }
            fn decode(_payload: &[u8]) -> Result<Self, DecodeError> {
                Ok(Self)
            }
        }
        let mut transmitter = Transmitter::new(node(1));
        macro_rules! send_all {
            ($($id:literal)*) => { $( transmitter.broadcast(&Numbered::<$id>, priority(1)).unwrap(); )* };
        }
        send_all!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
        // One counter per destination of a request.
        for destination in 1..=(TRANSMITTER_CAPACITY - 16) as u8 {
            transmitter
                .request(node(destination), &Ping, priority(1))
                .unwrap();
        }
        assert_eq!(
            transmitter.broadcast(&Numbered::<16>, priority(1)),
            Err(EncodeError::TransferIdTableFull { capacity: 64 })
        );
        assert_eq!(
            transmitter.request(node(100), &Ping, priority(1)).err(),
            Some(EncodeError::TransferIdTableFull { capacity: 64 })
        );
        // Known descriptors still work.
        assert!(transmitter.broadcast(&Numbered::<3>, priority(1)).is_ok());
        assert_eq!(transmitter.next_transfer_id(3), tid(2));
        let (sent, _) = transmitter.request(node(7), &Ping, priority(1)).unwrap();
        assert_eq!(sent, tid(1));
        assert_eq!(transmitter.next_request_id(9, node(7)), tid(2));
        assert_eq!(transmitter.next_request_id(9, node(8)), tid(1));

        let invalid = NodeStatus {
            uptime_s: 0,
            health: NodeHealth::Ok,
            mode: NodeMode::Reserved(1),
            sub_mode: 0,
            vendor_specific_status_code: 0,
        };
        let mut transmitter = Transmitter::new(node(1));
        assert!(transmitter.broadcast(&invalid, priority(1)).is_err());
        assert_eq!(
            transmitter.next_transfer_id(NodeStatus::DATA_TYPE_ID),
            tid(0)
        );
    }

    #[test]
    fn receiver_round_trips_every_type() {
        let mut receiver = all_types_receiver();
        let mut rng = SplitMix64(77);
        let mut now_us = 0u64;
        for round in 0..500u64 {
            let source = node(rng.below(127) as u8 + 1);
            let transfer_id = tid(rng.below(32) as u8);
            let prio = priority(rng.below(32) as u8);
            now_us += 3_000_000; // Past the timeout: each transfer is independent.
            let count = rng.below(21) as usize;
            let commands: Vec<i16> = (0..count).map(|_| rng.below(16384) as i16 - 8192).collect();
            let command = RawCommand::new(&commands).unwrap();
            let status = EscStatus {
                error_count: rng.next_u64() as u32,
                voltage_v: f16_bits_to_f32(rng.below(0x7C00) as u16),
                current_a: f16_bits_to_f32(0x8000 | rng.below(0x7C00) as u16),
                temperature_k: f16_bits_to_f32(rng.below(0x7C00) as u16),
                rpm: rng.below(262_144) as i32 - 131_072,
                power_rating_pct: rng.below(128) as u8,
                esc_index: rng.below(32) as u8,
            };
            match round % 3 {
                0 => {
                    let frames = encode_transfer(&command, prio, source, transfer_id).unwrap();
                    let transfer = feed(&mut receiver, frames.as_slice(), now_us);
                    assert_eq!(transfer.decode::<RawCommand>(), Ok(command));
                    assert_eq!(transfer.source(), Some(source));
                    assert_eq!(transfer.priority(), prio);
                    assert_eq!(transfer.transfer_id(), transfer_id);
                }
                1 => {
                    let frames = encode_transfer(&status, prio, source, transfer_id).unwrap();
                    let transfer = feed(&mut receiver, frames.as_slice(), now_us);
                    assert_eq!(transfer.decode::<EscStatus>(), Ok(status));
                    assert_eq!(
                        transfer.decode::<RawCommand>(),
                        Err(DecodeError::WrongDataType {
                            expected: 1030,
                            actual: 1034
                        })
                    );
                }
                _ => {
                    let arming = ArmingStatus {
                        status: rng.next_u64() as u8,
                    };
                    let frames = encode_transfer(&arming, prio, source, transfer_id).unwrap();
                    let transfer = feed(&mut receiver, frames.as_slice(), now_us);
                    assert_eq!(transfer.decode::<ArmingStatus>(), Ok(arming));
                    assert_eq!(transfer.payload(), &[arming.status]);
                }
            }
        }
    }

    #[test]
    fn interleaved_transfers_from_two_sources_reassemble() {
        let mut receiver = all_types_receiver();
        let first = esc_status(0);
        let second = EscStatus {
            rpm: 99_000,
            ..esc_status(1)
        };
        let a = encode_transfer(&first, priority(24), node(21), tid(4)).unwrap();
        let b = encode_transfer(&second, priority(24), node(22), tid(4)).unwrap();
        let command = RawCommand::new(&[1, 2, 3, 4, 5, 6]).unwrap();
        let c = encode_transfer(&command, priority(0), node(21), tid(30)).unwrap();
        let mut completed = Vec::new();
        for index in 0..3 {
            for frames in [&a, &b, &c] {
                if let Some(frame) = frames.as_slice().get(index)
                    && let Some(transfer) = receiver.accept(frame, 1000).unwrap()
                {
                    completed.push(transfer);
                }
            }
        }
        assert_eq!(completed.len(), 3);
        assert_eq!(completed[0].decode::<RawCommand>(), Ok(command));
        assert_eq!(completed[1].decode::<EscStatus>(), Ok(first));
        assert_eq!(completed[2].decode::<EscStatus>(), Ok(second));
        assert_eq!(completed[2].source(), Some(node(22)));
    }

    #[test]
    fn transfer_ids_wrap_through_the_receiver() {
        let mut receiver = all_types_receiver();
        let mut transmitter = Transmitter::new(node(30));
        for round in 0..70u32 {
            let status = esc_status((round % 4) as u8);
            let frames = transmitter.broadcast(&status, priority(24)).unwrap();
            let transfer = feed(&mut receiver, frames.as_slice(), u64::from(round) * 10_000);
            assert_eq!(transfer.transfer_id().get(), (round % 32) as u8);
            assert_eq!(transfer.decode::<EscStatus>(), Ok(status));
        }
    }

    #[test]
    fn every_rx_error_from_a_crafted_frame() {
        let mut receiver = all_types_receiver();
        let status_id = 0x1804_0A05; // esc.Status from node 5, priority 24.
        let frames = encode_transfer(&esc_status(0), priority(24), node(5), tid(9)).unwrap();
        let [start, middle, end] = [0, 1, 2].map(|i| frames.as_slice()[i]);

        assert_eq!(
            receiver.accept(&frame(status_id, &[]), 0),
            Err(RxError::EmptyFrame)
        );
        assert_eq!(
            receiver.accept(&frame(0x0001_8A80, &[0xC0]), 0),
            Err(RxError::InvalidCanId(DecodeError::InvalidServiceAddress {
                source_node: 0,
                destination_node: 10
            }))
        );
        // GetNodeInfo request to node 10 from node 5: this receiver has
        // no node ID, so no service transfer is for it.
        assert_eq!(
            receiver.accept(&frame(0x1E01_8A85, &[0xC0]), 0),
            Err(RxError::NotAddressedToUs {
                destination: node(10)
            })
        );
        // An anonymous Allocation request (data type 1), not configured.
        assert_eq!(
            receiver.accept(&frame(0x1E00_0100, &[0xC0]), 0),
            Err(RxError::UnexpectedDataType(1))
        );
        assert_eq!(
            receiver.accept(&frame(0x1E04_0705, &[0xC0]), 0),
            Err(RxError::UnexpectedDataType(1031))
        );
        // Continuation without any slot for the source.
        assert_eq!(
            receiver.accept(&middle, 0),
            Err(RxError::MissingStartOfTransfer)
        );

        // Toggle and transfer-ID mismatches drop the frame, keep the transfer.
        assert_eq!(receiver.accept(&start, 0), Ok(None));
        let mut bad_toggle = middle.data().to_vec();
        *bad_toggle.last_mut().unwrap() ^= 0x20;
        assert_eq!(
            receiver.accept(&frame(status_id, &bad_toggle), 0),
            Err(RxError::ToggleMismatch { expected: true })
        );
        let mut bad_tid = middle.data().to_vec();
        *bad_tid.last_mut().unwrap() = 0x20 | 10;
        assert_eq!(
            receiver.accept(&frame(status_id, &bad_tid), 0),
            Err(RxError::TransferIdMismatch {
                expected: tid(9),
                received: tid(10)
            })
        );
        assert_eq!(receiver.accept(&middle, 0), Ok(None));
        assert!(receiver.accept(&end, 0).unwrap().is_some());

        // Multi-frame start too short to hold the CRC and one byte.
        assert_eq!(
            receiver.accept(&frame(status_id, &[0x12, 0x34, 0x80 | 11]), 0),
            Err(RxError::ShortStartFrame { len: 3 })
        );

        // Corrupt one payload byte: CRC mismatch at the end.
        assert_eq!(receiver.accept(&start, 0), Ok(None));
        let mut corrupted = middle.data().to_vec();
        corrupted[0] ^= 0x01;
        assert_eq!(receiver.accept(&frame(status_id, &corrupted), 0), Ok(None));
        let carried = u16::from_le_bytes([start.data()[0], start.data()[1]]);
        match receiver.accept(&end, 0) {
            Err(RxError::CrcMismatch { expected, computed }) => {
                assert_eq!(expected, carried);
                assert_ne!(computed, carried);
            }
            other => panic!("expected a CRC mismatch, got {other:?}"),
        }

        // Too many middle frames overflow the reassembly buffer.
        let long_start = frame(status_id, &[0, 0, 1, 2, 3, 4, 5, 0x80 | 12]);
        assert_eq!(receiver.accept(&long_start, 0), Ok(None));
        let mut result = Ok(None);
        for index in 0..MAX_TRANSFER_FRAMES {
            let toggle = if index % 2 == 0 { 0x20 } else { 0 };
            result = receiver.accept(&frame(status_id, &[9, 9, 9, 9, 9, 9, 9, toggle | 12]), 0);
            if result.is_err() {
                break;
            }
        }
        assert_eq!(
            result,
            Err(RxError::PayloadTooLong {
                capacity: MAX_TRANSFER_PAYLOAD_BYTES
            })
        );
        // The slot was reset: the next continuation has no start.
        assert_eq!(
            receiver.accept(&frame(status_id, &[9, 0x20 | 12]), 0),
            Err(RxError::MissingStartOfTransfer)
        );

        // Fill every slot with a different source, then one more.
        let mut receiver = all_types_receiver();
        for source in 1..=RX_SLOT_COUNT as u8 {
            let frames =
                encode_transfer(&esc_status(0), priority(24), node(source), tid(0)).unwrap();
            assert_eq!(receiver.accept(&frames.as_slice()[0], 0), Ok(None));
        }
        let frames = encode_transfer(&esc_status(0), priority(24), node(100), tid(0)).unwrap();
        assert_eq!(
            receiver.accept(&frames.as_slice()[0], 1_000_000),
            Err(RxError::SlotTableFull {
                capacity: RX_SLOT_COUNT
            })
        );
        // Once the others are stale their slots are reused.
        assert_eq!(receiver.accept(&frames.as_slice()[0], 2_000_001), Ok(None));
        assert_eq!(receiver.accept(&frames.as_slice()[1], 2_000_001), Ok(None));
        assert!(
            receiver
                .accept(&frames.as_slice()[2], 2_000_001)
                .unwrap()
                .is_some()
        );
    }

    #[test]
    fn duplicated_frame_is_dropped_and_the_transfer_completes() {
        let mut receiver = all_types_receiver();
        let command = RawCommand::new(&[10; 12]).unwrap();
        let frames = encode_transfer(&command, priority(0), node(10), tid(17)).unwrap();
        assert_eq!(frames.len(), 4);
        let f = frames.as_slice();
        assert_eq!(receiver.accept(&f[0], 0), Ok(None));
        assert_eq!(receiver.accept(&f[1], 0), Ok(None));
        assert_eq!(
            receiver.accept(&f[1], 0),
            Err(RxError::ToggleMismatch { expected: false })
        );
        assert_eq!(receiver.accept(&f[2], 0), Ok(None));
        let transfer = receiver.accept(&f[3], 0).unwrap().unwrap();
        assert_eq!(transfer.decode::<RawCommand>(), Ok(command));
        // The whole transfer repeated (same TID) is a duplicate: dropped.
        assert_eq!(
            receiver.accept(&f[0], 10),
            Err(RxError::TransferIdMismatch {
                expected: tid(18),
                received: tid(17)
            })
        );
        assert_eq!(
            receiver.accept(&f[1], 10),
            Err(RxError::MissingStartOfTransfer)
        );
        // After the timeout the same TID is accepted again.
        assert_eq!(
            feed(&mut receiver, f, 2_000_001).decode::<RawCommand>(),
            Ok(command)
        );
    }

    #[test]
    fn single_frame_duplicates_are_delivered_like_libcanard() {
        let mut receiver = all_types_receiver();
        let arming = ArmingStatus { status: 255 };
        let frames = encode_transfer(&arming, priority(20), node(10), tid(3)).unwrap();
        assert!(receiver.accept(&frames.as_slice()[0], 0).unwrap().is_some());
        assert!(receiver.accept(&frames.as_slice()[0], 1).unwrap().is_some());
    }

    #[test]
    fn start_frame_restarts_a_half_received_transfer() {
        let mut receiver = all_types_receiver();
        let old = encode_transfer(&esc_status(1), priority(24), node(5), tid(1)).unwrap();
        let new = encode_transfer(&esc_status(2), priority(24), node(5), tid(2)).unwrap();
        assert_eq!(receiver.accept(&old.as_slice()[0], 0), Ok(None));
        assert_eq!(receiver.accept(&old.as_slice()[1], 0), Ok(None));
        let transfer = feed(&mut receiver, new.as_slice(), 0);
        assert_eq!(transfer.decode::<EscStatus>(), Ok(esc_status(2)));
        // The abandoned transfer's last frame finds no transfer in progress.
        assert_eq!(
            receiver.accept(&old.as_slice()[2], 0),
            Err(RxError::MissingStartOfTransfer)
        );
    }

    #[test]
    fn continuation_after_the_timeout_is_rejected() {
        let mut receiver = all_types_receiver();
        let frames = encode_transfer(&esc_status(1), priority(24), node(5), tid(1)).unwrap();
        assert_eq!(receiver.accept(&frames.as_slice()[0], 0), Ok(None));
        assert_eq!(
            receiver.accept(&frames.as_slice()[1], TRANSFER_ID_TIMEOUT_US + 1),
            Err(RxError::MissingStartOfTransfer)
        );
        assert_eq!(
            receiver.accept(&frames.as_slice()[2], TRANSFER_ID_TIMEOUT_US + 1),
            Err(RxError::MissingStartOfTransfer)
        );
    }

    #[test]
    fn errors_do_not_poison_other_slots() {
        let mut receiver = all_types_receiver();
        let good = encode_transfer(&esc_status(3), priority(24), node(40), tid(5)).unwrap();
        let other = encode_transfer(&esc_status(4), priority(24), node(41), tid(5)).unwrap();
        assert_eq!(receiver.accept(&good.as_slice()[0], 0), Ok(None));
        assert_eq!(receiver.accept(&other.as_slice()[0], 0), Ok(None));
        // Node 41's transfer fails its CRC...
        let mut corrupted = other.as_slice()[1].data().to_vec();
        corrupted[3] ^= 0xFF;
        assert_eq!(
            receiver.accept(&frame(other.as_slice()[1].id(), &corrupted), 0),
            Ok(None)
        );
        assert!(matches!(
            receiver.accept(&other.as_slice()[2], 0),
            Err(RxError::CrcMismatch { .. })
        ));
        // ...and garbage from node 41 and other kinds arrives...
        assert!(
            receiver
                .accept(&frame(other.as_slice()[0].id(), &[0x05]), 0)
                .is_err()
        );
        assert!(receiver.accept(&frame(0x1E01_8A85, &[0xC0]), 0).is_err());
        // ...while node 40's transfer completes untouched.
        assert_eq!(receiver.accept(&good.as_slice()[1], 0), Ok(None));
        let transfer = receiver.accept(&good.as_slice()[2], 0).unwrap().unwrap();
        assert_eq!(transfer.decode::<EscStatus>(), Ok(esc_status(3)));
    }

    #[test]
    fn receiver_configuration_errors() {
        assert_eq!(
            Receiver::try_new(&[(1, 1), (2, 2), (1, 3)]).err(),
            Some(ReceiverConfigError::DuplicatePort {
                port: Port::Message(1)
            })
        );
        let many: Vec<(u16, u64)> = (0..17).map(|id| (id, 0)).collect();
        assert_eq!(
            Receiver::try_new(&many).err(),
            Some(ReceiverConfigError::TooManyDataTypes {
                given: 17,
                capacity: 16
            })
        );
        assert!(Receiver::try_new(&many[..16]).is_ok());
        // `new` keeps the first signature of a duplicate.
        let mut receiver = Receiver::new(&[
            (EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE),
            (EscStatus::DATA_TYPE_ID, 0x1234),
        ]);
        let frames = encode_transfer(&esc_status(0), priority(24), node(5), tid(0)).unwrap();
        assert!(
            feed(&mut receiver, frames.as_slice(), 0)
                .decode::<EscStatus>()
                .is_ok()
        );
    }

    #[test]
    fn wrong_signature_fails_the_crc() {
        let mut receiver = Receiver::new(&[(EscStatus::DATA_TYPE_ID, 0x1234)]);
        let frames = encode_transfer(&esc_status(0), priority(24), node(5), tid(0)).unwrap();
        let f = frames.as_slice();
        assert_eq!(receiver.accept(&f[0], 0), Ok(None));
        assert_eq!(receiver.accept(&f[1], 0), Ok(None));
        assert!(matches!(
            receiver.accept(&f[2], 0),
            Err(RxError::CrcMismatch { .. })
        ));
    }
}
