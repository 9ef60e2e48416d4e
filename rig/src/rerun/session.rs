//! The session: one recording stream to every `--rerun` sink, opened with
//! the default blueprint, shared by the run's recorders (one per entity
//! prefix), and closed once they have finished. It also decides where the
//! recorders' chunks go ([`ChunkOutput`]): through the stream when a viewer
//! is among the sinks, straight into the `.rrd` files when there are only
//! files.

use std::time::Duration;

use super::blueprint::blueprint;
use super::error::RecorderError;
use super::resources::lower_own_priority;
use super::rrd_file::{RrdAppender, RrdFile};
use super::sinks::{RerunSink, create_save_folders, open_sinks, start_viewer};

/// How long [`RerunSession::finish`] (and a recorder writing to files
/// itself, before its first chunk) waits for the sinks.
pub(super) const FLUSH_TIMEOUT: Duration = Duration::from_secs(10);

/// A recording stream to every `--rerun` sink, with its default layout.
pub struct RerunSession {
    pub(super) stream: rerun::RecordingStream,
    /// The `save` sinks, closed (footer written, errors seen) at the end.
    files: Vec<RrdFile>,
    /// Where the recorders send their chunks.
    pub(super) chunks: ChunkOutput,
}

impl RerunSession {
    /// Opens recording `recording` of application `quadrig` on `sinks`;
    /// the blueprint lays out one view set per entry of `prefixes`, with
    /// the timing plots if `timing` (see [`blueprint`]).
    pub fn open(
        recording: &str,
        sinks: &[RerunSink],
        prefixes: &[&str],
        timing: bool,
    ) -> Result<Self, RecorderError> {
        // A viewer is not recording work: it starts from this thread, at
        // normal priority.
        if sinks.contains(&RerunSink::Spawn) {
            start_viewer()?;
        }
        create_save_folders(sinks)?;
        // Rerun's stream starts its threads (batcher, gRPC senders) when it
        // is built and they inherit the builder's priority, so build it on
        // a thread at the recording's priority (see [`lower_own_priority`]).
        let builder = rerun::RecordingStreamBuilder::new("quadrig")
            .recording_id(recording.to_string())
            .with_blueprint(blueprint(prefixes, timing));
        let sinks = sinks.to_vec();
        std::thread::Builder::new()
            .name("rerun-open".into())
            .spawn(move || {
                lower_own_priority();
                Self::build(builder, &sinks)
            })
            .map_err(RecorderError::StartThread)?
            .join()
            .map_err(|_| RecorderError::OpenPanicked)?
    }

    fn build(
        builder: rerun::RecordingStreamBuilder,
        sinks: &[RerunSink],
    ) -> Result<Self, RecorderError> {
        let (boxed, files) = open_sinks(sinks)?;
        let stream = builder.set_sinks(boxed)?;
        if !stream.is_enabled() {
            // Rerun's SDK honours `RERUN=off`: it would record nothing.
            return Err(RecorderError::SdkDisabled);
        }
        // Files only (no viewer to stream to): the recorders write their
        // chunks straight into the files.
        let chunks = if sinks.iter().all(|sink| matches!(sink, RerunSink::Save(_))) {
            let store_id = stream
                .store_info()
                .map(|info| info.store_id)
                .ok_or(RecorderError::NoStore)?;
            ChunkOutput::Files {
                store_id,
                files: files.iter().map(RrdFile::appender).collect(),
            }
        } else {
            ChunkOutput::Stream
        };
        Ok(Self {
            stream,
            files,
            chunks,
        })
    }

    /// Waits (bounded) until the sinks have everything, then closes the
    /// files (call after the recorders have finished).
    pub fn finish(self) -> Result<(), RecorderError> {
        let flushed = self
            .stream
            .flush_with_timeout(FLUSH_TIMEOUT)
            .map_err(RecorderError::Flush);
        drop(self.stream);
        let mut closed = Ok(());
        for file in self.files {
            if let Err(error) = file.close() {
                closed = closed.and(Err(RecorderError::File(error)));
            }
        }
        flushed.and(closed)
    }
}

/// Where a recorder's chunks go.
#[derive(Clone)]
pub(super) enum ChunkOutput {
    /// Through the recording stream, to every sink (a viewer is among them).
    Stream,
    /// Straight into the session's `.rrd` files, from the recorder's thread
    /// ([`RrdAppender`]): every sink is a file.
    Files {
        store_id: rerun::StoreId,
        files: Vec<RrdAppender>,
    },
}
