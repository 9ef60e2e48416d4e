//! iceoryx2 plumbing shared by the rig's processes and the launcher.
//!
//! Every rig instance lives under its own iceoryx2 prefix `rig_<id>.`, so
//! rigs with different ids never share a segment, a service or a node
//! registry. Every service is opened with the same quality-of-service limits
//! from this one module (`open_or_create`), so whichever process comes first
//! creates it with the final limits and the others' opens always match.
//!
//! Data services keep one sample per tick for a window of ticks, enough for
//! the launcher's recorder, which trails the tick chain by at most
//! [`RECORD_WINDOW_TICKS`]; chain consumers drain their queue every tick.
//! Each process has one event "inbox" that every producer of its inputs
//! notifies, so a process blocks on one listener whatever its fan-in.
//!
//! Every failure is an [`IpcError`] naming the operation and the node,
//! service or peer, with iceoryx2's error as its source.

use core::time::Duration;
use std::os::unix::ffi::OsStrExt as _;

use iceoryx2::node::{NodeCleanupFailure, NodeState};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rig_msgs::{ProcessRole, services};

mod error;

pub use error::{InvalidRigId, IpcError, RigService};

/// The iceoryx2 service flavour of the rig: shared memory between processes.
pub type Transport = ipc::Service;

/// How far the plant may run ahead of the recorder in lockstep, ticks.
pub const RECORD_WINDOW_TICKS: u64 = 1024;

/// Queue depth of every data service's subscribers: the recorder's window
/// plus slack for the one tick a producer may be ahead of the plant.
pub const SUBSCRIBER_BUFFER: usize = RECORD_WINDOW_TICKS as usize + 8;

/// Queue depth requested by chain consumers. They drain every tick; the
/// depth only matters in realtime, where it rides out a consumer stall of
/// this many ticks without dropping samples.
pub const CHAIN_BUFFER: usize = 32;

/// Where POSIX shared memory (`shm_open`, and so iceoryx2's segments)
/// lives on Linux.
pub const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// The room one rig's segments need in [`SHARED_MEMORY_DIR`], bytes: the
/// 15.5 MiB the four processes and the launcher create with the window
/// above, and half as much again in reserve (tests/tests/resources.rs holds
/// a running rig's segments to two thirds of this). iceoryx2 sizes a
/// segment at creation without backing its pages; a page touched later
/// that tmpfs cannot back kills the process with SIGBUS, so the room is
/// checked before anything starts.
pub const SHARED_MEMORY_BYTES: u64 = 24 << 20;

/// Refuses to start a rig when [`SHARED_MEMORY_DIR`] has less than
/// [`SHARED_MEMORY_BYTES`] free.
pub fn check_shared_memory_space() -> Result<(), IpcError> {
    let path = std::path::PathBuf::from(SHARED_MEMORY_DIR);
    let free_bytes = free_bytes(&path).map_err(|source| IpcError::SharedMemorySpace {
        path: path.clone(),
        source,
    })?;
    if free_bytes < SHARED_MEMORY_BYTES {
        return Err(IpcError::SharedMemoryFull {
            path,
            free_bytes,
            needed_bytes: SHARED_MEMORY_BYTES,
        });
    }
    Ok(())
}

/// Bytes available to this (unprivileged or not) user on the file system
/// of `path`.
fn free_bytes(path: &std::path::Path) -> std::io::Result<u64> {
    let c_path = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|error| std::io::Error::new(std::io::ErrorKind::InvalidInput, error))?;
    // SAFETY: statvfs writes into the zeroed struct it is given; the path
    // is a valid NUL-terminated string.
    let mut stats: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c_path.as_ptr(), &mut stats) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(stats.f_bavail.saturating_mul(stats.f_frsize))
}

/// Checks a rig id: 1–32 characters from `a-z`, `0-9`, `_`, `-`, because it
/// becomes part of file names under `/dev/shm`.
pub fn validate_rig_id(rig_id: &str) -> Result<(), InvalidRigId> {
    let valid = !rig_id.is_empty()
        && rig_id.len() <= 32
        && rig_id
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-');
    if valid {
        Ok(())
    } else {
        Err(InvalidRigId {
            rig_id: rig_id.to_owned(),
        })
    }
}

