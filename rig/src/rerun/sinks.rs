//! The sinks of `--rerun`: what the command line asks for ([`parse_sinks`],
//! checked before anything runs) and setting them up for a session (the
//! viewer `spawn` starts, the folders and files of `save`, the gRPC sinks
//! of `connect` and `spawn`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use rerun::external::re_uri;

use super::error::RecorderError;
use super::rrd_file::{RrdFile, RrdFileSink};

/// The viewer's default gRPC proxy address (`rerun` listens there).
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Where `--rerun` sends the recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RerunSink {
    /// Start a viewer on this machine and stream to it.
    Spawn,
    /// Stream to a running viewer at this proxy URL.
    Connect(String),
    /// Write an `.rrd` file.
    Save(PathBuf),
}

/// Why the values of `--rerun` were refused (the message names what is
/// allowed).
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum SinkError {
    /// `spawn` followed by a value that is no sink keyword.
    #[error("--rerun spawn takes no value, got {value:?} (put the scenario before --rerun)")]
    SpawnTakesNoValue {
        /// The word after `spawn`.
        value: String,
    },
    /// `save` without a file.
    #[error("--rerun save needs a file: --rerun save FILE.rrd")]
    SaveNeedsFile,
    /// `save` to a file whose name does not end in `.rrd`.
    #[error("--rerun save {path}: the file must end in .rrd")]
    NotRrd {
        /// The file given.
        path: String,
    },
    /// A word that is not `spawn`, `connect` or `save`.
    #[error("--rerun {word}: expected spawn, connect [ADDR] or save FILE.rrd")]
    UnknownSink {
        /// The word given.
        word: String,
    },
    /// `connect ADDR` with an address that is neither `HOST:PORT` nor a
    /// Rerun proxy URL.
    #[error(
        "--rerun connect {address}: expected HOST:PORT or a Rerun proxy URL such as {DEFAULT_CONNECT_URL}"
    )]
    NotProxyAddress {
        /// The address given.
        address: String,
    },
    /// `connect ADDR` with a proxy URL the Rerun SDK cannot parse.
    #[error("--rerun connect {address}: {source}")]
    BadProxyUrl {
        /// The address given.
        address: String,
        /// The SDK's parse error.
        #[source]
        source: re_uri::Error,
    },
}

/// Parses the values of every `--rerun` (clap hands them over in one list):
/// `spawn`, `connect [ADDR]` or `save FILE.rrd`, each once or more. ADDR is
/// a proxy URL (`rerun+http://HOST:PORT/proxy`) or `HOST:PORT`.
pub fn parse_sinks(values: &[String]) -> Result<Vec<RerunSink>, SinkError> {
    const KEYWORDS: [&str; 3] = ["spawn", "connect", "save"];
    let mut sinks = Vec::new();
    let mut words = values.iter().map(String::as_str).peekable();
    while let Some(word) = words.next() {
        let target = words.next_if(|next| !KEYWORDS.contains(next));
        let sink = match (word, target) {
            ("spawn", None) => RerunSink::Spawn,
            ("spawn", Some(extra)) => {
                return Err(SinkError::SpawnTakesNoValue {
                    value: extra.to_string(),
                });
            }
            ("connect", None) => RerunSink::Connect(DEFAULT_CONNECT_URL.to_string()),
            ("connect", Some(address)) => RerunSink::Connect(connect_url(address)?),
            ("save", None) => {
                return Err(SinkError::SaveNeedsFile);
            }
            ("save", Some(path)) if path.ends_with(".rrd") => RerunSink::Save(PathBuf::from(path)),
            ("save", Some(path)) => {
                return Err(SinkError::NotRrd {
                    path: path.to_string(),
                });
            }
            (other, _) => {
                return Err(SinkError::UnknownSink {
                    word: other.to_string(),
                });
            }
        };
        sinks.push(sink);
    }
    Ok(sinks)
}

/// The proxy URL of `connect ADDR`, checked as the SDK will parse it.
fn connect_url(address: &str) -> Result<String, SinkError> {
    let url = if address.contains("://") {
        address.to_string()
    } else {
        format!("rerun+http://{address}/proxy")
    };
    let scheme_ok = ["rerun://", "rerun+http://", "rerun+https://"]
        .iter()
        .any(|scheme| url.starts_with(scheme));
    if !scheme_ok || !url.ends_with("/proxy") {
        return Err(SinkError::NotProxyAddress {
            address: address.to_string(),
        });
    }
    url.parse::<re_uri::ProxyUri>()
        .map_err(|source| SinkError::BadProxyUrl {
            address: address.to_string(),
            source,
        })?;
    Ok(url)
}

/// Starts a viewer for `--rerun spawn` and waits until it listens.
pub(super) fn start_viewer() -> Result<(), RecorderError> {
    let options = rerun::SpawnOptions::default();
    rerun::spawn(&options)?;
    wait_for_viewer(options.connect_addr(), VIEWER_START_TIMEOUT)
}

/// Creates the folder of every `save` file.
pub(super) fn create_save_folders(sinks: &[RerunSink]) -> Result<(), RecorderError> {
    for sink in sinks {
        if let RerunSink::Save(path) = sink
            && let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty())
        {
            std::fs::create_dir_all(parent).map_err(|source| RecorderError::CreateFolder {
                path: parent.to_path_buf(),
                source,
            })?;
        }
    }
    Ok(())
}

