//! The SocketCAN backend: the only file that imports the `socketcan` crate.
//!
//! A raw CAN socket bound to one interface (`can0` on the bench, `vcan0`
//! in tests). Error frames are enabled so bus errors reach the bridge's
//! counters, and CAN FD frames so that a mixed bus's FD traffic is counted
//! as such instead of being dropped by the kernel unseen; the socket does
//! not receive its own frames (a node on a real bus does not either).
//! Frames are read with `recvmsg` so the kernel's receive-queue drop
//! counter (`SO_RXQ_OVFL`) comes with them: a bridge that falls behind the
//! bus is counted, not mistaken for a bad sender.

use std::io::ErrorKind;
use std::time::{Duration, Instant};

use std::os::fd::AsRawFd;

use socketcan::{
    CanFrame as SocketFrame, CanSocket, EmbeddedFrame, ExtendedId, Socket, SocketOptions,
};

use crate::can_error::ErrorFrame;
use crate::dronecan::CanFrame;
use crate::link::{CanBus, ForeignFrame, LinkError, Received};

/// How long a send retries while the kernel's transmit queue is full
/// (`ENOBUFS`): longer than one frame time at 125 kbit/s, shorter than a tick.
const SEND_RETRY_WINDOW: Duration = Duration::from_micros(500);

/// Room for the `SO_RXQ_OVFL` control message (16-byte header + u32, padded).
const CONTROL_BYTES: usize = 64;

/// The `recvmsg` control buffer, aligned as `struct cmsghdr` requires.
#[repr(C, align(8))]
struct ControlBuffer([u8; CONTROL_BYTES]);

/// What a bus-off's error adds, from the interface's settings: with
/// `restart-ms` 0 a bus-off interface stays off until restarted by hand.
/// Nothing for a virtual interface, or one whose state cannot be read.
pub fn bus_off_hint(interface: &str) -> Option<String> {
    match interface_state(interface) {
        Ok(state) if state.restart_ms == Some(0) => Some(format!(
            "; bus-off recovery is off (restart-ms 0): {interface} stays off until `sudo ip link set {interface} type can restart-ms 100`"
        )),
        _ => None,
    }
}

/// A raw CAN socket bound to one interface, with error frames on and own
/// frames off (see the module docs).
pub struct SocketCanBus {
    socket: CanSocket,
    interface: String,
    /// The kernel's drop counter as last reported with a received frame.
    rx_overflow_frames: u64,
}