/// The iceoryx2 prefix of a rig. It ends in `.`, which a rig id cannot
/// contain: with `_`, the prefix of rig `bench` (`rig_bench_`) would also
/// begin every name of rig `bench_1`, and cleaning one would touch the
/// other's files.
pub fn rig_prefix(rig_id: &str) -> String {
    format!("rig_{rig_id}.")
}

/// iceoryx2 configuration of rig `rig_id`.
pub fn rig_config(rig_id: &str) -> Result<Config, IpcError> {
    validate_rig_id(rig_id)?;
    let mut config = Config::default();
    let prefix = rig_prefix(rig_id);
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|source| IpcError::Prefix { prefix, source })?;
    Ok(config)
}

/// Removes what crashed processes of this rig left behind (nodes whose
/// owner died, e.g. after `kill -9`), so the next run starts clean.
/// Returns the number of dead nodes cleaned up.
pub fn cleanup_dead_nodes(config: &Config) -> Result<usize, IpcError> {
    let mut dead = Vec::new();
    Node::<Transport>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|source| IpcError::ListNodes { source })?;
    let count = dead.len();
    for view in dead {
        match view.try_remove_stale_resources() {
            // Another process cleaned it meanwhile.
            Ok(_) | Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp) => {}
            Err(source) => return Err(IpcError::CleanupDeadNode { source }),
        }
    }
    Ok(count)
}

/// Leaves nothing of rig `rig_id` behind once no process of it runs: the
/// nodes of processes that died (as [`cleanup_dead_nodes`]), then, if no
/// node of the rig is left, every file under the rig's prefix in
/// `/dev/shm` and iceoryx2's directories. Those are what iceoryx2 does not
/// remove itself: the domain's node counter (its global management
/// segment, world-writable) after every run, and a service that a process
/// killed while creating it left "in creation", which no later process can
/// open (`HangsInCreation`). Returns how many files went.
///
/// The launcher calls it holding the rig id's lock, before its first node
/// and after reaping every child: no other launcher can be using the domain
/// then, and a process started by hand on it has a live node, which keeps
/// everything in place.
pub fn remove_leftovers(rig_id: &str) -> Result<usize, IpcError> {
    let config = rig_config(rig_id)?;
    // Best effort: iceoryx2 cannot clean a node whose process died while
    // creating a service (it fails on the half-made service); the sweep
    // below removes it with the rest.
    let _ = cleanup_dead_nodes(&config);
    let mut in_use = 0;
    Node::<Transport>::list(&config, |state| {
        // Alive, or not known to be dead: keep everything.
        if !matches!(state, NodeState::Dead(_)) {
            in_use += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|source| IpcError::ListNodes { source })?;
    if in_use > 0 {
        return Ok(0);
    }
    let root = std::path::PathBuf::from(std::ffi::OsStr::from_bytes(
        config.global.root_path().as_bytes(),
    ));
    let prefix = rig_prefix(rig_id);
    let ours = |path: &std::path::Path| {
        path.file_name()
            .is_some_and(|name| name.as_bytes().starts_with(prefix.as_bytes()))
    };
    let entries = |folder: &std::path::Path| -> Vec<std::path::PathBuf> {
        std::fs::read_dir(folder)
            .map(|entries| entries.flatten().map(|entry| entry.path()).collect())
            .unwrap_or_default()
    };
    let mut doomed: Vec<std::path::PathBuf> = Vec::new();
    for folder in [
        std::path::PathBuf::from("/dev/shm"),
        root.clone(),
        root.join("services"),
    ] {
        doomed.extend(entries(&folder).into_iter().filter(|path| ours(path)));
    }
    // Beside its monitor files, a node's directory is named by its
    // number; it is the rig's when its files are.
    for node in entries(&root.join("nodes")) {
        if ours(&node) || (node.is_dir() && entries(&node).iter().any(|path| ours(path))) {
            doomed.push(node);
        }
    }
    let mut removed = 0;
    for path in doomed {
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match result {
            Ok(()) => removed += 1,
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(IpcError::RemoveLeftover { path, source }),
        }
    }
    Ok(removed)
}

/// Takes group and others' access away from every shared-memory file of
/// rig `rig_id` that grants it. iceoryx2 creates the domain's node counter
/// (its global management segment) readable and writable by everyone, so
/// that processes of any user can share a domain; a rig's processes are
/// all its launcher's user, and another user's process writing the counter
/// could make two nodes share an ID. Returns how many files it changed.
///
/// The launcher calls it once its node (the first of the run) exists.
pub fn restrict_to_owner(rig_id: &str) -> Result<usize, IpcError> {
    use std::os::unix::fs::PermissionsExt as _;
    let prefix = rig_prefix(rig_id);
    let mut changed = 0;
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Ok(0);
    };
    for entry in entries.flatten() {
        if !entry.file_name().as_bytes().starts_with(prefix.as_bytes()) {
            continue;
        }
        let path = entry.path();
        let Ok(metadata) = entry.metadata() else {
            continue;
        };
        let mode = metadata.permissions().mode();
        if mode & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & 0o700))
                .map_err(|source| IpcError::Restrict { path, source })?;
            changed += 1;
        }
    }
    Ok(changed)
}

