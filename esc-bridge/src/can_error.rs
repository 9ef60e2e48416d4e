//! CAN controller error frames, decoded: what SocketCAN reports when the
//! bus itself is in trouble (bus-off, error-passive, no ACK, protocol
//! violations, a broken wire), in words a bench user can act on.
//!
//! SocketCAN delivers them as frames with `CAN_ERR_FLAG` set in the id:
//! the id's low bits are the error classes, the 8 data bytes the details
//! (Linux `include/uapi/linux/can/error.h`, whose values are written out
//! here). Pure: bytes in, a report out.

/// Error classes, in the id (`CAN_ERR_*`).
mod class {
    pub const TX_TIMEOUT: u32 = 0x001;
    pub const LOST_ARBITRATION: u32 = 0x002;
    pub const CONTROLLER: u32 = 0x004;
    pub const PROTOCOL: u32 = 0x008;
    pub const TRANSCEIVER: u32 = 0x010;
    pub const NO_ACK: u32 = 0x020;
    pub const BUS_OFF: u32 = 0x040;
    pub const BUS_ERROR: u32 = 0x080;
    pub const RESTARTED: u32 = 0x100;
    pub const COUNTERS: u32 = 0x200;
}

/// Controller status bits, data[1] (`CAN_ERR_CRTL_*`).
mod controller {
    pub const RX_OVERFLOW: u8 = 0x01;
    pub const TX_OVERFLOW: u8 = 0x02;
    pub const RX_WARNING: u8 = 0x04;
    pub const TX_WARNING: u8 = 0x08;
    pub const RX_PASSIVE: u8 = 0x10;
    pub const TX_PASSIVE: u8 = 0x20;
    pub const ACTIVE: u8 = 0x40;
}

/// Protocol violation kinds, data[2] (`CAN_ERR_PROT_*`).
const PROTOCOL_KINDS: [(u8, &str); 8] = [
    (0x01, "bit error"),
    (0x02, "form error"),
    (0x04, "stuff error"),
    (0x08, "could not send a dominant bit"),
    (0x10, "could not send a recessive bit"),
    (0x20, "bus overload"),
    (0x40, "active error announcement"),
    (0x80, "on transmission"),
];

/// Transceiver status, data[4] (`CAN_ERR_TRX_*`).
const TRANSCEIVER: [(u8, &str); 9] = [
    (0x04, "CAN-H wire missing"),
    (0x05, "CAN-H shorted to battery"),
    (0x06, "CAN-H shorted to VCC"),
    (0x07, "CAN-H shorted to ground"),
    (0x40, "CAN-L wire missing"),
    (0x50, "CAN-L shorted to battery"),
    (0x60, "CAN-L shorted to VCC"),
    (0x70, "CAN-L shorted to ground"),
    (0x80, "CAN-L shorted to CAN-H"),
];

/// One error frame as the socket delivered it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ErrorFrame {
    /// The error class bits (the id without `CAN_ERR_FLAG`).
    pub classes: u32,
    /// The detail bytes.
    pub data: [u8; 8],
}

/// How bad the bus is, worst first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// The controller left the bus: nothing is sent or received until it
    /// is restarted (automatically with `restart-ms`).
    BusOff,
    /// Frames are not acknowledged, or the wiring is broken: the ESCs do not
    /// hear us.
    NotHeard,
    /// Error-passive or warning level, protocol errors: the bus works, with
    /// errors.
    Degraded,
    /// Nothing wrong now (back to error-active, restarted).
    Recovered,
}

/// What an error frame means.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ErrorReport {
    /// The worst condition in it.
    pub severity: Severity,
    /// Each condition, readable, with its likely cause.
    pub conditions: Vec<&'static str>,
    /// Protocol violations and transceiver faults, readable.
    pub details: Vec<String>,
    /// Transmit and receive error counters, when reported.
    pub counters: Option<(u8, u8)>,
}

impl std::fmt::Display for ErrorReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.conditions.join("; "))?;
        if !self.details.is_empty() {
            write!(f, " ({})", self.details.join(", "))?;
        }
        if let Some((tx, rx)) = self.counters {
            write!(f, " [error counters tx {tx}, rx {rx}]")?;
        }
        Ok(())
    }
}

