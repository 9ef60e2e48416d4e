//! The `.rrd` file sink of `--rerun save`.
//!
//! Rerun's own `FileSink` LZ4-compresses every chunk on a writer thread of
//! normal priority. On the bench that thread was the recording's largest
//! cost (LZ4 alone ≈ 1.6 µs of CPU per 1 kHz tick) and it competed with the
//! rig's processes for the CPUs. This sink writes the same `.rrd` stream
//! (Rerun's encoder, footer included) but
//!
//! - uncompressed: the file is larger, the viewer and `rerun rrd` read it
//!   alike (compression is a per-message flag of the format);
//! - through [`DirectFile`]: 1 MiB blocks with `O_DIRECT`, past the page
//!   cache, whose copying was most of the writer's CPU;
//! - from a thread at the lowest CPU priority (nice 19), so it takes CPU the
//!   control loop leaves over; the bounded queue in front of it still holds
//!   the producer back when it falls behind (lockstep loses nothing);
//! - and it reports a failed write at the next flush instead of only logging
//!   it, so a full disk ends the run with an error naming the file.
//!
//! The stream's messages reach the file through the sink's writer thread.
//! A recorder that records only to files appends its chunks itself, from
//! its own thread ([`RrdAppender`]), into the same encoder: no hop through
//! Rerun's batcher, its stream thread and the writer thread per chunk.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rerun::external::re_build_info::CrateVersion;
use rerun::external::re_log_encoding::{EncodeError, Encoder, rrd::EncodingOptions};
use rerun::external::re_log_types::LogMsg;
use rerun::sink::{LogSink, SinkFlushError};

use super::direct_file::DirectFile;
use super::resources::lower_own_priority;

/// Messages (chunks) queued in front of the writer: about five lockstep
/// batches when a viewer is also streamed to (4–5 chunks of up to 10 000
/// rows each, ~3 MB a batch), enough to smooth the recorder's bursts, few
/// enough to bound memory; a full queue blocks the recorder thread, never
/// the control loop.
const QUEUE_MESSAGES: usize = 24;

/// Why an `.rrd` file could not be written. A failed write is kept and
/// reported again by every later append, flush and the close, so the error
/// is `Clone` (its sources are shared).
#[derive(Clone, Debug, thiserror::Error)]
pub enum RrdError {
    /// The file could not be created.
    #[error("cannot create {}: {source}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Arc<std::io::Error>,
    },
    /// Encoding or writing a message (or the stream header) failed.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: Arc<EncodeError>,
    },
    /// A message came after the close had taken the encoder: it is lost.
    #[error("cannot write {}: already closed", path.display())]
    Closed {
        /// The file.
        path: PathBuf,
    },
    /// The writer thread is gone (it panicked, or the queue was closed).
    #[error("cannot write {}: the .rrd writer thread stopped", path.display())]
    WriterStopped {
        /// The file.
        path: PathBuf,
    },
    /// The writer thread could not be started.
    #[error("cannot start the .rrd writer thread: {source}")]
    StartWriter {
        /// Why.
        #[source]
        source: Arc<std::io::Error>,
    },
    /// The footer could not be encoded, or the encoder let go of the file.
    #[error("cannot finish {}: {source}", path.display())]
    Footer {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: Arc<EncodeError>,
    },
    /// The last bytes (the footer) could not be written to the file.
    #[error("cannot finish {}: {source}", path.display())]
    LastWrite {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Arc<std::io::Error>,
    },
}

enum Command {
    Write(Box<LogMsg>),
    Flush(SyncSender<Result<(), RrdError>>),
}

/// Writes one `.rrd` file; see the module docs. Given to the recording
/// stream; [`RrdFile`] is the session's handle to close it.
pub struct RrdFileSink {
    shared: Arc<Shared>,
}

/// Closes an [`RrdFileSink`] and reports how writing went.
pub struct RrdFile {
    shared: Arc<Shared>,
}

