//! Throttle calibration of CAN ESCs: what `rig esc-calibrate` measures and
//! `rig run --esc-calibration FILE` flies with.
//!
//! A DroneCAN ESC takes RawCommand as throttle, not speed. The calibration
//! holds, per ESC index, the fitted throttle → steady speed
//! [`ThrottleCurve`] and the levels it was fitted to; the bridge then sends
//! the throttle whose steady speed is the controller's set-point
//! ([`ThrottleCurve::throttle_for`]).
//!
//! The file is TOML:
//!
//! ```toml
//! interface = "can0"
//!
//! [[esc]]
//! esc_index = 0
//! node_id = 125
//! unique_id = "…32 hex digits…"
//! curve = { a_rad2_s2 = 350412.0, b_rad2_s2 = 649100.0, max_throttle = 1.0 }
//! points = [{ throttle = 0.1, speed_rad_s = 203.5 }, …]
//! ```

mod curve;
mod levels;

pub use curve::{CurvePoint, FitError, ThrottleCurve};
pub use levels::{LevelPoints, LevelProblem, MAX_DRIFT, MIN_REPORTS, points_from_levels};

/// Largest relative speed error of a fitted curve at any measured level
/// accepted: beyond it the ESC's response is not of the curve's shape.
pub const MAX_FIT_ERROR: f64 = 0.05;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::bridge::{EscMap, MAX_ESC_INDEX};

/// One ESC's calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscCalibration {
    /// The RawCommand slot the ESC follows, 0..=19.
    pub esc_index: u8,
    /// The node that reported this index while calibrating.
    pub node_id: u8,
    /// Its unique ID, 32 hex digits (empty when it did not answer
    /// GetNodeInfo).
    pub unique_id: String,
    /// The fitted curve.
    pub curve: ThrottleCurve,
    /// The measured levels the curve was fitted to.
    pub points: Vec<CurvePoint>,
}

/// A calibration file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The interface it was measured on.
    pub interface: String,
    /// One entry per ESC index.
    pub esc: Vec<EscCalibration>,
}

/// Why a calibration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("cannot read the calibration {path}: {source}")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not TOML of this shape.
    #[error("{path} is not a calibration file: {detail}")]
    Syntax {
        /// The file.
        path: std::path::PathBuf,
        /// The parser's message.
        detail: String,
    },
    /// An entry's ESC index is outside 0..=19.
    #[error("{path}: ESC index {esc_index} is outside 0..={max}", max = MAX_ESC_INDEX)]
    IndexOutOfRange {
        /// The file.
        path: std::path::PathBuf,
        /// The entry's index.
        esc_index: u8,
    },
    /// Two entries for one ESC index.
    #[error("{path}: ESC index {esc_index} is listed twice")]
    Duplicate {
        /// The file.
        path: std::path::PathBuf,
        /// The index.
        esc_index: u8,
    },
    /// A curve that does not rise from zero over its range.
    #[error(
        "{path}: ESC index {esc_index}: the curve a = {}, b = {} rad²/s² up to throttle {} does not rise from zero (needs a > 0, a + 2·b·max_throttle > 0, max_throttle in (0, 1])",
        curve.a_rad2_s2, curve.b_rad2_s2, curve.max_throttle
    )]
    NotRising {
        /// The file.
        path: std::path::PathBuf,
        /// The index.
        esc_index: u8,
        /// The curve.
        curve: ThrottleCurve,
    },
    /// A calibration with RPMCommand.
    #[error(
        "--esc-calibration does not apply with --esc-command rpm: an ESC in closed-loop speed control takes the speed set-point itself, not a throttle"
    )]
    WithRpmCommand,
    /// A motor's ESC index has no entry.
    #[error(
        "{path} has no curve for ESC index {esc_index} (motor {motor}); it covers {covered}: calibrate every ESC the run uses (rig esc-calibrate)"
    )]
    Missing {
        /// The file.
        path: std::path::PathBuf,
        /// The uncovered index.
        esc_index: u8,
        /// Its motor, 1-based.
        motor: usize,
        /// The indices the file covers.
        covered: String,
    },
}

