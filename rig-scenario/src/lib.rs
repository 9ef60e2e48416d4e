//! Scenario files: one TOML file describes a whole run.
//!
//! Every section is a typed serde struct that rejects unknown fields; every
//! value is range-checked before any loop starts. A bad file produces one
//! line naming the file, the field (or line and column for syntax errors),
//! the value found and what is allowed.
//!
//! ```toml
//! [scenario]            # required: name, duration_s, seed
//! [simulation]          # plant_substeps
//! [metrics]             # start_s, recovery_band_rad, onset_s
//! [vehicle]             # plant parameters (defaults: the paper's Table 1)
//! [initial]             # initial state
//! [sensors]             # optional sensor model (off by default)
//! [reference]           # required: what the vehicle should do
//! [controller]          # attitude law and tuning
//! [disturbance]         # events, gusts, turbulence, ship deck
//! ```
//!
//! A loaded scenario is also where each process's configuration comes from
//! ([`setup`]): the launcher resolves it once and hands each process only
//! its own part, so no process loads a scenario itself.

#![warn(missing_docs)]

pub mod setup;

use std::fmt;
use std::path::{Path, PathBuf};

use controller_proc::{ControllerConfig, ControllerKind, ReferenceConfig, VehicleModel};
use disturbance_proc::DisturbanceConfig;
use plant_proc::{InitialState, SensorParams, VehicleParams};
use rig_msgs::config::{check_positive, check_range};
use rig_msgs::{InvalidField, TICK_PERIOD_S};
use serde::{Deserialize, Serialize};

/// A whole scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// `[scenario]`: name, description, duration and seed (required).
    pub scenario: ScenarioMeta,
    /// `[simulation]`: integration options.
    #[serde(default)]
    pub simulation: SimulationConfig,
    /// `[metrics]`: scoring window and recovery bands.
    #[serde(default)]
    pub metrics: MetricsConfig,
    /// `[vehicle]`: the simulated airframe (default: the paper's Table 1).
    #[serde(default)]
    pub vehicle: VehicleParams,
    /// `[initial]`: the state at tick 0.
    #[serde(default)]
    pub initial: InitialState,
    /// `[sensors]`: the sensor model (off by default).
    #[serde(default)]
    pub sensors: SensorParams,
    /// `[reference]`: what the vehicle should do (required).
    pub reference: ReferenceConfig,
    /// `[controller]`: attitude law, tuning and model mismatch.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// `[disturbance]`: mean wind, events, gusts, turbulence, ship deck.
    #[serde(default)]
    pub disturbance: DisturbanceConfig,
}

/// `[scenario]`: identity and length of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioMeta {
    /// Short name, used for output folders: letters, digits, `-` and `_`.
    pub name: String,
    /// One or two sentences: what the scenario shows.
    #[serde(default)]
    pub description: String,
    /// Simulated time, s. Range (0, 86400]: up to a day, long enough for a
    /// soak of 10⁷ ticks.
    pub duration_s: f64,
    /// Seed of every random source in the run.
    pub seed: u64,
}

/// `[simulation]`: integration options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationConfig {
    /// RK4 substeps per 1 ms tick. Default 1. Range [1, 100].
    pub plant_substeps: u32,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self { plant_substeps: 1 }
    }
}

/// `[metrics]`: how the run is scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// Start of the scoring window, s (excludes the initial transient).
    /// Default 1. Range [0, duration).
    pub start_s: f64,
    /// Band an attitude error must re-enter and stay in to count as
    /// recovered, rad. Default 0.1° (0.001745 rad). Range (0, 1].
    pub recovery_band_rad: f64,
    /// Band for position recovery, m. Default 0.05. Range (0, 100].
    pub position_band_m: f64,
    /// Event time recovery is measured from, s. Default: the disturbance
    /// model's onset (earliest event or gust start), or `start_s` when there
    /// is none.
    pub onset_s: Option<f64>,
    /// Attitude axis the comparison table reports. Default `roll` (the
    /// paper analyses the roll channel).
    pub focus_axis: AttitudeAxis,
}