/// Appends messages to an [`RrdFileSink`]'s file from the caller's thread,
/// past the recording stream: a recorder that records only to files sends
/// its chunks this way, with no hop through Rerun's batcher, its stream
/// thread and the writer thread (each a wake-up and a context switch per
/// chunk on a machine the rig keeps busy). Shares the file's encoder (and
/// footer) with the sink, so the stream's own messages (store info,
/// blueprint, static scene) and these land in one `.rrd`, in the order
/// they were appended.
#[derive(Clone)]
pub struct RrdAppender {
    shared: Arc<Shared>,
}

/// An `.rrd` encoder over the sink's writer.
type FileEncoder = Encoder<Box<dyn std::io::Write + Send>>;

/// The file's encoder, taken by the writer thread to finish the file.
type SharedEncoder = Mutex<Option<FileEncoder>>;

struct Shared {
    path: PathBuf,
    commands: Mutex<Option<SyncSender<Command>>>,
    writer: Mutex<Option<std::thread::JoinHandle<()>>>,
    encoder: SharedEncoder,
    /// The first write error.
    failure: Mutex<Option<RrdError>>,
}

impl RrdFileSink {
    /// Creates (truncates) `path`, writes the stream header and starts the
    /// writer thread.
    pub fn create(path: &Path) -> Result<(Self, RrdFile), RrdError> {
        let file = DirectFile::create(path).map_err(|source| RrdError::Create {
            path: path.to_path_buf(),
            source: Arc::new(source),
        })?;
        Self::start(file, path)
    }

    /// The sink over any writer; `path` names it in errors.
    fn start<W: std::io::Write + Send + 'static>(
        writer: W,
        path: &Path,
    ) -> Result<(Self, RrdFile), RrdError> {
        let write_failed = |source| RrdError::Write {
            path: path.to_path_buf(),
            source: Arc::new(source),
        };
        let mut encoder = Encoder::new_eager(
            CrateVersion::LOCAL,
            EncodingOptions::PROTOBUF_UNCOMPRESSED,
            Box::new(writer) as Box<dyn std::io::Write + Send>,
        )
        .map_err(write_failed)?;
        // The header may sit in the writer's block: write it now, so an
        // unwritable file is refused here, before the run.
        encoder.flush_blocking().map_err(write_failed)?;
        let (commands, queue) = std::sync::mpsc::sync_channel(QUEUE_MESSAGES);
        let shared = Arc::new(Shared {
            path: path.to_path_buf(),
            commands: Mutex::new(Some(commands)),
            writer: Mutex::new(None),
            encoder: Mutex::new(Some(encoder)),
            failure: Mutex::new(None),
        });
        let writer = {
            let shared = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("rrd-writer".to_string())
                .spawn(move || write_loop(&queue, &shared))
                .map_err(|source| RrdError::StartWriter {
                    source: Arc::new(source),
                })?
        };
        if let Ok(mut slot) = shared.writer.lock() {
            *slot = Some(writer);
        }
        Ok((
            Self {
                shared: Arc::clone(&shared),
            },
            RrdFile { shared },
        ))
    }
}

impl Shared {
    /// Appends `message` unless an earlier write failed; a failure is kept
    /// (the first one) and returned.
    fn append(&self, message: &LogMsg) -> Result<(), RrdError> {
        match self.with_encoder(|encoder| encoder.append(message))? {
            Some(_) => Ok(()),
            // Appended after the close took the encoder: lost, so the close
            // must not report success.
            None => Err(self.failed(RrdError::Closed {
                path: self.path.clone(),
            })),
        }
    }

    fn flush(&self) -> Result<(), RrdError> {
        self.with_encoder(|encoder| encoder.flush_blocking())
            .map(|_| ())
    }

    /// Runs `write` on the file's encoder unless a write failed before (that
    /// failure is returned); a new failure is kept. `None`: the close has
    /// taken the encoder.
    fn with_encoder<T>(
        &self,
        write: impl FnOnce(&mut FileEncoder) -> Result<T, EncodeError>,
    ) -> Result<Option<T>, RrdError> {
        if let Some(failure) = self.failure() {
            return Err(failure);
        }
        let mut encoder = self
            .encoder
            .lock()
            .map_err(|_| self.failed(self.stopped()))?;
        let Some(encoder) = encoder.as_mut() else {
            return Ok(None);
        };
        write(encoder).map(Some).map_err(|source| {
            self.failed(RrdError::Write {
                path: self.path.clone(),
                source: Arc::new(source),
            })
        })
    }

