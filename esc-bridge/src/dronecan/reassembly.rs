//! Transfers, receiving side: putting frames back together
//! (`docs/can.md`: Tail byte and transfer IDs; Multi-frame transfers and the
//! CRC), without allocation. Splitting a payload into frames is
//! [`super::transport`].
//!
//! Receive: [`Receiver`] ports the decisions of libcanard v0's
//! `canardHandleRxFrame` (single interface), keyed by (source node, port:
//! the message type, or the service type and whether request or response).
//! Service transfers are accepted only when addressed to the receiver's own
//! node. Anonymous transfers are single frames and carry no transfer-ID
//! state, so they are delivered as they come, as libcanard does.
//!
//! - A start frame restarts its slot if the slot is new, if 2 s passed since
//!   the slot's last start frame, if a transfer is half-received, or if the
//!   frame's transfer ID is neither the expected one nor the previous one.
//!   A multi-frame start carrying the previous ID is a duplicate and is
//!   rejected with [`RxError::TransferIdMismatch`]; single-frame transfers
//!   are delivered without that check, as libcanard does.
//! - A continuation frame needs a transfer in progress in its slot, the
//!   expected toggle and the transfer's ID. A frame failing the toggle or
//!   ID check is dropped *without* resetting the slot, as in libcanard: CAN
//!   can deliver a frame twice (a retransmission after an error some nodes
//!   did not see), and the toggle bit exists so that the duplicate is
//!   discarded while the transfer still completes.
//! - The CRC is checked at the end of the transfer; a mismatch, like an
//!   over-long payload, ends the transfer and frees the slot's buffer.
//!
//! Differences from libcanard, both stricter or more robust and both
//! invisible to a conforming sender: a continuation frame arriving in a slot
//! with no transfer in progress is rejected as [`RxError::MissingStartOfTransfer`]
//! (libcanard would append it to an empty buffer and fail the CRC later),
//! and after any completed transfer the next expected ID is the completed
//! transfer's ID + 1 (libcanard increments its stored ID, which lags by one
//! after a duplicate single frame). Errors only ever touch the slot of the
//! frame's own (source, data type); other transfers are unaffected.

use super::crc::TransferCrc;
use super::frame::CanFrame;
use super::ids::{CanId, NodeId, Port, TailByte, TransferId};
use super::received::{ReceivedTransfer, ReceiverConfigError, RxError};
use super::transport::{
    CRC_BYTES, MAX_RECEIVED_DATA_TYPES, MAX_TRANSFER_PAYLOAD_BYTES, RX_SLOT_COUNT,
    TRANSFER_ID_TIMEOUT_US,
};

/// A port the receiver accepts, with its CRC seed precomputed.
#[derive(Clone, Copy, Debug)]
struct AcceptedType {
    port: Port,
    base_crc: TransferCrc,
}

/// Reassembly state of one (source node, data type).
#[derive(Clone, Copy, Debug)]
struct RxSlot {
    /// (source node, port) owning the slot; `None` when free.
    owner: Option<(NodeId, Port)>,
    /// Time of the last start frame accepted; `None` until the first one
    /// (libcanard's "not initialised", which forces a restart).
    start_timestamp_us: Option<u64>,
    /// The ID the current or next transfer must carry.
    transfer_id: TransferId,
    next_toggle: bool,
    in_progress: bool,
    carried_crc: u16,
    running_crc: TransferCrc,
    payload: [u8; MAX_TRANSFER_PAYLOAD_BYTES],
    payload_len: usize,
}

impl RxSlot {
    const FREE: Self = Self {
        owner: None,
        start_timestamp_us: None,
        transfer_id: TransferId::ZERO,
        next_toggle: false,
        in_progress: false,
        carried_crc: 0,
        running_crc: TransferCrc::new(),
        payload: [0; MAX_TRANSFER_PAYLOAD_BYTES],
        payload_len: 0,
    };

    fn claim(&mut self, source: NodeId, port: Port) {
        *self = Self {
            owner: Some((source, port)),
            ..Self::FREE
        };
    }

