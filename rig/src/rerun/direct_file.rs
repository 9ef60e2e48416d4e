//! A write-only file for long recordings that bypasses the page cache.
//!
//! A lockstep recording writes 40 MB per 100 000 ticks. Through the page
//! cache every byte is copied into the kernel and delayed-allocated there,
//! then written back by a kernel thread: on the bench machine that was more
//! than half of the `.rrd` writer's CPU, on the cores the rig itself needs
//! (`dd bs=1M` of 400 MB: 0.73 s of system time buffered, 0.08 s with
//! `O_DIRECT`). [`DirectFile`] collects the stream in one aligned 1 MiB
//! block and writes each full block with `O_DIRECT` straight from it.
//!
//! What cannot go direct goes through the page cache, on a second handle
//! to the same file: the partial last block at each `flush` (so the file is
//! complete up to what was flushed; the next full block overwrites that
//! range directly, and the kernel keeps the cache coherent with direct
//! writes), and everything when the file system refuses `O_DIRECT` (tmpfs
//! before Linux 6.6, some network file systems): the file is the same, only
//! the CPU it costs differs. A target that is not a regular file (a FIFO, a
//! device) is written in order through one handle, the block a buffer.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::fs::{FileExt, OpenOptionsExt};
use std::path::Path;

/// Alignment of the block's memory, length and file offset for `O_DIRECT`:
/// a page, which covers every logical block size (512 B or 4 KiB).
const ALIGN: usize = 4096;

/// Bytes written per direct write.
const BLOCK: usize = 1 << 20;

/// See the module docs.
pub struct DirectFile {
    /// The `O_DIRECT` handle; `None` once the file system refused it.
    direct: Option<File>,
    /// The page-cache handle: partial blocks, and every block without
    /// `direct`.
    buffered: File,
    /// `BLOCK + ALIGN` bytes: the block is `storage[start..start + BLOCK]`,
    /// `start` chosen so it is page-aligned.
    storage: Vec<u8>,
    start: usize,
    /// Bytes of the block in use.
    filled: usize,
    /// File offset of the block: everything before it is written.
    committed: u64,
    /// Regular file: blocks and tails are written at their offsets.
    /// Otherwise (a FIFO, a device) in order, and a flushed tail is gone
    /// from the block.
    positional: bool,
}

impl DirectFile {
    /// Creates (truncates) `path`; direct writes if its file system allows.
    pub fn create(path: &Path) -> io::Result<Self> {
        let buffered = File::create(path)?;
        if !buffered.metadata()?.file_type().is_file() {
            return Ok(Self::with_handles(None, buffered, false));
        }
        let direct = match OpenOptions::new()
            .write(true)
            .custom_flags(libc::O_DIRECT)
            .open(path)
        {
            Ok(direct) => Some(direct),
            // A file system without direct I/O: everything through `buffered`.
            Err(error) if error.raw_os_error() == Some(libc::EINVAL) => None,
            Err(error) => return Err(error),
        };
        Ok(Self::with_handles(direct, buffered, true))
    }

    fn with_handles(direct: Option<File>, buffered: File, positional: bool) -> Self {
        let storage = vec![0; BLOCK + ALIGN];
        let start = storage.as_ptr().align_offset(ALIGN);
        Self {
            direct,
            buffered,
            storage,
            start,
            filled: 0,
            committed: 0,
            positional,
        }
    }

    /// Whether full blocks are written with `O_DIRECT`.
    #[cfg(test)]
    fn is_direct(&self) -> bool {
        self.direct.is_some()
    }

    /// Writes the full block at `committed` and starts the next.
    fn write_block(&mut self) -> io::Result<()> {
        let block = &self.storage[self.start..self.start + BLOCK];
        let written = match &self.direct {
            Some(direct) => direct.write_all_at(block, self.committed),
            None if self.positional => self.buffered.write_all_at(block, self.committed),
            None => (&self.buffered).write_all(block),
        };
        match written {
            Ok(()) => {}
            // Accepted at open, refused at write (alignment rules of some
            // file systems): page cache from now on.
            Err(error) if self.direct.is_some() && error.raw_os_error() == Some(libc::EINVAL) => {
                self.direct = None;
                self.buffered.write_all_at(block, self.committed)?;
            }
            Err(error) => return Err(error),
        }
        self.committed += BLOCK as u64;
        self.filled = 0;
        Ok(())
    }
}