/// The recording stream's sinks, as the SDK takes them.
type LogSinks = Vec<Box<dyn rerun::sink::LogSink>>;

/// The recording stream's sinks, in the order of `sinks`, and the `save`
/// files among them (to close at the end).
pub(super) fn open_sinks(sinks: &[RerunSink]) -> Result<(LogSinks, Vec<RrdFile>), RecorderError> {
    let mut boxed: LogSinks = Vec::new();
    let mut files = Vec::new();
    for sink in sinks {
        match sink {
            RerunSink::Save(path) => {
                let (sink, file) = RrdFileSink::create(path)?;
                boxed.push(Box::new(sink));
                files.push(file);
            }
            RerunSink::Connect(address) => boxed.push(Box::new(rerun::sink::GrpcSink::new(
                address.parse().map_err(RecorderError::ConnectAddress)?,
            ))),
            // The viewer `start_viewer` started, on its default port.
            RerunSink::Spawn => boxed.push(Box::new(rerun::sink::GrpcSink::default())),
        }
    }
    Ok((boxed, files))
}

/// How long a viewer started by `--rerun spawn` may take to listen. A first
/// start on a cold machine is slow (the pip package's wrapper, then the
/// viewer's own start-up); Rerun's gRPC sink gives up on a server it has
/// not reached within 5 s when it is flushed, and everything sent to it is
/// lost, so the run waits for the viewer before it sends anything.
const VIEWER_START_TIMEOUT: Duration = Duration::from_secs(60);

/// Waits until something listens on `address` (the viewer `rerun::spawn`
/// started: it returns once the process is started, not once it listens).
fn wait_for_viewer(address: std::net::SocketAddr, timeout: Duration) -> Result<(), RecorderError> {
    let started = Instant::now();
    loop {
        if std::net::TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if started.elapsed() >= timeout {
            return Err(RecorderError::ViewerSilent { address, timeout });
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(text: &str) -> Vec<String> {
        text.split_whitespace().map(str::to_string).collect()
    }

    fn parse(text: &str) -> Result<Vec<RerunSink>, SinkError> {
        parse_sinks(&words(text))
    }

    #[test]
    fn sinks_parse_and_bad_values_name_what_is_allowed() {
        assert_eq!(parse("spawn"), Ok(vec![RerunSink::Spawn]));
        assert_eq!(
            parse("save out/run.rrd"),
            Ok(vec![RerunSink::Save(PathBuf::from("out/run.rrd"))])
        );
        assert_eq!(
            parse("connect"),
            Ok(vec![RerunSink::Connect(DEFAULT_CONNECT_URL.into())])
        );
        assert_eq!(
            parse("connect 10.0.0.2:9876"),
            Ok(vec![RerunSink::Connect(
                "rerun+http://10.0.0.2:9876/proxy".into()
            )])
        );
        assert_eq!(
            parse("connect rerun+http://127.0.0.1:9877/proxy"),
            Ok(vec![RerunSink::Connect(
                "rerun+http://127.0.0.1:9877/proxy".into()
            )])
        );
        // Several `--rerun` at once, as clap hands them over.
        assert_eq!(
            parse("connect spawn save a.rrd"),
            Ok(vec![
                RerunSink::Connect(DEFAULT_CONNECT_URL.into()),
                RerunSink::Spawn,
                RerunSink::Save(PathBuf::from("a.rrd")),
            ])
        );
        assert!(parse("save out/run.csv").is_err());
        assert!(parse("save").is_err());
        assert!(parse("save spawn").is_err());
        assert!(parse("connect http://127.0.0.1:9876").is_err());
        let error = parse("spawn scenarios/helix.toml").unwrap_err().to_string();
        assert!(error.contains("before --rerun"), "{error}");
        let error = parse("view").unwrap_err().to_string();
        assert!(
            error.contains("spawn, connect [ADDR] or save FILE.rrd"),
            "{error}"
        );
    }

    #[test]
    fn refused_values_read_as_the_rig_prints_them() {
        let message = |text: &str| parse(text).unwrap_err().to_string();
        assert_eq!(
            message("spawn scenarios/helix.toml"),
            "--rerun spawn takes no value, got \"scenarios/helix.toml\" (put the scenario before --rerun)"
        );
        assert_eq!(
            message("save"),
            "--rerun save needs a file: --rerun save FILE.rrd"
        );
        assert_eq!(
            message("save out/run.csv"),
            "--rerun save out/run.csv: the file must end in .rrd"
        );
        assert_eq!(
            message("view"),
            "--rerun view: expected spawn, connect [ADDR] or save FILE.rrd"
        );
        assert_eq!(
            message("connect http://127.0.0.1:9876"),
            "--rerun connect http://127.0.0.1:9876: expected HOST:PORT or a Rerun proxy URL such as rerun+http://127.0.0.1:9876/proxy"
        );
        // A proxy URL the SDK refuses: its own error, after the address.
        let address = "rerun+http://127.0.0.1:99999/proxy";
        let refused = address.parse::<re_uri::ProxyUri>().unwrap_err();
        let error = parse(&format!("connect {address}")).unwrap_err();
        assert_eq!(
            error.to_string(),
            format!("--rerun connect {address}: {refused}")
        );
        // The cause is not printed twice.
        assert_eq!(
            crate::error_line(&anyhow::Error::new(error)),
            format!("--rerun connect {address}: {refused}")
        );
    }
}