impl SocketCanBus {
    /// Opens a raw socket on `interface`.
    pub fn open(interface: &str) -> Result<Self, LinkError> {
        let io = |what: &'static str| {
            let interface = interface.to_string();
            move |source| LinkError::Io {
                interface,
                what,
                source,
            }
        };
        let socket = CanSocket::open(interface).map_err(io(
            "cannot open a raw CAN socket (no such interface, interface down, or no CAN support in this kernel)",
        ))?;
        socket
            .set_error_filter_accept_all()
            .map_err(io("cannot enable error frames"))?;
        socket
            .set_recv_own_msgs(false)
            .map_err(io("cannot disable receiving own frames"))?;
        socket
            .set_nonblocking(true)
            .map_err(io("cannot make the socket non-blocking"))?;
        enable_option(&socket, libc::SOL_SOCKET, libc::SO_RXQ_OVFL)
            .map_err(io("cannot enable receive-overflow reporting (SO_RXQ_OVFL)"))?;
        // Sending stays classic CAN; FD frames are only received, to count.
        enable_option(&socket, libc::SOL_CAN_RAW, libc::CAN_RAW_FD_FRAMES).map_err(io(
            "cannot enable receiving CAN FD frames (CAN_RAW_FD_FRAMES)",
        ))?;
        Ok(Self {
            socket,
            interface: interface.to_string(),
            rx_overflow_frames: 0,
        })
    }

    fn io_error(&self, what: &'static str, source: std::io::Error) -> LinkError {
        if source.raw_os_error() == Some(libc::ENETDOWN) {
            return LinkError::InterfaceDown {
                interface: self.interface.clone(),
                what,
            };
        }
        LinkError::Io {
            interface: self.interface.clone(),
            what,
            source,
        }
    }

    /// One frame if one is queued, never waiting. Reads with `recvmsg` (not
    /// the crate's `read_frame`) to get the `SO_RXQ_OVFL` ancillary data: the
    /// kernel's count of frames dropped on this socket's full receive queue.
    fn read_one(&mut self) -> Result<Option<Received>, std::io::Error> {
        // SAFETY: `canfd_frame` is plain old data; all-zero is a valid value.
        // A classic frame fills its first `CAN_MTU` bytes, laid out as
        // `can_frame` (the kernel's own guarantee).
        let mut frame: libc::canfd_frame = unsafe { std::mem::zeroed() };
        let mut iov = libc::iovec {
            iov_base: (&raw mut frame).cast(),
            iov_len: libc::CANFD_MTU,
        };
        let mut control = ControlBuffer([0; CONTROL_BYTES]);
        // SAFETY: plain old data; the pointers are filled in below.
        let mut message: libc::msghdr = unsafe { std::mem::zeroed() };
        message.msg_iov = &raw mut iov;
        message.msg_iovlen = 1;
        message.msg_control = control.0.as_mut_ptr().cast();
        message.msg_controllen = CONTROL_BYTES as _;
        // SAFETY: `message` points at `iov` (one `can_frame`) and `control`,
        // both alive and exclusively borrowed for the call.
        let read = unsafe {
            libc::recvmsg(
                self.socket.as_raw_fd(),
                &raw mut message,
                libc::MSG_DONTWAIT,
            )
        };
        if read < 0 {
            let error = std::io::Error::last_os_error();
            return match error.kind() {
                ErrorKind::WouldBlock | ErrorKind::Interrupted => Ok(None),
                _ => Err(error),
            };
        }
        // SAFETY: the kernel filled `message`'s control buffer; the CMSG
        // macros walk it within `msg_controllen`.
        let mut header = unsafe { libc::CMSG_FIRSTHDR(&raw const message) };
        while !header.is_null() {
            // SAFETY: non-null headers returned by CMSG_FIRSTHDR/NXTHDR lie
            // inside the control buffer.
            let (level, kind) = unsafe { ((*header).cmsg_level, (*header).cmsg_type) };
            if level == libc::SOL_SOCKET && kind == libc::SO_RXQ_OVFL {
                // SAFETY: SO_RXQ_OVFL carries one u32 (the socket's drop
                // counter); the buffer is not necessarily u32-aligned there.
                let dropped = unsafe { libc::CMSG_DATA(header).cast::<u32>().read_unaligned() };
                self.rx_overflow_frames = u64::from(dropped);
            }
            // SAFETY: as above.
            header = unsafe { libc::CMSG_NXTHDR(&raw const message, header) };
        }
        Ok(Some(match read as usize {
            libc::CAN_MTU => convert(frame.can_id, frame.len, &frame.data),
            libc::CANFD_MTU => {
                Received::Foreign(ForeignFrame::Fd(frame.can_id & libc::CAN_EFF_MASK))
            }
            // Nothing else is delivered on a raw socket without CAN XL.
            _ => Received::Foreign(ForeignFrame::Invalid(frame.can_id)),
        }))
    }

    /// Waits until a frame is queued or `timeout` passed.
    fn wait_readable(&self, timeout: Duration) -> Result<(), std::io::Error> {
        let mut poll = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let timeout = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd and a valid timespec, no signal mask.
        let ready = unsafe { libc::ppoll(&raw mut poll, 1, &raw const timeout, std::ptr::null()) };
        if ready < 0 {
            let error = std::io::Error::last_os_error();
            if error.kind() != ErrorKind::Interrupted {
                return Err(error);
            }
        }
        Ok(())
    }
}