    /// Keeps `error` as the file's failure (unless one came first) and
    /// hands it back.
    fn failed(&self, error: RrdError) -> RrdError {
        self.fail(error.clone());
        error
    }

    fn sender(&self) -> Option<SyncSender<Command>> {
        self.commands.lock().ok()?.clone()
    }

    fn fail(&self, error: RrdError) {
        if let Ok(mut failure) = self.failure.lock() {
            failure.get_or_insert(error);
        }
    }

    fn failure(&self) -> Option<RrdError> {
        self.failure.lock().ok().and_then(|failure| failure.clone())
    }

    fn stopped(&self) -> RrdError {
        RrdError::WriterStopped {
            path: self.path.clone(),
        }
    }

    /// Closes the queue, lets the writer drain it and write the footer.
    fn close(&self) -> Result<(), RrdError> {
        if let Ok(mut commands) = self.commands.lock() {
            commands.take();
        }
        let writer = self.writer.lock().ok().and_then(|mut writer| writer.take());
        if let Some(writer) = writer
            && writer.join().is_err()
        {
            self.fail(self.stopped());
        }
        self.failure().map_or(Ok(()), Err)
    }
}

impl RrdFile {
    /// Waits for everything queued to be written, writes the footer and
    /// closes the file. Call after the recording stream's last flush and
    /// once every [`RrdAppender`] user (recorder) has finished.
    pub fn close(self) -> Result<(), RrdError> {
        self.shared.close()
    }

    /// A handle that appends to this file directly ([`RrdAppender`]).
    pub fn appender(&self) -> RrdAppender {
        RrdAppender {
            shared: Arc::clone(&self.shared),
        }
    }
}

impl RrdAppender {
    /// Encodes and writes `message` on the calling thread. The first failed
    /// write is returned here and by every later call, flush and close.
    pub fn append(&self, message: &LogMsg) -> Result<(), RrdError> {
        self.shared.append(message)
    }
}

fn write_loop(queue: &Receiver<Command>, shared: &Shared) {
    lower_own_priority();
    while let Ok(command) = queue.recv() {
        match command {
            // A failure is kept in `shared`: later writes are skipped, and
            // flushes and the close report it.
            Command::Write(message) => {
                let _ = shared.append(&message);
            }
            Command::Flush(done) => {
                // The flusher may have timed out and gone: nothing to tell.
                let _ = done.send(shared.flush());
            }
        }
    }
    if shared.failure().is_some() {
        return;
    }
    let encoder = shared
        .encoder
        .lock()
        .ok()
        .and_then(|mut encoder| encoder.take());
    let Some(mut encoder) = encoder else {
        shared.fail(shared.stopped());
        return;
    };
    let path = || shared.path.clone();
    let finished = encoder
        .finish()
        .and_then(|()| encoder.into_inner())
        .map_err(|source| RrdError::Footer {
            path: path(),
            source: Arc::new(source),
        })
        .and_then(|mut file| {
            file.flush().map_err(|source| RrdError::LastWrite {
                path: path(),
                source: Arc::new(source),
            })
        });
    if let Err(error) = finished {
        shared.fail(error);
    }
}

