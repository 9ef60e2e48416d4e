//! The resolved run the launcher hands each process.
//!
//! The launcher loads and validates the scenario once, applies the command
//! line's overrides, and writes one file per process: the [`RunPlan`] every
//! process of the run shares (mode, pacing, timeouts, the configuration
//! hash) and that process's own resolved configuration, nothing else. A
//! process reads it with [`Handover::load`] and never sees a scenario file,
//! so a process crate depends on its core, the wire contract and this shell
//! only, and a new option is added in one place: the launcher's resolution.
//!
//! The file is TOML. Floats survive the round trip bit for bit (the writer
//! prints the shortest decimal that reads back as the same `f64`, and the
//! reader rounds correctly), which the lockstep determinism contract needs:
//! a process must fly exactly the numbers the launcher resolved. TOML
//! integers are signed 64-bit, so the configuration hash travels as hex.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rig_msgs::RunMode;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::realtime::{OverrunAction, RealtimeOptions};

/// What every process of one run shares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunPlan {
    /// Rig instance id: processes of different ids never see each other.
    pub rig_id: String,
    /// Lockstep or realtime pacing.
    #[serde(with = "mode_name")]
    pub mode: RunMode,
    /// Hash of the resolved scenario and mode; the launcher's start carries
    /// it and a process refuses a start with another one.
    #[serde(with = "hex_u64")]
    pub config_hash: u64,
    /// An input missing this long means its producer died or stalled, ms
    /// (lockstep: `--timeout-ms`; realtime: `--peer-timeout-ms`).
    pub input_timeout_ms: u64,
    /// Realtime: wall-clock ns between tick releases (1 ms at real time);
    /// lockstep: 1 ms, unused.
    pub period_ns: u64,
    /// Yield-poll this long for an input before blocking, µs.
    pub spin_us: u64,
    /// Realtime: SCHED_FIFO priority to request.
    pub sched_fifo_priority: Option<u8>,
    /// Realtime: lock all memory.
    pub lock_memory: bool,
    /// Realtime: CPU to pin this process to (given to the plant only).
    pub cpu: Option<usize>,
    /// Timer slack to request, ns.
    pub timer_slack_ns: Option<u64>,
    /// Realtime overrun policy: stop after this many misses (none: warn).
    pub halt_after_misses: Option<u64>,
    /// Realtime: misses in the first this many ticks are never acted on.
    pub grace_ticks: u64,
}

impl RunPlan {
    /// [`Self::input_timeout_ms`] as a duration.
    pub fn input_timeout(&self) -> Duration {
        Duration::from_millis(self.input_timeout_ms)
    }

    /// [`Self::spin_us`] as a duration.
    pub fn spin(&self) -> Duration {
        Duration::from_micros(self.spin_us)
    }

    /// The OS real-time requests of this process.
    pub fn realtime_options(&self) -> RealtimeOptions {
        RealtimeOptions {
            sched_fifo_priority: self.sched_fifo_priority,
            lock_memory: self.lock_memory,
            cpu: self.cpu,
            timer_slack_ns: self.timer_slack_ns,
        }
    }

    /// What a deadline miss leads to.
    pub fn overrun(&self) -> OverrunAction {
        self.halt_after_misses
            .map_or(OverrunAction::Warn, OverrunAction::HaltAfter)
    }
}

/// One process's handover file: the shared plan and its own configuration
/// (`C`: `plant_proc::PlantSetup`, `controller_proc::ControllerSetup`, …).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Handover<C> {
    /// What the whole run shares.
    pub run: RunPlan,
    /// This process's resolved configuration.
    pub process: C,
}

/// Why a handover could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum HandoverError {
    /// Serialising failed (a value TOML cannot hold, e.g. an integer beyond
    /// i64).
    #[error("cannot write the run description: {0}")]
    Serialize(#[from] toml::ser::Error),
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a handover of this process (syntax, a missing or
    /// unknown field, a value of the wrong type).
    #[error("{path}: not a run description for this process: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message, on one line.
        message: String,
    },
}

impl<C: Serialize + DeserializeOwned> Handover<C> {
    /// The file's text.
    pub fn to_toml(&self) -> Result<String, HandoverError> {
        Ok(toml::to_string(self)?)
    }

