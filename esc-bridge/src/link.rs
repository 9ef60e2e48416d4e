//! CAN I/O behind a small trait, so the bridge and the ESC emulator run the
//! same code over SocketCAN (`socketcan_bus`, the only file that imports
//! the `socketcan` crate) and over the in-process [`LoopbackBus`] of the
//! unit tests.
//!
//! DroneCAN uses extended (29-bit) data frames only. Anything else the bus
//! delivers — standard-id, remote and error frames — is handed up as
//! [`Received::Foreign`] so the caller counts it instead of the backend
//! silently dropping it.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::Write;
use std::rc::Rc;
use std::time::Duration;

use crate::dronecan::CanFrame;

/// What a CAN backend can fail with.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A socket call failed: opening or configuring the socket, sending,
    /// receiving or waiting.
    #[error("CAN interface {interface}: {what}: {source}")]
    Io {
        /// The interface, e.g. `can0`.
        interface: String,
        /// What was being done, e.g. `cannot send a frame`.
        what: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The kernel's transmit queue stayed full (`ENOBUFS`/`EAGAIN`) for the
    /// whole retry window: the controller cannot get frames onto the bus.
    #[error(
        "CAN interface {interface}: transmit queue full for {waited_us} µs (bus off or no ACK?)"
    )]
    TransmitQueueFull {
        /// The interface.
        interface: String,
        /// How long the send retried, µs.
        waited_us: u64,
    },
    /// The interface is down (`ENETDOWN`): taken down by someone, or its
    /// driver stopped it.
    #[error(
        "CAN interface {interface} is down ({what}): bring it back up (`ip link set {interface} up`); on a real controller also check `ip -details link show {interface}` for BUS-OFF and its restart-ms"
    )]
    InterfaceDown {
        /// The interface.
        interface: String,
        /// What was being done, e.g. `cannot send a frame`.
        what: &'static str,
    },
    /// The other end of the link went away. No backend in this crate
    /// returns it at present.
    #[error("CAN peer disconnected")]
    Disconnected,
}

/// A frame that is not a DroneCAN frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForeignFrame {
    /// An 11-bit identifier data frame.
    StandardId(u16),
    /// A remote-transmission request.
    Remote(u32),
    /// A controller error frame (`CAN_ERR_FLAG`): its classes and details.
    Error(crate::can_error::ErrorFrame),
    /// A CAN FD frame, with its identifier (flags masked off).
    Fd(u32),
    /// A frame the backend could not represent (id or length out of range).
    Invalid(u32),
}

/// One frame from the bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Received {
    /// An extended (29-bit) data frame, the only kind DroneCAN uses.
    Frame(CanFrame),
    /// Anything else the bus delivered, for the caller to count.
    Foreign(ForeignFrame),
}

/// A CAN interface as the bridge and the emulator see it.
pub trait CanBus {
    /// Name of the interface (for messages and `candump` logs).
    fn interface(&self) -> &str;
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), LinkError>;
    /// The next received frame, waiting at most `timeout` (zero: do not
    /// wait). `None` when nothing arrived in time.
    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, LinkError>;
    /// Frames lost because the receive queue was full, cumulative since the
    /// bus was opened, as known at the last receive (SocketCAN reports the
    /// count with the first frame queued after a drop).
    fn rx_overflow_frames(&self) -> u64;
}

/// A borrowed bus is a bus: the bridge lends its socket to the bring-up's
/// node ([`crate::bus_node::BusNode`]) and takes it back for the run.
impl<B: CanBus + ?Sized> CanBus for &mut B {
    fn interface(&self) -> &str {
        (**self).interface()
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), LinkError> {
        (**self).send(frame)
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, LinkError> {
        (**self).receive(timeout)
    }

    fn rx_overflow_frames(&self) -> u64 {
        (**self).rx_overflow_frames()
    }
}

type Queue = Rc<RefCell<VecDeque<Received>>>;

/// An in-process bus end: what one end sends, the other receives, in
/// order. Single-threaded (tests drive both ends in turn), so a receive
/// never waits: it returns what is queued.
pub struct LoopbackBus {
    name: String,
    incoming: Queue,
    outgoing: Queue,
}

impl LoopbackBus {
    /// Two connected ends.
    pub fn pair() -> (Self, Self) {
        let a: Queue = Rc::default();
        let b: Queue = Rc::default();
        (
            Self {
                name: "loop0".into(),
                incoming: a.clone(),
                outgoing: b.clone(),
            },
            Self {
                name: "loop0".into(),
                incoming: b,
                outgoing: a,
            },
        )
    }

    /// Puts a frame on the wire towards the other end as if a third node
    /// had sent it (tests inject garbage this way).
    pub fn inject_towards_peer(&self, received: Received) {
        self.outgoing.borrow_mut().push_back(received);
    }

