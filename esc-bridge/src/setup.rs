//! What the `esc-bridge` process is built from, as the launcher resolved it
//! (the motor model from the scenario, the CAN side from the bench's
//! command line).

use std::path::PathBuf;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::bridge::EscMap;
use crate::sim::MotorParams;

/// The ESC process's resolved configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscSetup {
    /// The motor model the simulated bank (and RawCommand scaling) uses.
    pub motor: MotorParams,
    /// Rotor speed at tick 0, rad/s (hover, matching the plant's initial
    /// specific force).
    pub initial_speed_rad_s: f64,
    /// DroneCAN ESCs on a CAN interface instead of the simulated bank.
    pub can: Option<CanSetup>,
}

/// How the bridge reaches DroneCAN ESCs. Bench configuration: not part of
/// the run's configuration hash.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanSetup {
    /// SocketCAN interface (can0 on the bench, vcan0 in tests).
    pub interface: String,
    /// Write every frame sent and received here (`candump -L` format).
    pub can_log: Option<PathBuf>,
    /// ESC index of each motor, in motor order 1..4.
    #[serde(serialize_with = "esc_map_text", deserialize_with = "esc_map_parse")]
    pub esc_map: EscMap,
    /// The bridge's own DroneCAN node id, 1..=127.
    pub node_id: u8,
    /// Realtime: telemetry older than this counts as stale, ms of simulated
    /// time.
    pub esc_stale_ms: u64,
    /// Realtime: an ESC silent this long is offline and the run stops, ms of
    /// simulated time.
    pub esc_offline_ms: u64,
}

/// `esc_map = "0,1,2,3"`, as on the command line.
fn esc_map_text<S: Serializer>(map: &EscMap, serializer: S) -> Result<S::Ok, S::Error> {
    serializer.serialize_str(&map.to_string())
}

fn esc_map_parse<'de, D: Deserializer<'de>>(deserializer: D) -> Result<EscMap, D::Error> {
    let text = String::deserialize(deserializer)?;
    EscMap::parse(&text).map_err(serde::de::Error::custom)
}