impl Calibration {
    /// Reads and checks a calibration file: indices in range and listed
    /// once, every curve rising over its measured range.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// [`Self::load`] on text already read (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, CalibrationError> {
        let calibration: Self = toml::from_str(text).map_err(|error| CalibrationError::Syntax {
            path: path.to_path_buf(),
            detail: error.message().replace('\n', " "),
        })?;
        let path = path.to_path_buf();
        for (position, esc) in calibration.esc.iter().enumerate() {
            let esc_index = esc.esc_index;
            if esc_index > MAX_ESC_INDEX {
                return Err(CalibrationError::IndexOutOfRange { path, esc_index });
            }
            if calibration.esc[..position]
                .iter()
                .any(|other| other.esc_index == esc_index)
            {
                return Err(CalibrationError::Duplicate { path, esc_index });
            }
            let curve = esc.curve;
            let rising = curve.a_rad2_s2 > 0.0
                && curve.a_rad2_s2 + 2.0 * curve.b_rad2_s2 * curve.max_throttle > 0.0;
            if !(curve.max_throttle > 0.0 && curve.max_throttle <= 1.0 && rising) {
                return Err(CalibrationError::NotRising {
                    path,
                    esc_index,
                    curve,
                });
            }
        }
        Ok(calibration)
    }

    /// The curve of each motor, through `esc_map`; every mapped index must
    /// be covered.
    pub fn motor_curves(
        &self,
        esc_map: &EscMap,
        path: &Path,
    ) -> Result<[ThrottleCurve; rig_msgs::MOTOR_COUNT], CalibrationError> {
        let mut curves = [ThrottleCurve {
            a_rad2_s2: 0.0,
            b_rad2_s2: 0.0,
            max_throttle: 0.0,
        }; rig_msgs::MOTOR_COUNT];
        for (motor, curve) in curves.iter_mut().enumerate() {
            let esc_index = esc_map.esc_index(motor);
            let Some(esc) = self.esc.iter().find(|esc| esc.esc_index == esc_index) else {
                let covered: Vec<String> = self
                    .esc
                    .iter()
                    .map(|esc| esc.esc_index.to_string())
                    .collect();
                return Err(CalibrationError::Missing {
                    path: path.to_path_buf(),
                    esc_index,
                    motor: motor + 1,
                    covered: if covered.is_empty() {
                        "none".to_string()
                    } else {
                        covered.join(", ")
                    },
                });
            };
            *curve = esc.curve;
        }
        Ok(curves)
    }

    /// The unique ID each motor's ESC had when it was calibrated, through
    /// `esc_map` (empty where the file has none).
    pub fn motor_unique_ids(&self, esc_map: &EscMap) -> [String; rig_msgs::MOTOR_COUNT] {
        std::array::from_fn(|motor| {
            let esc_index = esc_map.esc_index(motor);
            self.esc
                .iter()
                .find(|esc| esc.esc_index == esc_index)
                .map(|esc| esc.unique_id.clone())
                .unwrap_or_default()
        })
    }

    /// The file's text.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(esc_index: u8, b_rad2_s2: f64) -> EscCalibration {
        EscCalibration {
            esc_index,
            node_id: 20 + esc_index,
            unique_id: String::new(),
            curve: ThrottleCurve {
                a_rad2_s2: 350_000.0,
                b_rad2_s2,
                max_throttle: 1.0,
            },
            points: vec![CurvePoint {
                throttle: 0.5,
                speed_rad_s: 580.9,
            }],
        }
    }

    fn file(esc: Vec<EscCalibration>) -> String {
        Calibration {
            interface: "can0".to_string(),
            esc,
        }
        .to_toml()
        .unwrap()
    }

    #[test]
    fn a_written_file_reads_back_and_maps_each_motor_to_its_index() {
        let path = Path::new("cal.toml");
        let text = file(
            (0..4)
                .rev()
                .map(|i| entry(i, 650_000.0 + f64::from(i)))
                .collect(),
        );
        let calibration = Calibration::parse(&text, path).unwrap();
        let map = EscMap::parse("3,2,1,0").unwrap();
        let curves = calibration.motor_curves(&map, path).unwrap();
        for (motor, curve) in curves.iter().enumerate() {
            assert_eq!(curve.b_rad2_s2, 650_000.0 + (3 - motor) as f64);
        }
    }

    #[test]
    fn bad_files_are_refused_naming_the_entry() {
        let path = Path::new("cal.toml");
        let twice = file(vec![entry(1, 0.0), entry(1, 0.0)]);
        let error = Calibration::parse(&twice, path).unwrap_err();
        assert_eq!(error.to_string(), "cal.toml: ESC index 1 is listed twice");
        let falling = file(vec![entry(2, -200_000.0)]);
        let error = Calibration::parse(&falling, path).unwrap_err();
        assert!(
            error
                .to_string()
                .starts_with("cal.toml: ESC index 2: the curve a = 350000, b = -200000"),
            "{error}"
        );
        let error = Calibration::parse("interface = 3", path).unwrap_err();
        assert!(
            error
                .to_string()
                .starts_with("cal.toml is not a calibration file"),
            "{error}"
        );
        let partial = Calibration::parse(&file(vec![entry(0, 0.0), entry(1, 0.0)]), path).unwrap();
        let error = partial.motor_curves(&EscMap::IDENTITY, path).unwrap_err();
        assert_eq!(
            error.to_string(),
            "cal.toml has no curve for ESC index 2 (motor 3); it covers 0, 1: calibrate every ESC the run uses (rig esc-calibrate)"
        );
    }
}