/// One process's iceoryx2 node.
pub struct RigNode {
    node: Node<Transport>,
}

impl RigNode {
    /// Creates the node of `role` in rig `rig_id`. Signal handling is left
    /// to the process (the launcher decides how a run stops).
    pub fn new(rig_id: &str, role: ProcessRole) -> Result<Self, IpcError> {
        let config = rig_config(rig_id)?;
        let name =
            NodeName::new(role.name()).map_err(|source| IpcError::NodeName { role, source })?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .config(&config)
            .create::<Transport>()
            .map_err(|source| IpcError::CreateNode { role, source })?;
        Ok(Self { node })
    }

    /// The iceoryx2 node itself, for what this module does not wrap.
    pub fn node(&self) -> &Node<Transport> {
        &self.node
    }

    fn service_name(service: RigService, name: &str) -> Result<ServiceName, IpcError> {
        ServiceName::new(name).map_err(|source| IpcError::ServiceName { service, source })
    }

    fn pub_sub<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &'static str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Transport, T, ()>,
        IpcError,
    > {
        let service = RigService::Data(name);
        // Health has one publisher per process; everything else one.
        let publishers = if name == services::HEALTH { 8 } else { 2 };
        self.node
            .service_builder(&Self::service_name(service, name)?)
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(6)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|source| IpcError::OpenService { service, source })
    }

    /// A publisher on data service `name` (one of [`services`]).
    pub fn publisher<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &'static str,
    ) -> Result<Publisher<Transport, T, ()>, IpcError> {
        self.pub_sub::<T>(name)?
            .publisher_builder()
            .create()
            .map_err(|source| IpcError::CreatePublisher {
                service: RigService::Data(name),
                source,
            })
    }

    /// A subscriber on data service `name` (one of [`services`]) holding up
    /// to `buffer` samples.
    pub fn subscriber<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &'static str,
        buffer: usize,
    ) -> Result<Subscriber<Transport, T, ()>, IpcError> {
        self.pub_sub::<T>(name)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|source| IpcError::CreateSubscriber {
                service: RigService::Data(name),
                source,
            })
    }

    fn inbox_service(
        &self,
        role: ProcessRole,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Transport>, IpcError> {
        let service = RigService::Inbox(role);
        self.node
            .service_builder(&Self::service_name(service, &services::inbox(role))?)
            .event()
            .max_notifiers(8)
            .max_listeners(2)
            .max_nodes(8)
            .event_id_max_value(16)
            .open_or_create()
            .map_err(|source| IpcError::OpenEventService { service, source })
    }

    /// The listener on this process's own inbox.
    pub fn inbox(&self, role: ProcessRole) -> Result<Inbox, IpcError> {
        let listener = self
            .inbox_service(role)?
            .listener_builder()
            .create()
            .map_err(|source| IpcError::CreateListener {
                service: RigService::Inbox(role),
                source,
            })?;
        Ok(Inbox { listener, role })
    }

    /// A notifier that wakes `role`.
    pub fn waker(&self, role: ProcessRole) -> Result<Waker, IpcError> {
        let notifier = self
            .inbox_service(role)?
            .notifier_builder()
            .create()
            .map_err(|source| IpcError::CreateNotifier {
                service: RigService::Inbox(role),
                source,
            })?;
        Ok(Waker { notifier, role })
    }
}

