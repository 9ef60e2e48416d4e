//! The errors of [`super`]: [`IpcError`] names the iceoryx2 operation that
//! failed and the node, service or peer it was for, and keeps iceoryx2's own
//! error as its source; [`InvalidRigId`] is a rig id that cannot name a
//! rig. Kept apart from the plumbing because the one enum lists every
//! operation the rig does on iceoryx2.

use core::fmt;

use iceoryx2::node::{NodeCleanupFailure, NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use rig_msgs::{ProcessRole, services};

/// A rig id that cannot name a rig: it must be 1–32 characters from `a-z`,
/// `0-9`, `_` and `-` ([`validate_rig_id`](super::validate_rig_id)).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("rig id `{rig_id}` is not allowed (1 to 32 characters from a-z, 0-9, '_' and '-')")]
pub struct InvalidRigId {
    /// The id as given.
    pub rig_id: String,
}

/// An iceoryx2 service of the rig, as an [`IpcError`] names it (displayed
/// as the service name).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RigService {
    /// A publish-subscribe data service, e.g. [`services::PLANT_STATE`].
    Data(&'static str),
    /// The event inbox of a process ([`services::inbox`]).
    Inbox(ProcessRole),
}

impl fmt::Display for RigService {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Data(name) => f.write_str(name),
            Self::Inbox(role) => f.write_str(&services::inbox(role)),
        }
    }
}