/// Sets an integer socket option to 1.
fn enable_option(
    socket: &CanSocket,
    level: libc::c_int,
    option: libc::c_int,
) -> Result<(), std::io::Error> {
    let enable: libc::c_int = 1;
    // SAFETY: a valid socket and an int option value of the right size.
    let status = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            level,
            option,
            (&raw const enable).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if status == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Maps a classic frame (the kernel's `struct can_frame`: its id word,
/// length and data) to what the bridge handles.
fn convert(id_word: u32, len: u8, data: &[u8]) -> Received {
    if id_word & libc::CAN_ERR_FLAG != 0 {
        let mut details = [0; 8];
        for (detail, byte) in details.iter_mut().zip(data) {
            *detail = *byte;
        }
        return Received::Foreign(ForeignFrame::Error(ErrorFrame {
            classes: id_word & libc::CAN_ERR_MASK,
            data: details,
        }));
    }
    let extended = id_word & libc::CAN_EFF_FLAG != 0;
    let id = id_word
        & if extended {
            libc::CAN_EFF_MASK
        } else {
            libc::CAN_SFF_MASK
        };
    if id_word & libc::CAN_RTR_FLAG != 0 {
        return Received::Foreign(ForeignFrame::Remote(id));
    }
    if !extended {
        // An 11-bit id fits in u16 (masked above).
        return Received::Foreign(ForeignFrame::StandardId(id as u16));
    }
    // A classic frame's data is at most 8 bytes whatever the buffer holds.
    match data.get(..usize::from(len)).filter(|data| data.len() <= 8) {
        Some(data) => match CanFrame::new(id, data) {
            Ok(frame) => Received::Frame(frame),
            Err(_) => Received::Foreign(ForeignFrame::Invalid(id)),
        },
        // A length code above 8: never trust the kernel's peer blindly.
        None => Received::Foreign(ForeignFrame::Invalid(id)),
    }
}

impl CanBus for SocketCanBus {
    fn interface(&self) -> &str {
        &self.interface
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), LinkError> {
        let id = ExtendedId::new(frame.id()).ok_or_else(|| {
            self.io_error(
                "frame id exceeds 29 bits",
                std::io::Error::from(ErrorKind::InvalidInput),
            )
        })?;
        let out = SocketFrame::new(id, frame.data()).ok_or_else(|| {
            self.io_error(
                "frame data exceeds 8 bytes",
                std::io::Error::from(ErrorKind::InvalidInput),
            )
        })?;
        let started = Instant::now();
        loop {
            match self.socket.write_frame(&out) {
                Ok(()) => return Ok(()),
                // ENOBUFS (queue full) and EAGAIN: the controller is busy;
                // retry briefly, then report instead of blocking the tick.
                Err(error)
                    if error.raw_os_error() == Some(libc::ENOBUFS)
                        || error.kind() == ErrorKind::WouldBlock
                        || error.kind() == ErrorKind::Interrupted =>
                {
                    if started.elapsed() > SEND_RETRY_WINDOW {
                        return Err(LinkError::TransmitQueueFull {
                            interface: self.interface.clone(),
                            waited_us: started.elapsed().as_micros() as u64,
                        });
                    }
                    std::thread::yield_now();
                }
                Err(error) => return Err(self.io_error("cannot send a frame", error)),
            }
        }
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, LinkError> {
        if let Some(received) = self
            .read_one()
            .map_err(|error| self.io_error("cannot receive a frame", error))?
        {
            return Ok(Some(received));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        // Nothing queued: wait in the kernel for at most `timeout`.
        self.wait_readable(timeout)
            .map_err(|error| self.io_error("cannot wait for a frame", error))?;
        self.read_one()
            .map_err(|error| self.io_error("cannot receive a frame", error))
    }

    fn rx_overflow_frames(&self) -> u64 {
        self.rx_overflow_frames
    }
}

/// What the kernel reports about a CAN interface (netlink).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct InterfaceState {
    /// The interface is up.
    pub up: bool,
    /// Controller state: `error-active`, `error-warning`, `error-passive`,
    /// `bus-off`, `stopped` or `sleeping`; none for a virtual interface
    /// (vcan reports none).
    pub state: Option<&'static str>,
    /// Nominal bit rate, bit/s; none for a virtual interface.
    pub bitrate: Option<u32>,
    /// Automatic restart after bus-off, ms; 0 means off (a bus-off
    /// controller then stays off until someone restarts it).
    pub restart_ms: Option<u32>,
    /// Transmit and receive error counters, when the driver reports them.
    pub error_counters: Option<(u16, u16)>,
}

/// Reads `interface`'s state from the kernel.
pub fn interface_state(interface: &str) -> Result<InterfaceState, LinkError> {
    let failed = |what: &'static str, error: String| LinkError::Io {
        interface: interface.to_string(),
        what,
        source: std::io::Error::other(error),
    };
    let details = socketcan::CanInterface::open(interface)
        .map_err(|error| failed("no such interface", error.to_string()))?
        .details()
        .map_err(|error| failed("cannot read its state over netlink", error.to_string()))?;
    let can = details.can;
    Ok(InterfaceState {
        up: details.is_up,
        state: can.state.map(|state| match state {
            socketcan::nl::CanState::ErrorActive => "error-active",
            socketcan::nl::CanState::ErrorWarning => "error-warning",
            socketcan::nl::CanState::ErrorPassive => "error-passive",
            socketcan::nl::CanState::BusOff => "bus-off",
            socketcan::nl::CanState::Stopped => "stopped",
            socketcan::nl::CanState::Sleeping => "sleeping",
        }),
        bitrate: can
            .bit_timing
            .map(|timing| timing.bitrate)
            .filter(|&bitrate| bitrate > 0),
        restart_ms: can.restart_ms,
        error_counters: can
            .berr_counter
            .map(|counter| (counter.txerr, counter.rxerr)),
    })
}
