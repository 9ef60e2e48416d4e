//! The bridge's receive side: every frame the bus delivers, counted by
//! kind; esc.Status and StatusExtended into each motor's telemetry; and
//! what the bus shows that ends a run (a fatal error frame, a node on our
//! ID, a node waiting for one while an ESC is silent).

use super::{BridgeError, CanEscBridge, UniquePrefix};
use crate::dronecan::{
    Allocation, EscStatus, EscStatusExtended, Message, NodeStatus, RxError, TransferId,
};
use crate::link::{ForeignFrame, Received};

impl CanEscBridge {
    /// Takes in one received frame at tick `tick` (wall or sim time in µs
    /// for the reassembly timeout in `now_us`). Bad frames are counted,
    /// never fatal.
    pub fn accept(&mut self, received: &Received, tick: u64, now_us: u64) {
        self.stats.frames_received += 1;
        let frame = match received {
            Received::Frame(frame) => frame,
            Received::Foreign(foreign) => {
                let counter = match foreign {
                    ForeignFrame::StandardId(_) => &mut self.stats.standard_frames,
                    ForeignFrame::Remote(_) => &mut self.stats.remote_frames,
                    ForeignFrame::Fd(_) => &mut self.stats.fd_frames,
                    ForeignFrame::Invalid(_) => &mut self.stats.malformed_frames,
                    ForeignFrame::Error(error) => {
                        // The conditions are the wire's: logged, and a
                        // bus-off or missing acknowledgements end the run.
                        self.bus_errors.accept(error);
                        &mut self.stats.error_frames
                    }
                };
                *counter = counter.saturating_add(1);
                return;
            }
        };
        let transfer = match self.receiver.accept(frame, now_us) {
            Ok(Some(transfer)) => transfer,
            Ok(None) => return,
            Err(error) => {
                let counter = match error {
                    RxError::CrcMismatch { .. } => &mut self.stats.crc_errors,
                    RxError::UnexpectedDataType(_)
                    | RxError::UnexpectedService(_)
                    | RxError::NotAddressedToUs { .. }
                    | RxError::AnonymousMultiFrame => &mut self.stats.unexpected_frames,
                    // Well-formed frames whose neighbours are missing: lost
                    // frames, a duplicate, or joining mid-transfer.
                    RxError::MissingStartOfTransfer
                    | RxError::ToggleMismatch { .. }
                    | RxError::TransferIdMismatch { .. } => &mut self.stats.out_of_sequence_frames,
                    _ => &mut self.stats.malformed_frames,
                };
                *counter = counter.saturating_add(1);
                return;
            }
        };
        match transfer.data_type_id() {
            Some(EscStatus::DATA_TYPE_ID) => match EscStatus::decode(transfer.payload()) {
                Ok(status) => match self.config.esc_map.motor_of(status.esc_index) {
                    Some(motor) => {
                        self.stats.status_received += 1;
                        let esc = &mut self.escs[motor];
                        let id = transfer.transfer_id();
                        if let Some(last) = esc.status_transfer_id {
                            // Transfer IDs count mod 32; the next follows.
                            let missed =
                                id.get().wrapping_sub(last.get()).wrapping_sub(1) & TransferId::MAX;
                            self.stats.status_missed =
                                self.stats.status_missed.saturating_add(u32::from(missed));
                        }
                        esc.status_transfer_id = Some(id);
                        esc.status = Some(status);
                        esc.received_tick = tick;
                        esc.fresh = true;
                    }
                    None => {
                        self.stats.unexpected_frames =
                            self.stats.unexpected_frames.saturating_add(1);
                    }
                },
                Err(_) => {
                    self.stats.malformed_frames = self.stats.malformed_frames.saturating_add(1);
                }
            },
            Some(EscStatusExtended::DATA_TYPE_ID) => {
                match EscStatusExtended::decode(transfer.payload()) {
                    Ok(extended) => match self.config.esc_map.motor_of(extended.esc_index) {
                        Some(motor) => self.escs[motor].extended = Some(extended),
                        None => {
                            self.stats.unexpected_frames =
                                self.stats.unexpected_frames.saturating_add(1);
                        }
                    },
                    Err(_) => {
                        self.stats.malformed_frames = self.stats.malformed_frames.saturating_add(1);
                    }
                }
            }
            Some(NodeStatus::DATA_TYPE_ID) => {
                if NodeStatus::decode(transfer.payload()).is_err() {
                    self.stats.malformed_frames = self.stats.malformed_frames.saturating_add(1);
                } else if transfer.source() == Some(self.config.node_id) {
                    // A node's heartbeat (every node sends one at least once
                    // a second) with our ID: another node has it. A lone
                    // frame with our ID as its source is not enough: on a
                    // noisy bus 1 in 128 random 29-bit identifiers has it.
                    self.conflict = true;
                }
            }
            Some(Allocation::DATA_TYPE_ID) if transfer.source().is_none() => {
                match Allocation::decode(transfer.payload()) {
                    Ok(request) => {
                        self.stats.allocation_requests =
                            self.stats.allocation_requests.saturating_add(1);
                        let mut prefix = [0u8; 6];
                        for (slot, byte) in prefix.iter_mut().zip(request.unique_id.as_slice()) {
                            *slot = *byte;
                        }
                        let (_, count) = self.waiting.get_or_insert((UniquePrefix(prefix), 0));
                        *count += 1;
                    }
                    Err(_) => {
                        self.stats.malformed_frames = self.stats.malformed_frames.saturating_add(1);
                    }
                }
            }
            _ => {
                self.stats.unexpected_frames = self.stats.unexpected_frames.saturating_add(1);
            }
        }
    }

    /// Every ESC has reported since the last command (lockstep: command k
    /// is answered).
    pub fn all_fresh(&self) -> bool {
        self.escs.iter().all(|esc| esc.fresh)
    }

    /// The first motor whose ESC has not reported since the last command.
    pub fn first_not_fresh(&self) -> Option<(usize, u8)> {
        self.escs
            .iter()
            .position(|esc| !esc.fresh)
            .map(|motor| (motor, self.config.esc_map.esc_index(motor)))
    }

    /// Error frames decoded since the last call, each new condition once
    /// (the shell logs them: an error-passive bus does not end the run).
    pub fn take_bus_news(&mut self) -> Vec<crate::can_error::ErrorReport> {
        self.bus_errors.take_news()
    }

    /// A bus-off or unacknowledged frames, a node seen on our ID, or a node
    /// asking for one while an ESC has not reported yet: what the bus showed
    /// that ends a run whatever the ESCs report. Allocation requests once
    /// every ESC has reported come from some other node (or are noise that
    /// decodes as one): counted, not fatal.
    pub fn bus_problem(&self) -> Result<(), BridgeError> {
        if let Some(report) = self.bus_errors.fatal() {
            return Err(BridgeError::Bus {
                report: report.clone(),
                hint: self.config.restart_hint.clone().unwrap_or_default(),
            });
        }
        if self.conflict {
            return Err(BridgeError::NodeIdConflict {
                node_id: self.config.node_id,
            });
        }
        if self.escs.iter().any(|esc| esc.status.is_none()) {
            self.waiting_for_node_id()?;
        }
        Ok(())
    }

    /// Nodes asked for a node ID.
    pub(super) fn waiting_for_node_id(&self) -> Result<(), BridgeError> {
        match self.waiting {
            Some((first, count)) => Err(BridgeError::WaitingForNodeId { first, count }),
            None => Ok(()),
        }
    }
}