    /// Frames waiting for this end.
    pub fn pending(&self) -> usize {
        self.incoming.borrow().len()
    }
}

impl CanBus for LoopbackBus {
    fn interface(&self) -> &str {
        &self.name
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), LinkError> {
        self.outgoing
            .borrow_mut()
            .push_back(Received::Frame(*frame));
        Ok(())
    }

    fn receive(&mut self, _timeout: Duration) -> Result<Option<Received>, LinkError> {
        Ok(self.incoming.borrow_mut().pop_front())
    }

    /// The in-process queue is unbounded: it never drops.
    fn rx_overflow_frames(&self) -> u64 {
        0
    }
}

/// Writes every frame sent and received in `candump -L` format
/// (`(seconds.micros) iface ID#DATA`), the format `canplayer` replays and
/// `socketcan::dump::Reader` parses. Only DroneCAN (extended data) frames
/// are logged; foreign frames are counted by the caller instead. Frames the
/// kernel dropped on a full receive queue are marked where they were lost
/// by the line `candump -d` writes (`DROPCOUNT: dropped N CAN frames on
/// 'iface' socket (total drops M)`), so a gap in the log is never silent;
/// `canplayer` refuses such a line, as it does in candump's own logs.
pub struct CanLog<W: Write> {
    out: W,
    interface: String,
}

impl<W: Write> CanLog<W> {
    /// A log writing to `out`, naming `interface` on every line.
    pub fn new(out: W, interface: &str) -> Self {
        Self {
            out,
            interface: interface.to_string(),
        }
    }

    /// Appends one frame seen at wall time `timestamp_s` (Unix seconds).
    pub fn record(&mut self, timestamp_s: f64, frame: &CanFrame) -> std::io::Result<()> {
        writeln!(
            self.out,
            "{}",
            frame.to_candump_line(timestamp_s, &self.interface)
        )
    }

    /// Marks `dropped` frames lost just before the next frame logged,
    /// `total` since the socket opened (candump's `-d` line, which
    /// [`parse_drop_line`] reads).
    pub fn record_drops(&mut self, dropped: u64, total: u64) -> std::io::Result<()> {
        let plural = if dropped == 1 { "" } else { "s" };
        writeln!(
            self.out,
            "{DROP_LINE_PREFIX}{dropped} CAN frame{plural} on '{}' socket (total drops {total})",
            self.interface
        )
    }

    /// Flushes the writer.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// How a `candump -d` drop line (and [`CanLog::record_drops`]'s) begins.
const DROP_LINE_PREFIX: &str = "DROPCOUNT: dropped ";

/// The frames a `candump -L` log's drop line says were lost (`DROPCOUNT:
/// dropped N CAN frames on …`): `None` for any other line, `Some(None)` for
/// a drop line without a count.
pub fn parse_drop_line(line: &str) -> Option<Option<u64>> {
    let rest = line.strip_prefix(DROP_LINE_PREFIX)?;
    Some(
        rest.split_whitespace()
            .next()
            .and_then(|count| count.parse().ok()),
    )
}

/// A bus that also logs every frame through a [`CanLog`]. The clock is
/// passed in so this stays free of wall-clock reads in tests.
pub struct LoggedBus<B: CanBus, W: Write, C: FnMut() -> f64> {
    /// The bus frames go to and come from.
    pub bus: B,
    log: CanLog<W>,
    clock: C,
    /// The bus's drop counter as last written to the log.
    drops_logged: u64,
    /// First log write error (the run goes on; the caller reports it).
    pub log_error: Option<std::io::Error>,
}

impl<B: CanBus, W: Write, C: FnMut() -> f64> LoggedBus<B, W, C> {
    /// `bus`, logging to `out`; `clock` gives each frame's timestamp (Unix
    /// seconds).
    pub fn new(bus: B, out: W, clock: C) -> Self {
        let log = CanLog::new(out, bus.interface());
        Self {
            bus,
            log,
            clock,
            drops_logged: 0,
            log_error: None,
        }
    }

    /// Writes the receive-queue drops the bus reported since the last
    /// frame logged (the kernel reports them with the frame read after).
    fn log_drops(&mut self) {
        let total = self.bus.rx_overflow_frames();
        if total > self.drops_logged && self.log_error.is_none() {
            let dropped = total - self.drops_logged;
            self.drops_logged = total;
            if let Err(error) = self.log.record_drops(dropped, total) {
                self.log_error = Some(error);
            }
        }
    }

    fn log(&mut self, frame: &CanFrame) {
        if self.log_error.is_none() {
            let now = (self.clock)();
            if let Err(error) = self.log.record(now, frame) {
                self.log_error = Some(error);
            }
        }
    }

