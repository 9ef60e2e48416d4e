//! Why recording failed: [`RecorderError`], one variant per thing that can
//! go wrong, carrying the error that caused it. Every message starts with
//! `Rerun: ` (the SDK, the sinks, the files, the chunks) or with `Rerun
//! recorder thread stopped: ` (a recording thread), as the rig has always
//! printed them.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use rerun::external::arrow::error::ArrowError;
use rerun::external::re_uri;
use rerun::log::ChunkError;
use rerun::sink::SinkFlushError;

use super::rrd_file::RrdError;

/// The SDK's error for an empty component name.
type InvalidComponentName = rerun::external::re_types_core::InvalidComponentIdentifierError;

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// `--rerun spawn` could not start a viewer.
    #[error("Rerun: {0}")]
    SpawnViewer(#[from] rerun::SpawnError),
    /// The viewer `--rerun spawn` started did not listen in time.
    #[error(
        "Rerun: --rerun spawn: the viewer did not listen on {address} within {} s (is `rerun` on PATH the Rerun 0.36 viewer? `rerun --version` says which)",
        timeout.as_secs()
    )]
    ViewerSilent {
        /// Where the viewer should listen.
        address: SocketAddr,
        /// How long the rig waited.
        timeout: Duration,
    },
    /// The folder of a `--rerun save` file could not be created.
    #[error("Rerun: cannot create {}: {source}", path.display())]
    CreateFolder {
        /// The folder.
        path: PathBuf,
        /// Why it could not be created.
        #[source]
        source: std::io::Error,
    },
    /// A `--rerun save` file could not be created, written or closed.
    #[error("Rerun: {0}")]
    File(#[from] RrdError),
    /// The SDK refused a `--rerun connect` address.
    #[error("Rerun: {0}")]
    ConnectAddress(#[source] re_uri::Error),
    /// The recording stream refused its sinks or a static entity.
    #[error("Rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    /// The SDK is switched off (`RERUN=off`): it would record nothing.
    #[error(
        "Rerun: the Rerun SDK is disabled (environment variable RERUN); unset it, or drop --rerun"
    )]
    SdkDisabled,
    /// The recording stream has no store to address the chunks to.
    #[error("Rerun: the recording stream has no store")]
    NoStore,
    /// Flushing the recording stream to its sinks failed or timed out.
    #[error("Rerun: {0}")]
    Flush(#[from] SinkFlushError),
    /// A series' line-name component has an invalid name.
    #[error("Rerun: {0}")]
    ComponentName(#[from] InvalidComponentName),
    /// A chunk could not be built or encoded.
    #[error("Rerun: {0}")]
    Chunk(#[from] ChunkError),
    /// An Arrow array of a chunk could not be built.
    #[error("Rerun: {0}")]
    Arrow(#[from] ArrowError),
    /// A batch has more values than Arrow's i32 list offsets count.
    #[error("Rerun: a batch of {rows} rows of {width} values is too long for Arrow's i32 offsets")]
    BatchTooLong {
        /// Rows of the batch.
        rows: usize,
        /// Values per row.
        width: usize,
    },
    /// A component this Rerun stores otherwise than as a fixed-size vector.
    #[error("Rerun: {component} is not a fixed-size vector")]
    NotAVector {
        /// The component's type name.
        component: &'static str,
    },
    /// This Rerun's line strips are not lists of 3-vectors.
    #[error("Rerun: LineStrip3D is not a list of 3-vectors in this Rerun")]
    StripsNotPoints,
    /// The trail's strips have more points than Arrow's i32 offsets count.
    #[error("Rerun: {points} trail points overflow Arrow's i32 offsets")]
    TrailTooLong {
        /// Points of the strips.
        points: usize,
    },
    /// A recording thread could not be started.
    #[error("Rerun recorder thread stopped: {0}")]
    StartThread(#[source] std::io::Error),
    /// The thread that opens the recording panicked.
    #[error("Rerun recorder thread stopped: opening the recording panicked")]
    OpenPanicked,
    /// The recorder's thread panicked.
    #[error("Rerun recorder thread stopped: the thread panicked")]
    Panicked,
    /// The recorder was used after it had finished.
    #[error("Rerun recorder thread stopped: already finished")]
    AlreadyFinished,
    /// The recorder's thread quit without saying why.
    #[error("Rerun recorder thread stopped: stopped without an error")]
    StoppedWithoutError,
}

#[cfg(test)]
mod tests {
    use rerun::external::re_log_encoding::EncodeError;

    use super::*;

    #[test]
    fn messages_read_as_the_rig_prints_them_with_each_cause_once() {
        let line = |error: RecorderError| crate::error_line(&anyhow::Error::new(error));
        assert_eq!(
            line(RecorderError::ViewerSilent {
                address: "127.0.0.1:9876".parse().unwrap(),
                timeout: Duration::from_secs(60),
            }),
            "Rerun: --rerun spawn: the viewer did not listen on 127.0.0.1:9876 within 60 s (is `rerun` on PATH the Rerun 0.36 viewer? `rerun --version` says which)"
        );
        let full = || std::io::Error::from_raw_os_error(libc::ENOSPC);
        assert_eq!(
            line(RecorderError::CreateFolder {
                path: "out/runs".into(),
                source: full(),
            }),
            format!("Rerun: cannot create out/runs: {}", full())
        );
        let write = EncodeError::Write(full());
        let expected = format!("Rerun: cannot write out/run.rrd: {write}");
        assert_eq!(
            line(RecorderError::File(RrdError::Write {
                path: "out/run.rrd".into(),
                source: std::sync::Arc::new(write),
            })),
            expected
        );
        assert_eq!(
            line(RecorderError::BatchTooLong { rows: 3, width: 4 }),
            "Rerun: a batch of 3 rows of 4 values is too long for Arrow's i32 offsets"
        );
        assert_eq!(
            line(RecorderError::StartThread(full())),
            format!("Rerun recorder thread stopped: {}", full())
        );
        assert_eq!(
            line(RecorderError::AlreadyFinished),
            "Rerun recorder thread stopped: already finished"
        );
    }
}
