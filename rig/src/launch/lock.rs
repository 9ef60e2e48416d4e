//! One launcher per rig id: a Unix socket bound in Linux's abstract
//! namespace for the whole run.
//!
//! The kernel frees the name when the launcher exits or is killed, and
//! nothing is left on disk: a lock file in `/dev/shm` could never be
//! removed safely (unlinking it lets a third launcher lock a new file while
//! a second still holds the old one), so every rig id used to leave one. The
//! name is per network namespace: launchers in different network namespaces
//! that share `/dev/shm` do not see each other's lock.

use std::os::linux::net::SocketAddrExt as _;
use std::os::unix::net::{SocketAddr, UnixListener};

use super::LaunchError;

/// The lock's name in the abstract namespace (shown as `@name` by `ss -x`).
/// Deliberately outside the rig's `rig_<id>.` prefix, so clearing a rig's
/// shared-memory files cannot touch it.
pub fn rig_lock_name(rig_id: &str) -> String {
    format!("quadrig-launcher-{rig_id}")
}

/// Takes rig `rig_id`'s lock without waiting; held while the socket lives.
/// The socket is close-on-exec: the children do not hold it.
pub(super) fn lock_rig(rig_id: &str) -> Result<UnixListener, LaunchError> {
    let name = rig_lock_name(rig_id);
    let lock_error = |source| LaunchError::Lock {
        rig_id: rig_id.to_string(),
        name: name.clone(),
        source,
    };
    let address = SocketAddr::from_abstract_name(name.as_bytes()).map_err(lock_error)?;
    UnixListener::bind_addr(&address).map_err(|error| {
        if error.kind() == std::io::ErrorKind::AddrInUse {
            LaunchError::RigLocked {
                rig_id: rig_id.to_string(),
                name: name.clone(),
            }
        } else {
            lock_error(error)
        }
    })
}