    /// Flushes the log.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.log.flush()
    }
}

impl<B: CanBus, W: Write, C: FnMut() -> f64> CanBus for LoggedBus<B, W, C> {
    fn interface(&self) -> &str {
        self.bus.interface()
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), LinkError> {
        self.bus.send(frame)?;
        self.log(frame);
        Ok(())
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, LinkError> {
        let received = self.bus.receive(timeout)?;
        self.log_drops();
        if let Some(Received::Frame(frame)) = &received {
            let frame = *frame;
            self.log(&frame);
        }
        Ok(received)
    }

    fn rx_overflow_frames(&self) -> u64 {
        self.bus.rx_overflow_frames()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_delivers_in_order_to_the_other_end_only() {
        let (mut a, mut b) = LoopbackBus::pair();
        let first = CanFrame::new(0x1F04_060A, &[1, 2, 0xC0]).expect("frame");
        let second = CanFrame::new(0x1F01_5514, &[0xC1]).expect("frame");
        a.send(&first).expect("send");
        a.send(&second).expect("send");
        assert_eq!(a.receive(Duration::ZERO).expect("rx"), None);
        assert_eq!(b.pending(), 2);
        assert_eq!(
            b.receive(Duration::ZERO).expect("rx"),
            Some(Received::Frame(first))
        );
        assert_eq!(
            b.receive(Duration::ZERO).expect("rx"),
            Some(Received::Frame(second))
        );
        assert_eq!(b.receive(Duration::ZERO).expect("rx"), None);
    }

    #[test]
    fn logged_bus_writes_candump_lines_for_both_directions() {
        let (a, mut b) = LoopbackBus::pair();
        let mut clock = 1_702_450_000.0;
        let mut logged = LoggedBus::new(a, Vec::new(), move || {
            clock += 0.001;
            clock
        });
        let frame = CanFrame::new(
            0x1F04_060A,
            &[0xE8, 0x0F, 0x40, 0x7B, 0x82, 0xE8, 0x0F, 0xC0],
        )
        .expect("frame");
        logged.send(&frame).expect("send");
        let reply = CanFrame::new(0x1F01_5514, &[0x7B, 0, 0, 0, 0, 0, 0, 0xC0]).expect("frame");
        b.send(&reply).expect("send");
        assert!(logged.receive(Duration::ZERO).expect("rx").is_some());
        let text = String::from_utf8(logged.log.out.clone()).expect("utf8");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                "(1702450000.001000) loop0 1F04060A#E80F407B82E80FC0",
                "(1702450000.002000) loop0 1F015514#7B000000000000C0",
            ]
        );
    }

    /// A loopback end whose kernel "dropped" `dropped` frames so far.
    struct DroppingBus {
        inner: LoopbackBus,
        dropped: Rc<RefCell<u64>>,
    }

    impl CanBus for DroppingBus {
        fn interface(&self) -> &str {
            self.inner.interface()
        }
        fn send(&mut self, frame: &CanFrame) -> Result<(), LinkError> {
            self.inner.send(frame)
        }
        fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, LinkError> {
            self.inner.receive(timeout)
        }
        fn rx_overflow_frames(&self) -> u64 {
            *self.dropped.borrow()
        }
    }

    #[test]
    fn logged_bus_marks_receive_queue_drops_where_they_were_reported() {
        let (a, mut b) = LoopbackBus::pair();
        let dropped = Rc::new(RefCell::new(0));
        let bus = DroppingBus {
            inner: a,
            dropped: dropped.clone(),
        };
        let mut logged = LoggedBus::new(bus, Vec::new(), || 1_702_450_000.5);
        let frame = CanFrame::new(0x1F01_5514, &[0x7B, 0xC0]).expect("frame");
        for total in [0, 3, 3, 4] {
            *dropped.borrow_mut() = total;
            b.send(&frame).expect("send");
            assert!(logged.receive(Duration::ZERO).expect("rx").is_some());
        }
        let text = String::from_utf8(logged.log.out.clone()).expect("utf8");
        let lines: Vec<&str> = text.lines().collect();
        let frame_line = "(1702450000.500000) loop0 1F015514#7BC0";
        assert_eq!(
            lines,
            [
                frame_line,
                "DROPCOUNT: dropped 3 CAN frames on 'loop0' socket (total drops 3)",
                frame_line,
                frame_line,
                "DROPCOUNT: dropped 1 CAN frame on 'loop0' socket (total drops 4)",
                frame_line,
            ]
        );
        let drops: Vec<Option<Option<u64>>> =
            lines.iter().map(|line| parse_drop_line(line)).collect();
        assert_eq!(
            drops,
            [None, Some(Some(3)), None, None, Some(Some(1)), None]
        );
        assert_eq!(parse_drop_line("DROPCOUNT: dropped many"), Some(None));
    }
}