    /// Writes the handover to `path`.
    pub fn write(&self, path: &Path) -> Result<(), HandoverError> {
        write_toml(self, path)
    }

    /// Parses handover text; `path` only labels errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, HandoverError> {
        parse_toml(text, path)
    }

    /// Reads a handover file.
    pub fn load(path: &Path) -> Result<Self, HandoverError> {
        read_toml(path)
    }
}

/// Writes any resolved configuration to `path` as TOML (the handover's
/// format, floats bit for bit).
pub fn write_toml<T: Serialize>(value: &T, path: &Path) -> Result<(), HandoverError> {
    std::fs::write(path, toml::to_string(value)?).map_err(|source| HandoverError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses a resolved configuration from TOML text; `path` only labels
/// errors.
pub fn parse_toml<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T, HandoverError> {
    toml::from_str(text).map_err(|error| HandoverError::Parse {
        path: path.to_path_buf(),
        message: error.message().replace('\n', " "),
    })
}

/// Reads a resolved configuration written by [`write_toml`].
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T, HandoverError> {
    let text = std::fs::read_to_string(path).map_err(|source| HandoverError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_toml(&text, path)
}

/// Serde for a [`RunMode`] as `"lockstep"` or `"realtime"`, for
/// `#[serde(with = "rig_ipc::handover::mode_name")]` on any handed-over
/// configuration.
pub mod mode_name {
    use rig_msgs::RunMode;
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    /// Writes the mode's name.
    pub fn serialize<S: Serializer>(mode: &RunMode, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(mode.name())
    }

    /// Reads a mode's name; anything else is an error naming the two.
    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<RunMode, D::Error> {
        let name = String::deserialize(deserializer)?;
        match name.as_str() {
            "lockstep" => Ok(RunMode::Lockstep),
            "realtime" => Ok(RunMode::Realtime),
            other => Err(D::Error::custom(format!(
                "unknown mode `{other}` (allowed: lockstep, realtime)"
            ))),
        }
    }
}

/// A `u64` as 16 hex digits (TOML integers stop at i64::MAX).
mod hex_u64 {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(value: &u64, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&format!("{value:016x}"))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<u64, D::Error> {
        let text = String::deserialize(deserializer)?;
        u64::from_str_radix(&text, 16)
            .map_err(|_| D::Error::custom(format!("`{text}` is not a 64-bit hex number")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        gain: f64,
        offsets_m: [f64; 3],
    }

    fn plan() -> RunPlan {
        RunPlan {
            rig_id: "bench".to_string(),
            mode: RunMode::Realtime,
            config_hash: 0xfedc_ba98_7654_3210,
            input_timeout_ms: 100,
            period_ns: 2_500_000,
            spin_us: 50,
            sched_fifo_priority: Some(80),
            lock_memory: true,
            cpu: None,
            timer_slack_ns: Some(1),
            halt_after_misses: None,
            grace_ticks: 100,
        }
    }

    #[test]
    fn a_handover_reads_back_bit_for_bit() {
        let handover = Handover {
            run: plan(),
            process: Gains {
                // Values whose shortest decimal is long, a subnormal and -0.
                gain: 0.1 + 0.2,
                offsets_m: [f64::MIN_POSITIVE / 3.0, -0.0, 1.0 / 3.0],
            },
        };
        let text = handover.to_toml().unwrap();
        let back = Handover::<Gains>::parse(&text, Path::new("h.toml")).unwrap();
        assert_eq!(back.run, handover.run);
        let bits = |gains: &Gains| {
            let mut all = vec![gains.gain.to_bits()];
            all.extend(gains.offsets_m.map(f64::to_bits));
            all
        };
        assert_eq!(bits(&back.process), bits(&handover.process));
    }

    #[test]
    fn a_wrong_field_is_named() {
        let text = Handover {
            run: plan(),
            process: Gains {
                gain: 1.0,
                offsets_m: [0.0; 3],
            },
        }
        .to_toml()
        .unwrap()
        .replace("gain = ", "gian = ");
        let error = Handover::<Gains>::parse(&text, Path::new("h.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            error.starts_with(
                "h.toml: not a run description for this process: unknown field `gian`"
            ),
            "{error}"
        );
    }
}