    fn is_stale(&self, now_us: u64) -> bool {
        match self.start_timestamp_us {
            None => true,
            Some(start) => now_us.wrapping_sub(start) > TRANSFER_ID_TIMEOUT_US,
        }
    }

    /// Forgets any partial transfer and expects `transfer_id` next.
    fn restart(&mut self, transfer_id: TransferId) {
        self.transfer_id = transfer_id;
        self.next_toggle = false;
        self.in_progress = false;
        self.payload_len = 0;
    }

    fn append(&mut self, bytes: &[u8]) -> Result<(), RxError> {
        let end = self.payload_len + bytes.len();
        let destination =
            self.payload
                .get_mut(self.payload_len..end)
                .ok_or(RxError::PayloadTooLong {
                    capacity: MAX_TRANSFER_PAYLOAD_BYTES,
                })?;
        destination.copy_from_slice(bytes);
        self.payload_len = end;
        self.running_crc.add(bytes);
        Ok(())
    }

    fn accept(
        &mut self,
        can_id: CanId,
        tail: TailByte,
        frame_payload: &[u8],
        base_crc: TransferCrc,
        now_us: u64,
    ) -> Result<Option<ReceivedTransfer>, RxError> {
        // libcanard's `not_previous_tid`: neither the expected ID nor the
        // one before it (the transfer just completed).
        let back_distance = tail.transfer_id.distance_to(self.transfer_id);
        let unrelated_tid = back_distance > 1;
        let need_restart = self.is_stale(now_us)
            || (tail.start_of_transfer && (unrelated_tid || self.in_progress));
        if need_restart {
            self.restart(tail.transfer_id);
            if !tail.start_of_transfer {
                // As libcanard: the lost transfer's ID becomes "previous".
                self.transfer_id = tail.transfer_id.next();
                return Err(RxError::MissingStartOfTransfer);
            }
        }

        if tail.start_of_transfer && tail.end_of_transfer {
            self.start_timestamp_us = Some(now_us);
            self.restart(tail.transfer_id.next());
            return Ok(Some(ReceivedTransfer::new(
                can_id,
                tail.transfer_id,
                frame_payload,
            )));
        }
        if !tail.start_of_transfer && !self.in_progress {
            return Err(RxError::MissingStartOfTransfer);
        }
        if tail.toggle != self.next_toggle {
            return Err(RxError::ToggleMismatch {
                expected: self.next_toggle,
            });
        }
        if tail.transfer_id != self.transfer_id {
            return Err(RxError::TransferIdMismatch {
                expected: self.transfer_id,
                received: tail.transfer_id,
            });
        }

        if tail.start_of_transfer {
            // libcanard rejects start frames of ≤ 3 bytes: the CRC, at
            // least one payload byte and the tail must be there. It does
            // not insist on 8 bytes, and neither do we.
            let short = RxError::ShortStartFrame {
                len: frame_payload.len() + 1,
            };
            let Some((carried_crc, first_chunk)) = frame_payload.split_first_chunk::<CRC_BYTES>()
            else {
                return Err(short);
            };
            if first_chunk.is_empty() {
                return Err(short);
            }
            self.start_timestamp_us = Some(now_us);
            self.carried_crc = u16::from_le_bytes(*carried_crc);
            self.running_crc = base_crc;
            self.payload_len = 0;
            self.in_progress = true;
            if let Err(error) = self.append(first_chunk) {
                self.restart(tail.transfer_id.next());
                return Err(error);
            }
        } else {
            if let Err(error) = self.append(frame_payload) {
                self.restart(tail.transfer_id.next());
                return Err(error);
            }
            if tail.end_of_transfer {
                let transfer = ReceivedTransfer::new(
                    can_id,
                    tail.transfer_id,
                    self.payload.get(..self.payload_len).unwrap_or(&[]),
                );
                let carried = self.carried_crc;
                let computed = self.running_crc.value();
                self.restart(tail.transfer_id.next());
                return if carried == computed {
                    Ok(Some(transfer))
                } else {
                    Err(RxError::CrcMismatch {
                        expected: carried,
                        computed,
                    })
                };
            }
        }
        self.next_toggle = !self.next_toggle;
        Ok(None)
    }
}

