//! Run control and health messages between the launcher and the four
//! processes, and the service names of the rig.
//!
//! Enumerations travel as `u32` codes (a foreign process may write any bit
//! pattern into shared memory; a Rust enum read from such memory would be
//! undefined behaviour). Each code has a checked conversion that names the
//! bad value.

use core::mem::size_of;

use iceoryx2::prelude::ZeroCopySend;

use crate::{Stamp, Stamped};

/// Service names, relative to the rig's iceoryx2 prefix (`rig_<id>.`), so
/// several rigs run side by side without sharing anything.
pub mod services {
    /// [`crate::PlantState`], published by the plant.
    pub const PLANT_STATE: &str = "rig/plant/state";
    /// [`crate::Disturbance`], published by the disturbance process.
    pub const DISTURBANCE: &str = "rig/disturbance/sample";
    /// [`crate::MotorCommand`], published by the controller.
    pub const MOTOR_COMMAND: &str = "rig/controller/command";
    /// [`crate::EscFeedback`], published by the ESC bridge.
    pub const ESC_FEEDBACK: &str = "rig/esc/feedback";
    /// [`super::RunControl`], published by the launcher.
    pub const RUN_CONTROL: &str = "rig/launcher/control";
    /// [`super::Health`], published by every process.
    pub const HEALTH: &str = "rig/health";
    /// [`super::RecorderProgress`], published by the launcher's recorder.
    pub const RECORDER_PROGRESS: &str = "rig/recorder/progress";

    /// Event service ("inbox") each process waits on; every producer of
    /// something it consumes notifies it, so one listener serves all inputs.
    pub fn inbox(role: super::ProcessRole) -> String {
        format!("rig/{}/inbox", role.name())
    }
}

/// Who a process is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ProcessRole {
    /// `plant-proc`: integrates the vehicle and publishes [`crate::PlantState`].
    Plant = 1,
    /// `disturbance-proc`: wind, external force/torque and deck motion.
    Disturbance = 2,
    /// `controller-proc`: the flight controller.
    Controller = 3,
    /// `esc-bridge`: the ESCs, simulated or over DroneCAN.
    EscBridge = 4,
    /// The launcher (`rig run`), which also records telemetry.
    Launcher = 5,
}

impl ProcessRole {
    /// The four rig processes, in tick-chain order.
    pub const PROCESSES: [ProcessRole; 4] = [
        Self::Plant,
        Self::Disturbance,
        Self::Controller,
        Self::EscBridge,
    ];

    /// Binary and log name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Plant => "plant-proc",
            Self::Disturbance => "disturbance-proc",
            Self::Controller => "controller-proc",
            Self::EscBridge => "esc-bridge",
            Self::Launcher => "launcher",
        }
    }

    /// The `u32` code this role travels as (1..=5).
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The role of a code; [`BadCode`] outside 1..=5.
    pub fn from_code(code: u32) -> Result<Self, BadCode> {
        match code {
            1 => Ok(Self::Plant),
            2 => Ok(Self::Disturbance),
            3 => Ok(Self::Controller),
            4 => Ok(Self::EscBridge),
            5 => Ok(Self::Launcher),
            _ => Err(BadCode {
                field: "process role",
                value: code,
                allowed: "1..=5",
            }),
        }
    }
}

/// An enumeration code read from shared memory that means nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{field} code {value} is not defined (allowed: {allowed})")]
pub struct BadCode {
    /// What the code was meant to be, e.g. `run mode`.
    pub field: &'static str,
    /// The code read.
    pub value: u32,
    /// The codes that are defined, for the message.
    pub allowed: &'static str,
}

/// Tick pacing of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum RunMode {
    /// As fast as possible; every tick waits for all its inputs.
    Lockstep = 1,
    /// Tick k released at t0 + k·1 ms; late inputs are deadline misses.
    Realtime = 2,
}

impl RunMode {
    /// Name as on the command line and in reports (`lockstep`, `realtime`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }

    /// The mode of a code; [`BadCode`] unless 1 or 2.
    pub fn from_code(code: u32) -> Result<Self, BadCode> {
        match code {
            1 => Ok(Self::Lockstep),
            2 => Ok(Self::Realtime),
            _ => Err(BadCode {
                field: "run mode",
                value: code,
                allowed: "1 (lockstep), 2 (realtime)",
            }),
        }
    }
}

/// Launcher commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum RunCommand {
    /// Everyone is connected: start at tick 0.
    Start = 1,
    /// Stop now (Ctrl-C, or another process failed): command zero, flush, exit.
    Stop = 2,
}

impl RunCommand {
    /// The command of a code; [`BadCode`] unless 1 or 2.
    pub fn from_code(code: u32) -> Result<Self, BadCode> {
        match code {
            1 => Ok(Self::Start),
            2 => Ok(Self::Stop),
            _ => Err(BadCode {
                field: "run command",
                value: code,
                allowed: "1 (start), 2 (stop)",
            }),
        }
    }
}

/// Launcher → processes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_msgs::RunControl.v1")]
pub struct RunControl {
    /// `tick` = 0 for start; the launcher's last seen tick for stop.
    pub stamp: Stamp,
    /// [`RunCommand`] code.
    pub command: u32,
    /// [`RunMode`] code.
    pub mode: u32,
    /// Hash of the resolved run configuration; a process whose own hash
    /// differs (another scenario, seed or controller) refuses to run.
    pub config_hash: u64,
    /// Ticks in the run.
    pub ticks: u64,
    /// Realtime: CLOCK_MONOTONIC time of tick 0's release, ns.
    pub start_monotonic_ns: u64,
}

/// Lifecycle state of a process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum ProcessState {
    /// Connected, configuration loaded, waiting for start.
    Ready = 1,
    /// Finished every tick; `timing` is final.
    Done = 2,
    /// Stopped on an error; `failure` says which.
    Failed = 3,
    /// Stopped on the launcher's request.
    Stopped = 4,
}

impl ProcessState {
    /// The state of a code; [`BadCode`] outside 1..=4.
    pub fn from_code(code: u32) -> Result<Self, BadCode> {
        match code {
            1 => Ok(Self::Ready),
            2 => Ok(Self::Done),
            3 => Ok(Self::Failed),
            4 => Ok(Self::Stopped),
            _ => Err(BadCode {
                field: "process state",
                value: code,
                allowed: "1..=4",
            }),
        }
    }
}

/// Why a process failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum FailureKind {
    /// No failure (the state is not `Failed`).
    None = 0,
    /// An input did not arrive within the timeout; `peer` names its producer.
    InputTimeout = 1,
    /// An input arrived stamped with an unexpected tick.
    StaleInput = 2,
    /// The launcher's configuration hash differs from this process's.
    ConfigMismatch = 3,
    /// iceoryx2 reported an error.
    Transport = 4,
    /// Too many realtime deadline misses (overrun policy "halt").
    DeadlineMisses = 5,
    /// The ESC link failed: an ESC went offline or the CAN interface broke.
    EscLink = 6,
}

impl FailureKind {
    /// The failure kind of a code; [`BadCode`] outside 0..=6.
    pub fn from_code(code: u32) -> Result<Self, BadCode> {
        match code {
            0 => Ok(Self::None),
            1 => Ok(Self::InputTimeout),
            2 => Ok(Self::StaleInput),
            3 => Ok(Self::ConfigMismatch),
            4 => Ok(Self::Transport),
            5 => Ok(Self::DeadlineMisses),
            6 => Ok(Self::EscLink),
            _ => Err(BadCode {
                field: "failure kind",
                value: code,
                allowed: "0..=6",
            }),
        }
    }

    /// One-phrase description for error messages.
    pub fn describe(self) -> &'static str {
        match self {
            Self::None => "no failure",
            Self::InputTimeout => "input timed out",
            Self::StaleInput => "input stamped with the wrong tick",
            Self::ConfigMismatch => "configuration hash mismatch",
            Self::Transport => "iceoryx2 transport error",
            Self::DeadlineMisses => "too many deadline misses",
            Self::EscLink => "ESC link failure",
        }
    }
}