impl ErrorFrame {
    /// The report of this frame.
    pub fn decode(&self) -> ErrorReport {
        let classes = self.classes;
        let mut conditions = Vec::new();
        let mut details = Vec::new();
        let mut severity = Severity::Recovered;
        let mut worst = |level: Severity| severity = severity.min(level);
        if classes & class::BUS_OFF != 0 {
            worst(Severity::BusOff);
            conditions.push(
                "bus-off: the controller saw too many errors and left the bus (wiring, termination, a bitrate that differs from the ESCs')",
            );
        }
        if classes & class::NO_ACK != 0 {
            worst(Severity::NotHeard);
            conditions.push(
                "no ACK: no other node acknowledged our frame (ESCs unpowered or not connected, or a different bitrate)",
            );
        }
        if classes & class::TRANSCEIVER != 0 {
            worst(Severity::NotHeard);
            conditions.push("transceiver fault");
            let code = self.data[4];
            match TRANSCEIVER.iter().find(|(value, _)| *value == code) {
                Some((_, text)) => details.push((*text).to_string()),
                None => details.push(format!("transceiver status 0x{code:02x}")),
            }
        }
        if classes & class::CONTROLLER != 0 {
            let status = self.data[1];
            if status & (controller::TX_PASSIVE | controller::RX_PASSIVE) != 0 {
                worst(Severity::Degraded);
                conditions.push(
                    "error-passive: an error counter passed 127 (a noisy or badly terminated bus)",
                );
            } else if status & (controller::TX_WARNING | controller::RX_WARNING) != 0 {
                worst(Severity::Degraded);
                conditions.push("error warning: an error counter passed 96");
            }
            if status & (controller::RX_OVERFLOW | controller::TX_OVERFLOW) != 0 {
                worst(Severity::Degraded);
                conditions.push("the controller's own buffer overflowed");
            }
            if status & controller::ACTIVE != 0 {
                conditions.push("back to error-active");
            }
        }
        if classes & class::PROTOCOL != 0 {
            worst(Severity::Degraded);
            conditions.push("protocol violation");
            let kinds: Vec<&str> = PROTOCOL_KINDS
                .iter()
                .filter(|(bit, _)| self.data[2] & bit != 0)
                .map(|(_, text)| *text)
                .collect();
            if !kinds.is_empty() {
                details.push(kinds.join(" "));
            }
        }
        if classes & class::BUS_ERROR != 0 {
            worst(Severity::Degraded);
            conditions.push("bus error");
        }
        if classes & class::LOST_ARBITRATION != 0 {
            worst(Severity::Degraded);
            conditions.push("arbitration lost");
        }
        if classes & class::TX_TIMEOUT != 0 {
            worst(Severity::Degraded);
            conditions.push("transmit timeout");
        }
        if classes & class::RESTARTED != 0 {
            conditions.push("controller restarted after bus-off");
        }
        if conditions.is_empty() {
            worst(Severity::Degraded);
            conditions.push("unspecified controller error");
        }
        let counters = (classes & class::COUNTERS != 0).then_some((self.data[6], self.data[7]));
        ErrorReport {
            severity,
            conditions,
            details,
            counters,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(classes: u32, data: [u8; 8]) -> ErrorReport {
        ErrorFrame { classes, data }.decode()
    }

    #[test]
    fn bus_off_is_the_worst_and_says_why() {
        let report = frame(0x040 | 0x004, [0, 0x20, 0, 0, 0, 0, 0, 0]);
        assert_eq!(report.severity, Severity::BusOff);
        let text = report.to_string();
        assert!(text.starts_with("bus-off: the controller"), "{text}");
        assert!(text.contains("error-passive"), "{text}");
    }

    #[test]
    fn no_ack_and_a_broken_wire_mean_the_escs_do_not_hear_us() {
        let report = frame(0x020, [0; 8]);
        assert_eq!(report.severity, Severity::NotHeard);
        assert!(report.to_string().starts_with("no ACK"));
        let report = frame(0x010, [0, 0, 0, 0, 0x04, 0, 0, 0]);
        assert_eq!(report.severity, Severity::NotHeard);
        assert_eq!(report.to_string(), "transceiver fault (CAN-H wire missing)");
    }

    #[test]
    fn protocol_details_and_counters_are_named() {
        // A stuff error on transmission, counters tx 130, rx 4 (the kernel
        // sets CAN_ERR_CNT with them).
        let report = frame(0x008 | 0x200, [0, 0, 0x84, 0, 0, 0, 130, 4]);
        assert_eq!(report.severity, Severity::Degraded);
        assert_eq!(
            report.to_string(),
            "protocol violation (stuff error on transmission) [error counters tx 130, rx 4]"
        );
        let report = frame(0x004, [0, 0x40, 0, 0, 0, 0, 0, 0]);
        assert_eq!(report.severity, Severity::Recovered);
        assert_eq!(report.to_string(), "back to error-active");
        assert_eq!(frame(0, [0; 8]).to_string(), "unspecified controller error");
    }
}