/// An attitude axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttitudeAxis {
    /// Roll φ (ZYX Euler angle, about body x).
    #[default]
    Roll,
    /// Pitch θ (ZYX Euler angle).
    Pitch,
    /// Yaw ψ (ZYX Euler angle: heading about world z).
    Yaw,
}

impl AttitudeAxis {
    /// Lower-case name, as in the scenario file and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Roll => "roll",
            Self::Pitch => "pitch",
            Self::Yaw => "yaw",
        }
    }
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            start_s: 1.0,
            recovery_band_rad: 0.1_f64.to_radians(),
            position_band_m: 0.05,
            onset_s: None,
            focus_axis: AttitudeAxis::Roll,
        }
    }
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Read {
        /// The scenario file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML or does not match the sections' types
    /// (unknown field, wrong type, missing required field).
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The scenario file (or the label passed to [`Scenario::parse`]).
        path: PathBuf,
        /// Line of the error, 1-based (0: the parser gave no position).
        line: usize,
        /// Column of the error in characters, 1-based (0: no position).
        column: usize,
        /// The parser's message, on one line.
        message: String,
    },
    /// The file parses but a value is out of range.
    #[error("{path}: {source}")]
    Invalid {
        /// The scenario file (or the label passed to [`Scenario::parse`]).
        path: PathBuf,
        /// The offending field, its value and what is allowed.
        #[source]
        source: InvalidField,
    },
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates scenario text; `path` only labels errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let scenario: Self = toml::from_str(text).map_err(|error| {
            let (line, column) = error
                .span()
                .map_or((0, 0), |span| line_column(text, span.start));
            ScenarioError::Syntax {
                path: path.to_path_buf(),
                line,
                column,
                // toml's message can span lines; the CLI promises one.
                message: error.message().replace('\n', " "),
            }
        })?;
        scenario
            .validate()
            .map_err(|source| ScenarioError::Invalid {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(scenario)
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), InvalidField> {
        let meta = &self.scenario;
        let name_ok = !meta.name.is_empty()
            && meta.name.len() <= 64
            && meta
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !name_ok {
            return Err(InvalidField::new(
                "scenario.name",
                &meta.name,
                "1 to 64 characters from A-Z, a-z, 0-9, '-' and '_'",
            ));
        }
        check_positive("scenario.duration_s", meta.duration_s, 86_400.0)?;
        if meta.duration_s < 10.0 * TICK_PERIOD_S {
            return Err(InvalidField::new(
                "scenario.duration_s",
                meta.duration_s,
                "at least 0.01 s (10 ticks)",
            ));
        }
        if !(1..=100).contains(&self.simulation.plant_substeps) {
            return Err(InvalidField::new(
                "simulation.plant_substeps",
                self.simulation.plant_substeps,
                "an integer in [1, 100]",
            ));
        }
        check_range(
            "metrics.start_s",
            self.metrics.start_s,
            0.0,
            meta.duration_s - TICK_PERIOD_S,
        )?;
        check_positive(
            "metrics.recovery_band_rad",
            self.metrics.recovery_band_rad,
            1.0,
        )?;
        check_positive(
            "metrics.position_band_m",
            self.metrics.position_band_m,
            100.0,
        )?;
        if let Some(onset) = self.metrics.onset_s {
            check_range("metrics.onset_s", onset, 0.0, meta.duration_s)?;
        }
        self.vehicle.validate()?;
        self.initial.validate()?;
        self.sensors.validate()?;
        self.reference.validate()?;
        self.controller.validate(TICK_PERIOD_S)?;
        self.disturbance.validate(TICK_PERIOD_S)?;
        if self.reference.needs_deck() && self.disturbance.deck.is_none() {
            return Err(InvalidField::new(
                "reference.kind",
                "deck_landing",
                "a deck reference only with a [disturbance.deck] section",
            ));
        }
        Ok(())
    }

    /// Number of 1 ms ticks in the run.
    pub fn ticks(&self) -> u64 {
        (self.scenario.duration_s / TICK_PERIOD_S).round() as u64
    }

    /// The vehicle as the controller models it (true values unless the
    /// scenario sets a model mismatch).
    pub fn controller_model(&self) -> VehicleModel {
        let vehicle = &self.vehicle;
        VehicleModel {
            mass_kg: self.controller.model_mass_kg.unwrap_or(vehicle.mass_kg),
            gravity_m_s2: vehicle.gravity_m_s2,
            inertia_kg_m2: self
                .controller
                .model_inertia_kg_m2
                .unwrap_or(vehicle.inertia_kg_m2),
            rotor_offset_m: vehicle.rotor_offset_m(),
            yaw_moment_arm_m: vehicle.yaw_moment_arm_m(),
            thrust_coefficient: vehicle.rotor.thrust_coefficient_n_per_rad_s_sq,
            min_speed_rad_s: vehicle.rotor.min_speed_rad_s,
            max_speed_rad_s: vehicle.rotor.max_speed_rad_s,
        }
    }

    /// The same scenario with another attitude law.
    pub fn with_controller(&self, kind: ControllerKind) -> Self {
        let mut scenario = self.clone();
        scenario.controller.kind = kind;
        scenario
    }
}