impl LogSink for RrdFileSink {
    fn send(&self, message: LogMsg) {
        let sent = self
            .shared
            .sender()
            .is_some_and(|sender| sender.send(Command::Write(Box::new(message))).is_ok());
        if !sent {
            self.shared.fail(self.shared.stopped());
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        let (done, result) = std::sync::mpsc::sync_channel(1);
        let queued = self
            .shared
            .sender()
            .is_some_and(|sender| sender.send(Command::Flush(done)).is_ok());
        if queued
            && let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = result.recv_timeout(timeout)
        {
            return Err(SinkFlushError::Timeout);
        }
        match self.shared.failure() {
            Some(error) => Err(SinkFlushError::Failed {
                message: error.to_string(),
            }),
            None if queued => Ok(()),
            None => Err(SinkFlushError::Failed {
                message: self.shared.stopped().to_string(),
            }),
        }
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        true
    }
}

impl Drop for RrdFileSink {
    /// A stream dropped without [`RrdFile::close`] still gets its footer.
    fn drop(&mut self) {
        let _ = self.shared.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Takes `budget` bytes, then fails every write like a full disk.
    struct FillsUp {
        budget: usize,
    }

    impl std::io::Write for FillsUp {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            if bytes.len() > self.budget {
                return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
            }
            self.budget -= bytes.len();
            Ok(bytes.len())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn stream_to(sink: RrdFileSink) -> rerun::RecordingStream {
        rerun::RecordingStreamBuilder::new("rrd-sink-test")
            .set_sinks(vec![Box::new(sink) as Box<dyn LogSink>])
            .unwrap()
    }

    fn log_points(stream: &rerun::RecordingStream, ticks: i64) {
        for tick in 0..ticks {
            stream.set_time_sequence("tick", tick);
            stream
                .log("point", &rerun::Points3D::new([[tick as f32, 0.0, 0.0]]))
                .unwrap();
        }
    }

    #[test]
    fn a_file_that_cannot_be_written_is_refused_at_creation() {
        // /dev/full opens, then fails the stream header with ENOSPC.
        let error = RrdFileSink::create(Path::new("/dev/full"))
            .err()
            .unwrap()
            .to_string();
        assert!(error.contains("/dev/full"), "{error}");
        let error = RrdFileSink::create(Path::new("/nonexistent-dir/run.rrd"))
            .err()
            .unwrap()
            .to_string();
        assert!(
            error.contains("cannot create /nonexistent-dir/run.rrd"),
            "{error}"
        );
    }

    #[test]
    fn a_failed_write_is_reported_at_the_next_flush_and_at_close() {
        let path = Path::new("full-disk.rrd");
        let (sink, file) = RrdFileSink::start(FillsUp { budget: 200 }, path).unwrap();
        let stream = stream_to(sink);
        log_points(&stream, 100);
        match stream.flush_with_timeout(Duration::from_secs(5)) {
            Err(error) => assert!(error.to_string().contains("full-disk.rrd"), "{error}"),
            Ok(()) => panic!("a flush after failed writes succeeded"),
        }
        drop(stream);
        let error = file.close().unwrap_err().to_string();
        assert!(error.contains("cannot write full-disk.rrd"), "{error}");
    }

    #[test]
    fn a_direct_append_that_fails_is_reported_to_it_and_at_close() {
        let path = Path::new("full-disk-direct.rrd");
        let (sink, file) = RrdFileSink::start(FillsUp { budget: 2000 }, path).unwrap();
        let stream = stream_to(sink);
        let appender = file.appender();
        let store_id = stream.store_info().unwrap().store_id;
        let chunk = rerun::log::Chunk::builder("point")
            .with_archetype(
                rerun::log::RowId::new(),
                rerun::TimePoint::default(),
                &rerun::Points3D::new([[1.0, 2.0, 3.0]]),
            )
            .build()
            .unwrap();
        let message = LogMsg::ArrowMsg(store_id, chunk.to_arrow_msg().unwrap());
        let error = (0..1000)
            .find_map(|_| appender.append(&message).err())
            .expect("a full disk fails a direct append")
            .to_string();
        assert!(
            error.contains("cannot write full-disk-direct.rrd"),
            "{error}"
        );
        let again = appender.append(&message).map_err(|error| error.to_string());
        assert_eq!(again, Err(error.clone()), "kept");
        drop(stream);
        let closed = file.close().map_err(|error| error.to_string());
        assert_eq!(closed, Err(error));
    }

    #[test]
    fn close_writes_the_whole_stream() {
        let dir = std::env::temp_dir().join(format!("rrd-sink-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("points.rrd");
        let (sink, file) = RrdFileSink::create(&path).unwrap();
        let stream = stream_to(sink);
        log_points(&stream, 10);
        stream.flush_with_timeout(Duration::from_secs(5)).unwrap();
        drop(stream);
        file.close().unwrap();
        // Decoding is `rerun rrd`'s job (tests/tests/rerun.rs reads every
        // recording back); here: a stream header, then more than the header.
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            &bytes[..4],
            &rerun::external::re_log_encoding::rrd::RRD_FOURCC[..]
        );
        assert!(bytes.len() > 1000, "{} bytes", bytes.len());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