/// Percentiles of one timing quantity, µs.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct LatencyReport {
    /// Median (nearest rank, upper edge of its 1 µs histogram bin), µs.
    pub p50_us: f64,
    /// 99th percentile (as `p50_us`), µs.
    pub p99_us: f64,
    /// 99.9th percentile (as `p50_us`), µs.
    pub p999_us: f64,
    /// Exact maximum, µs.
    pub max_us: f64,
    /// Exact mean, µs.
    pub mean_us: f64,
}

/// Per-process timing of a run.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct TimingReport {
    /// Ticks the process timed (samples in `lateness` and `execution`).
    pub ticks: u64,
    /// Deadline misses after the start-up grace window.
    pub misses: u64,
    /// Misses inside the grace window (counted, never acted on).
    pub grace_misses: u64,
    /// First tick that missed its deadline (grace window included);
    /// `u64::MAX` when none did. Telemetry before it equals lockstep's.
    pub first_miss_tick: u64,
    /// Heap allocations the process made in its tick loop after the
    /// warm-up ticks (steady state).
    pub loop_allocations: u64,
    /// Wake-up time minus the tick's release time.
    pub lateness: LatencyReport,
    /// Work time from wake-up to output sent.
    pub execution: LatencyReport,
}

/// Process → launcher: lifecycle and, at the end, timing.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_msgs::Health.v2")]
pub struct Health {
    /// `tick` = the last tick this process completed.
    pub stamp: Stamp,
    /// [`ProcessRole`] code.
    pub process: u32,
    /// [`ProcessState`] code.
    pub state: u32,
    /// OS process id of the sender.
    pub pid: u32,
    /// [`FailureKind`] code.
    pub failure: u32,
    /// Tick at which the failure happened.
    pub failed_tick: u64,
    /// [`ProcessRole`] code of the peer whose input was missing (0: none).
    pub peer: u32,
    /// Padding to 8-byte alignment, written as zero.
    pub _pad: u32,
    /// The sender's own configuration hash ([`config_hash`]); the launcher
    /// refuses a process whose hash differs from its own.
    pub config_hash: u64,
    /// Timing of the run: the final report with `Done`, all zero otherwise.
    pub timing: TimingReport,
}

/// Recorder → plant: every tick up to `stamp.tick` is recorded (lockstep
/// backpressure: the plant stays at most a window ahead of the recorder).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_msgs::RecorderProgress.v1")]
pub struct RecorderProgress {
    /// `tick`: the last tick the recorder has written.
    pub stamp: Stamp,
}

impl Stamped for RecorderProgress {
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
}

/// FNV-1a, 64 bit: a stable hash of the resolved run configuration that
/// every process computes the same way (std's hasher is not stable).
pub fn config_hash(bytes: &[u8]) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in bytes {
        hash ^= u64::from(*byte);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

const _: () = assert!(size_of::<RunControl>() == 24 + 8 + 8 * 3);
const _: () = assert!(size_of::<LatencyReport>() == 40);
const _: () = assert!(size_of::<TimingReport>() == 40 + 80);
const _: () = assert!(size_of::<Health>() == 24 + 16 + 8 + 8 + 8 + 120);
const _: () = assert!(size_of::<RecorderProgress>() == 24);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_bad_codes_are_named() {
        for role in ProcessRole::PROCESSES {
            assert_eq!(ProcessRole::from_code(role.code()), Ok(role));
        }
        let error = ProcessRole::from_code(9).unwrap_err();
        assert_eq!(
            error.to_string(),
            "process role code 9 is not defined (allowed: 1..=5)"
        );
        assert_eq!(RunMode::from_code(2), Ok(RunMode::Realtime));
        assert!(RunCommand::from_code(0).is_err());
        assert_eq!(FailureKind::from_code(6), Ok(FailureKind::EscLink));
        assert!(FailureKind::from_code(7).is_err());
        assert!(ProcessState::from_code(0).is_err());
    }

    #[test]
    fn fnv1a_reference_values() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(config_hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(config_hash(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(config_hash(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn inbox_names_follow_the_role() {
        assert_eq!(services::inbox(ProcessRole::Plant), "rig/plant-proc/inbox");
    }
}