/// 1-based line and column of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rsplit('\n')
        .next()
        .map_or(0, |tail| tail.chars().count())
        + 1;
    (line, column)
}

impl fmt::Display for ControllerChoice {
    fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
        formatter.write_str(self.0.name())
    }
}

/// A controller kind as typed on the command line (`adrc`, `ladrc`, `pid`, `pid-weak`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerChoice(pub ControllerKind);

impl std::str::FromStr for ControllerChoice {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|kind| kind.name() == text)
            .map(ControllerChoice)
            .ok_or_else(|| {
                format!("unknown controller `{text}` (allowed: adrc, ladrc, pid, pid-weak)")
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[scenario]
name = "t"
duration_s = 2.0
seed = 1

[reference]
kind = "hover"
position_world_m = [0.0, 0.0, 5.0]
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(text, Path::new("test.toml"))
    }

    #[test]
    fn minimal_scenario_gets_documented_defaults() {
        let scenario = parse(MINIMAL).unwrap();
        assert_eq!(scenario.ticks(), 2000);
        assert_eq!(scenario.vehicle, VehicleParams::default());
        assert_eq!(scenario.controller.kind, ControllerKind::Adrc);
    }

    #[test]
    fn unknown_field_error_names_line_and_field() {
        let text = MINIMAL.replace("seed = 1", "seed = 1\nsed = 2");
        let error = parse(&text).unwrap_err().to_string();
        assert!(
            error.starts_with("test.toml:6:1: unknown field `sed`"),
            "{error}"
        );
        assert!(!error.contains('\n'));
    }

    #[test]
    fn invalid_value_names_field_value_and_range() {
        let text = format!("{MINIMAL}\n[vehicle]\nmass_kg = -2.0\n");
        let error = parse(&text).unwrap_err().to_string();
        assert_eq!(
            error,
            "test.toml: invalid value for `vehicle.mass_kg`: -2.0 (allowed: a finite number > 0 and <= 100)"
        );
    }

    #[test]
    fn wrong_enum_value_lists_what_is_allowed() {
        let text = format!("{MINIMAL}\n[controller]\nkind = \"lqr\"\n");
        let error = parse(&text).unwrap_err().to_string();
        assert!(error.contains("lqr") && error.contains("adrc"), "{error}");
    }

    #[test]
    fn deck_reference_needs_a_deck() {
        let text = MINIMAL.replace(
            "kind = \"hover\"\nposition_world_m = [0.0, 0.0, 5.0]",
            "kind = \"deck_landing\"\nhover_height_m = 2.0\ndescent_start_s = 1.0\ndescent_rate_m_s = 0.5",
        );
        let error = parse(&text).unwrap_err().to_string();
        assert!(error.contains("reference.kind"), "{error}");
    }

    #[test]
    fn controller_choice_parses_cli_names() {
        assert_eq!(
            "pid-weak".parse::<ControllerChoice>().unwrap().0,
            ControllerKind::PidWeak
        );
        assert!(
            "PID"
                .parse::<ControllerChoice>()
                .unwrap_err()
                .contains("allowed")
        );
    }
}
