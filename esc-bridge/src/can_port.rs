//! A SocketCAN interface opened for a run, with every frame written to a
//! `candump -L` log when one is asked for (`--can-log`).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::link::{CanBus, LinkError, LoggedBus};
use crate::socketcan_bus::SocketCanBus;

/// Why the port did not open.
#[derive(Debug, thiserror::Error)]
pub enum CanPortError {
    /// The interface itself.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The log file could not be created.
    #[error("cannot create --can-log {}: {source}", path.display())]
    Log {
        /// The log's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The socket, logged or not.
pub enum CanPort {
    /// Frames go straight to the socket.
    Plain(SocketCanBus),
    /// Every frame sent and received is also logged, stamped with the wall
    /// clock (candump's time base, so the log lines up with a capture).
    Logged {
        /// The logging bus.
        bus: LoggedBus<SocketCanBus, BufWriter<File>, fn() -> f64>,
        /// Where the log goes.
        path: PathBuf,
    },
}

fn wall_clock_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |since| since.as_secs_f64())
}

impl CanPort {
    /// Opens `interface`, and creates the log file (before the rig starts,
    /// so a path that cannot be written is refused up front).
    pub fn open(interface: &str, can_log: Option<&Path>) -> Result<Self, CanPortError> {
        let bus = SocketCanBus::open(interface)?;
        let Some(path) = can_log else {
            return Ok(Self::Plain(bus));
        };
        let file = File::create(path).map_err(|source| CanPortError::Log {
            path: path.to_path_buf(),
            source,
        })?;
        let clock: fn() -> f64 = wall_clock_s;
        Ok(Self::Logged {
            bus: LoggedBus::new(bus, BufWriter::new(file), clock),
            path: path.to_path_buf(),
        })
    }

    /// The bus to send and receive on.
    pub fn bus(&mut self) -> &mut dyn CanBus {
        match self {
            Self::Plain(bus) => bus,
            Self::Logged { bus, .. } => bus,
        }
    }

    /// Flushes the log: the error of a log that lost frames (a warning for
    /// the caller, not a failure of the run), with its path.
    pub fn finish_log(&mut self) -> Option<(&Path, std::io::Error)> {
        if let Self::Logged { bus, path } = self
            && let Some(error) = bus.log_error.take().or(bus.flush().err())
        {
            return Some((path.as_path(), error));
        }
        None
    }
}