/// The event a process blocks on.
pub struct Inbox {
    listener: Listener<Transport>,
    /// Whose inbox it is (for errors).
    role: ProcessRole,
}

impl Inbox {
    /// Blocks until notified or `timeout` passes, then consumes every
    /// pending notification (they coalesce; they are only a wake-up, the
    /// data is always read from the subscribers). Returns whether any
    /// notification had arrived.
    /// A signal (Ctrl-C) that interrupts the wait is a wake-up too: the
    /// caller checks its own stop conditions.
    ///
    /// iceoryx2 turns the timeout into a socket receive timeout truncated to
    /// whole µs, and a zero receive timeout means "forever" to the kernel, so
    /// a sub-µs timeout is a non-blocking check here. The kernel also rounds
    /// receive timeouts up to its clock tick (1–4 ms): use this for waits
    /// whose exact end does not matter, never for pacing.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let service = RigService::Inbox(self.role);
        if timeout < Duration::from_micros(1) {
            let drained = self
                .listener
                .try_wait(|_| {})
                .map_err(|source| IpcError::Drain { service, source })?;
            return Ok(drained > 0);
        }
        let woken = match self.listener.timed_wait(|_| {}, timeout) {
            Ok(count) => count,
            Err(ListenerWaitError::InterruptSignal) => return Ok(false),
            Err(source) => return Err(IpcError::Wait { service, source }),
        };
        let drained = self
            .listener
            .try_wait(|_| {})
            .map_err(|source| IpcError::Drain { service, source })?;
        Ok(woken + drained > 0)
    }
}

/// Wakes another process's inbox.
pub struct Waker {
    notifier: Notifier<Transport>,
    role: ProcessRole,
}

impl Waker {
    /// Notifies the process's inbox (the notification only wakes it; the
    /// data travels on the data services).
    pub fn wake(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|source| IpcError::Notify {
                peer: self.role,
                source,
            })
    }
}

/// Publishes a copy of `value` (the messages are small `Copy` structs; the
/// copy into the loaned slot is the only copy on the way). `what` names the
/// message in an error.
pub fn send<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    publisher: &Publisher<Transport, T, ()>,
    value: T,
    what: &'static str,
) -> Result<(), IpcError> {
    let sample = publisher
        .loan_uninit()
        .map_err(|source| IpcError::Loan { what, source })?;
    sample
        .write_payload(value)
        .send()
        .map(|_| ())
        .map_err(|source| IpcError::SendSample { what, source })
}

/// Takes the next sample, copied out. `what` names the message in an error.
pub fn receive<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    subscriber: &Subscriber<Transport, T, ()>,
    what: &'static str,
) -> Result<Option<T>, IpcError> {
    subscriber
        .receive()
        .map(|sample| sample.map(|sample| *sample.payload()))
        .map_err(|source| IpcError::ReceiveSample { what, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rig_ids_are_checked() {
        assert!(validate_rig_id("bench_1").is_ok());
        assert!(validate_rig_id("").is_err());
        let error = validate_rig_id("Rig/1").unwrap_err();
        assert_eq!(
            error.to_string(),
            "rig id `Rig/1` is not allowed (1 to 32 characters from a-z, 0-9, '_' and '-')"
        );
        assert_eq!(rig_prefix("7"), "rig_7.");
    }
}