/// Why an iceoryx2 operation failed: which operation, on which node, service
/// or peer, and iceoryx2's own error as the source.
///
/// The message is `iceoryx2: <operation> <what>: <iceoryx2 error>`, the
/// iceoryx2 error in its `Debug` form (its variant name, e.g.
/// `InsufficientPermissions`). Building one does not allocate, except
/// [`IpcError::Prefix`].
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The rig id cannot name a rig.
    #[error(transparent)]
    RigId(#[from] InvalidRigId),
    /// iceoryx2 refused the rig's prefix as a file name.
    #[error("iceoryx2: prefix {prefix}: {source:?}")]
    Prefix {
        /// The prefix, `rig_<id>.`.
        prefix: String,
        /// iceoryx2's error.
        source: SemanticStringError,
    },
    /// Listing the rig's nodes failed.
    #[error("iceoryx2: list nodes: {source:?}")]
    ListNodes {
        /// iceoryx2's error.
        source: NodeListFailure,
    },
    /// Removing what a dead node left behind failed.
    #[error("iceoryx2: remove a dead node's resources: {source:?}")]
    CleanupDeadNode {
        /// iceoryx2's error.
        source: NodeCleanupFailure,
    },
    /// A shared-memory file of the rig could not be closed to other users.
    #[error("cannot make {} private to its owner: {source}", path.display())]
    Restrict {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `/dev/shm` has too little room for the rig's segments: creating them
    /// would succeed, and the first write to a page that cannot be backed
    /// would kill the process with SIGBUS.
    #[error(
        "{} has {} KiB free; a rig's shared-memory segments take up to {} KiB: free space there (stale files of other programs) or enlarge it (mount -o remount,size=256M {})",
        path.display(), free_bytes / 1024, needed_bytes / 1024, path.display()
    )]
    SharedMemoryFull {
        /// The shared-memory file system.
        path: std::path::PathBuf,
        /// Bytes free there for this user.
        free_bytes: u64,
        /// Bytes the rig may need ([`super::SHARED_MEMORY_BYTES`]).
        needed_bytes: u64,
    },
    /// The free space of the shared-memory file system could not be read.
    #[error("cannot read the free space of {}: {source}", path.display())]
    SharedMemorySpace {
        /// The shared-memory file system.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file the rig left behind could not be removed.
    #[error("cannot remove {}, left by an earlier run: {source}", path.display())]
    RemoveLeftover {
        /// The file or directory.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// iceoryx2 refused a process's name as a node name.
    #[error("iceoryx2: node name {}: {source:?}", role.name())]
    NodeName {
        /// The process whose node it is.
        role: ProcessRole,
        /// iceoryx2's error.
        source: SemanticStringError,
    },
    /// Creating a process's node failed.
    #[error("iceoryx2: create node {}: {source:?}", role.name())]
    CreateNode {
        /// The process whose node it is.
        role: ProcessRole,
        /// iceoryx2's error.
        source: NodeCreationFailure,
    },
    /// iceoryx2 refused a service name.
    #[error("iceoryx2: service name {service}: {source:?}")]
    ServiceName {
        /// The service.
        service: RigService,
        /// iceoryx2's error.
        source: ServiceNameError,
    },
    /// Opening (or creating) a data service failed.
    #[error("iceoryx2: open service {service}: {source:?}")]
    OpenService {
        /// The service.
        service: RigService,
        /// iceoryx2's error.
        source: PublishSubscribeOpenOrCreateError,
    },
    /// Opening (or creating) an inbox's event service failed.
    #[error("iceoryx2: open event service {service}: {source:?}")]
    OpenEventService {
        /// The service.
        service: RigService,
        /// iceoryx2's error.
        source: EventOpenOrCreateError,
    },
    /// Creating a publisher failed.
    #[error("iceoryx2: publisher on {service}: {source:?}")]
    CreatePublisher {
        /// The service.
        service: RigService,
        /// iceoryx2's error.
        source: PublisherCreateError,
    },
    /// Creating a subscriber failed.
    #[error("iceoryx2: subscriber on {service}: {source:?}")]
    CreateSubscriber {
        /// The service.
        service: RigService,
        /// iceoryx2's error.
        source: SubscriberCreateError,
    },
    /// Creating the listener on a process's own inbox failed.
    #[error("iceoryx2: listener on {service}: {source:?}")]
    CreateListener {
        /// The inbox.
        service: RigService,
        /// iceoryx2's error.
        source: ListenerCreateError,
    },
    /// Creating a notifier on another process's inbox failed.
    #[error("iceoryx2: notifier on {service}: {source:?}")]
    CreateNotifier {
        /// The inbox.
        service: RigService,
        /// iceoryx2's error.
        source: NotifierCreateError,
    },
    /// Waiting on an inbox failed (other than by a signal, which is a
    /// wake-up).
    #[error("iceoryx2: wait on inbox {service}: {source:?}")]
    Wait {
        /// The inbox.
        service: RigService,
        /// iceoryx2's error.
        source: ListenerWaitError,
    },
    /// Consuming an inbox's pending notifications failed.
    #[error("iceoryx2: drain inbox {service}: {source:?}")]
    Drain {
        /// The inbox.
        service: RigService,
        /// iceoryx2's error.
        source: ListenerWaitError,
    },
    /// Waking a process failed.
    #[error("iceoryx2: notify {}: {source:?}", peer.name())]
    Notify {
        /// The process being woken.
        peer: ProcessRole,
        /// iceoryx2's error.
        source: NotifierNotifyError,
    },
    /// Loaning a sample to publish failed.
    #[error("iceoryx2: loan {what}: {source:?}")]
    Loan {
        /// What was being published, as the caller named it.
        what: &'static str,
        /// iceoryx2's error.
        source: LoanError,
    },
    /// Publishing a sample failed.
    #[error("iceoryx2: send {what}: {source:?}")]
    SendSample {
        /// What was being published, as the caller named it.
        what: &'static str,
        /// iceoryx2's error.
        source: SendError,
    },
    /// Taking a sample failed.
    #[error("iceoryx2: receive {what}: {source:?}")]
    ReceiveSample {
        /// What was being received, as the caller named it.
        what: &'static str,
        /// iceoryx2's error.
        source: ReceiveError,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::validate_rig_id;

    #[test]
    fn errors_name_operation_and_service_and_keep_the_iceoryx2_error() {
        use std::error::Error as _;
        let cases = [
            (
                IpcError::ListNodes {
                    source: NodeListFailure::InsufficientPermissions,
                },
                "iceoryx2: list nodes: InsufficientPermissions",
            ),
            (
                IpcError::CreateListener {
                    service: RigService::Inbox(ProcessRole::Plant),
                    source: ListenerCreateError::ExceedsMaxSupportedListeners,
                },
                "iceoryx2: listener on rig/plant-proc/inbox: ExceedsMaxSupportedListeners",
            ),
            (
                IpcError::Notify {
                    peer: ProcessRole::EscBridge,
                    source: NotifierNotifyError::EventIdOutOfBounds,
                },
                "iceoryx2: notify esc-bridge: EventIdOutOfBounds",
            ),
            (
                IpcError::SendSample {
                    what: "plant state",
                    source: SendError::ConnectionCorrupted,
                },
                "iceoryx2: send plant state: ConnectionCorrupted",
            ),
        ];
        for (error, text) in cases {
            assert_eq!(error.to_string(), text);
            assert!(error.source().is_some(), "{error}");
        }
        let rig_id = IpcError::from(validate_rig_id("").unwrap_err());
        assert!(rig_id.to_string().starts_with("rig id `` is not allowed"));
        assert_eq!(
            RigService::Data(services::PLANT_STATE).to_string(),
            "rig/plant/state"
        );
    }
}