/// Reassembles transfers of the configured ports from any number of
/// sources, in a fixed table of [`RX_SLOT_COUNT`] slots.
#[derive(Clone, Debug)]
pub struct Receiver {
    /// This node's ID: service transfers to it are accepted, to any other
    /// node refused. `None`: a listener (or an anonymous node) that takes
    /// broadcasts only.
    local: Option<NodeId>,
    accepted: [AcceptedType; MAX_RECEIVED_DATA_TYPES],
    accepted_count: usize,
    slots: [RxSlot; RX_SLOT_COUNT],
}

impl Receiver {
    /// A receiver for a fixed list of (data type ID, signature) pairs, e.g.
    /// `Receiver::new(&[(EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE)])`.
    ///
    /// The list length is checked at compile time, so this cannot fail; a
    /// data type listed twice keeps its first signature. Use
    /// [`Receiver::try_new`] for a list built at run time.
    pub fn new<const N: usize>(data_types: &[(u16, u64); N]) -> Self {
        const {
            assert!(
                N <= MAX_RECEIVED_DATA_TYPES,
                "more data types than MAX_RECEIVED_DATA_TYPES"
            );
        }
        let ports = data_types.map(|(id, signature)| (Port::Message(id), signature));
        Self::keeping_first(None, &ports)
    }

    /// Like [`Receiver::new`] for a list of any length, reporting a list
    /// that is too long or names a data type twice.
    pub fn try_new(data_types: &[(u16, u64)]) -> Result<Self, ReceiverConfigError> {
        let ports = data_types
            .iter()
            .map(|&(id, signature)| (Port::Message(id), signature));
        Self::checked(None, data_types.len(), ports)
    }

    /// Like [`Receiver::for_node`] for a fixed list, checked at compile
    /// time, so this cannot fail; a port listed twice keeps its first
    /// signature.
    pub fn for_node_fixed<const N: usize>(local: NodeId, ports: &[(Port, u64); N]) -> Self {
        const {
            assert!(
                N <= MAX_RECEIVED_DATA_TYPES,
                "more ports than MAX_RECEIVED_DATA_TYPES"
            );
        }
        Self::keeping_first(Some(local), ports)
    }

    /// A receiver of node `local` for a list of (port, signature) pairs:
    /// broadcasts of the listed message types, and the listed requests and
    /// responses when addressed to `local`.
    pub fn for_node(local: NodeId, ports: &[(Port, u64)]) -> Result<Self, ReceiverConfigError> {
        Self::checked(Some(local), ports.len(), ports.iter().copied())
    }

    /// A list whose length the caller checked at compile time: only a
    /// duplicate can be refused, and it keeps its first signature.
    fn keeping_first(local: Option<NodeId>, ports: &[(Port, u64)]) -> Self {
        let mut receiver = Self::empty(local);
        for &(port, signature) in ports {
            let _first_signature_kept = receiver.insert(port, signature);
        }
        receiver
    }

    /// A list of `count` ports built at run time: too long or with a
    /// duplicate is refused.
    fn checked(
        local: Option<NodeId>,
        count: usize,
        ports: impl Iterator<Item = (Port, u64)>,
    ) -> Result<Self, ReceiverConfigError> {
        if count > MAX_RECEIVED_DATA_TYPES {
            return Err(ReceiverConfigError::TooManyDataTypes {
                given: count,
                capacity: MAX_RECEIVED_DATA_TYPES,
            });
        }
        let mut receiver = Self::empty(local);
        for (port, signature) in ports {
            receiver.insert(port, signature)?;
        }
        Ok(receiver)
    }

    /// The node ID service transfers must be addressed to.
    pub fn local_node(&self) -> Option<NodeId> {
        self.local
    }

