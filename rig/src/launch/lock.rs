//! One launcher per rig id: an `flock` held for the whole run.

use std::fs::File;
use std::path::PathBuf;

use super::LaunchError;

/// The lock file of rig `rig_id`. Deliberately outside the rig's
/// `rig_<id>_` prefix, so clearing a rig's shared-memory files (after a
/// crash, by hand) cannot unlink the lock of a run that is still going.
pub fn rig_lock_path(rig_id: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/quadrig-launcher-{rig_id}.lock"))
}

/// Takes rig `rig_id`'s lock without waiting; held while the file lives.
///
/// The file is never removed by the launcher: unlinking a lock file lets a
/// third launcher lock a new file while a second still holds the old one.
/// It is opened read-only when it exists (`flock` needs no write access,
/// so a lock file another user created still works).
pub(super) fn lock_rig(rig_id: &str) -> Result<File, LaunchError> {
    use std::os::fd::AsRawFd;
    let path = rig_lock_path(rig_id);
    let lock_error = |source| LaunchError::Lock {
        rig_id: rig_id.to_string(),
        path: path.clone(),
        source,
    };
    let file = File::open(&path)
        .or_else(|_| {
            std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
        })
        .map_err(lock_error)?;
    // SAFETY: flock on a descriptor owned by `file`, which outlives the call.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let error = std::io::Error::last_os_error();
        if error.raw_os_error() == Some(libc::EWOULDBLOCK) {
            return Err(LaunchError::RigLocked {
                rig_id: rig_id.to_string(),
                path,
            });
        }
        return Err(lock_error(error));
    }
    Ok(file)
}