impl Write for DirectFile {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        // A full block left by a failed write is retried first, so an error
        // is reported before any new byte is taken.
        if self.filled == BLOCK {
            self.write_block()?;
        }
        let taken = bytes.len().min(BLOCK - self.filled);
        let at = self.start + self.filled;
        self.storage[at..at + taken].copy_from_slice(&bytes[..taken]);
        self.filled += taken;
        if self.filled == BLOCK {
            // Best effort now; a failure is reported by the next call.
            let _ = self.write_block();
        }
        Ok(taken)
    }

    /// Writes everything taken so far: full block direct, the rest through
    /// the page cache.
    fn flush(&mut self) -> io::Result<()> {
        if self.filled == BLOCK {
            self.write_block()?;
        }
        if self.filled > 0 {
            let tail = &self.storage[self.start..self.start + self.filled];
            if self.positional {
                self.buffered.write_all_at(tail, self.committed)?;
            } else {
                (&self.buffered).write_all(tail)?;
                self.filled = 0;
            }
        }
        Ok(())
    }
}

impl Drop for DirectFile {
    /// Writes what is left, as a `BufWriter` does; an error here has no one
    /// to go to (callers that care flush first, as the `.rrd` sink does).
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("direct-file-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("data")
    }

    /// Writes of awkward sizes (1 B to > 2 blocks) with flushes in between
    /// produce exactly the bytes written, and the file is complete after
    /// every flush.
    fn round_trip(mut file: DirectFile, path: &Path) {
        let mut expected = Vec::new();
        let mut value = 0u8;
        for (round, size) in [1, 4095, 4097, BLOCK - 5000, 7, 2 * BLOCK + 3, 100_000]
            .into_iter()
            .enumerate()
        {
            let bytes: Vec<u8> = (0..size)
                .map(|_| {
                    value = value.wrapping_mul(31).wrapping_add(7);
                    value
                })
                .collect();
            file.write_all(&bytes).unwrap();
            expected.extend_from_slice(&bytes);
            if round % 2 == 1 {
                file.flush().unwrap();
                assert_eq!(
                    std::fs::read(path).unwrap(),
                    expected,
                    "after flush {round}"
                );
            }
        }
        file.flush().unwrap();
        drop(file);
        assert_eq!(std::fs::read(path).unwrap(), expected);
    }

    #[test]
    fn the_file_holds_every_byte_written_direct_or_not() {
        let path = scratch("direct");
        let file = DirectFile::create(&path).unwrap();
        assert!(
            file.is_direct(),
            "{}: its file system refused O_DIRECT; run the tests with TMPDIR on a disk",
            path.display()
        );
        round_trip(file, &path);
        // Through the page cache only, as on a file system without O_DIRECT.
        let path = scratch("buffered");
        let file = DirectFile::with_handles(None, File::create(&path).unwrap(), true);
        round_trip(file, &path);
        for path in [scratch("direct"), scratch("buffered")] {
            std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
        }
    }

    #[test]
    fn a_fifo_gets_the_bytes_in_order() {
        let path = scratch("fifo");
        let c_path = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path; no other memory passed.
        assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
        let reader = {
            let path = path.clone();
            std::thread::spawn(move || std::fs::read(path).unwrap())
        };
        let mut file = DirectFile::create(&path).unwrap();
        let bytes: Vec<u8> = (0..BLOCK + 1234).map(|i| (i % 251) as u8).collect();
        file.write_all(&bytes[..10]).unwrap();
        file.flush().unwrap();
        file.write_all(&bytes[10..]).unwrap();
        drop(file);
        assert_eq!(reader.join().unwrap(), bytes);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_failed_block_write_is_reported_before_more_is_taken() {
        // /dev/full takes every open and fails every write with ENOSPC.
        let mut file = DirectFile::create(Path::new("/dev/full")).unwrap();
        assert_eq!(file.write(&vec![1; BLOCK]).unwrap(), BLOCK);
        let error = file.write(&[2]).unwrap_err();
        assert_eq!(error.raw_os_error(), Some(libc::ENOSPC), "{error}");
        assert!(file.flush().is_err());
    }
}