    fn empty(local: Option<NodeId>) -> Self {
        Self {
            local,
            accepted: [AcceptedType {
                port: Port::Message(0),
                base_crc: TransferCrc::new(),
            }; MAX_RECEIVED_DATA_TYPES],
            accepted_count: 0,
            slots: [RxSlot::FREE; RX_SLOT_COUNT],
        }
    }

    fn accepted_types(&self) -> &[AcceptedType] {
        self.accepted.get(..self.accepted_count).unwrap_or(&[])
    }

    fn insert(&mut self, port: Port, signature: u64) -> Result<(), ReceiverConfigError> {
        if self
            .accepted_types()
            .iter()
            .any(|accepted| accepted.port == port)
        {
            return Err(ReceiverConfigError::DuplicatePort { port });
        }
        let entry = self.accepted.get_mut(self.accepted_count).ok_or(
            ReceiverConfigError::TooManyDataTypes {
                given: self.accepted_count + 1,
                capacity: MAX_RECEIVED_DATA_TYPES,
            },
        )?;
        *entry = AcceptedType {
            port,
            base_crc: TransferCrc::for_signature(signature),
        };
        self.accepted_count += 1;
        Ok(())
    }

    /// Feeds one received frame; `now_us` is a monotonic reception time.
    ///
    /// Returns the transfer when this frame completed one, `None` when it
    /// was an accepted start or middle frame.
    pub fn accept(
        &mut self,
        frame: &CanFrame,
        now_us: u64,
    ) -> Result<Option<ReceivedTransfer>, RxError> {
        let Some((&tail_byte, frame_payload)) = frame.data().split_last() else {
            return Err(RxError::EmptyFrame);
        };
        let can_id = CanId::from_raw(frame.id()).map_err(RxError::InvalidCanId)?;
        let port = can_id.port();
        if let Some(destination) = can_id.destination()
            && self.local != Some(destination)
        {
            return Err(RxError::NotAddressedToUs { destination });
        }
        let base_crc = self
            .accepted_types()
            .iter()
            .find(|accepted| accepted.port == port)
            .map(|accepted| accepted.base_crc)
            .ok_or(match port {
                Port::Message(data_type_id) => RxError::UnexpectedDataType(data_type_id),
                Port::Request(_) | Port::Response(_) => RxError::UnexpectedService(port),
            })?;
        let tail = TailByte::unpack(tail_byte);
        let Some(source) = can_id.source() else {
            // Anonymous: a whole transfer in one frame, or nothing.
            return if tail.start_of_transfer && tail.end_of_transfer {
                Ok(Some(ReceivedTransfer::new(
                    can_id,
                    tail.transfer_id,
                    frame_payload,
                )))
            } else {
                Err(RxError::AnonymousMultiFrame)
            };
        };
        let slot = if tail.start_of_transfer {
            self.slot_for_start(source, port, now_us)?
        } else {
            self.slots
                .iter_mut()
                .find(|slot| slot.owner == Some((source, port)))
                .ok_or(RxError::MissingStartOfTransfer)?
        };
        slot.accept(can_id, tail, frame_payload, base_crc, now_us)
    }

    /// The slot of (source, port), else a free one, else one whose owner
    /// has been silent past the transfer-ID timeout.
    fn slot_for_start(
        &mut self,
        source: NodeId,
        port: Port,
        now_us: u64,
    ) -> Result<&mut RxSlot, RxError> {
        let owner = Some((source, port));
        if let Some(index) = self.slots.iter().position(|slot| slot.owner == owner) {
            return self.slots.get_mut(index).ok_or(RxError::SlotTableFull {
                capacity: RX_SLOT_COUNT,
            });
        }
        let reusable = self
            .slots
            .iter()
            .position(|slot| slot.owner.is_none())
            .or_else(|| self.slots.iter().position(|slot| slot.is_stale(now_us)));
        let slot =
            reusable
                .and_then(|index| self.slots.get_mut(index))
                .ok_or(RxError::SlotTableFull {
                    capacity: RX_SLOT_COUNT,
                })?;
        slot.claim(source, port);
        Ok(slot)
    }
}
