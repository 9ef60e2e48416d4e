//! What emulated ESCs keep across restarts (`esc-sim --state FILE`): their
//! saved parameters by unique ID, as TOML, written when a node is told to
//! save (param.ExecuteOpcode SAVE), read at start.

use serde::{Deserialize, Serialize};

use crate::dronecan::UniqueId;
use crate::dronecan::node::HexId;

use super::SavedParams;

/// One ESC's saved parameters.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedEsc {
    /// The ESC's unique ID, 32 hex digits.
    pub unique_id: String,
    /// `ESC_NUMBER`, 0..=19.
    pub esc_index: u8,
    /// `ESC_REVERSE`.
    pub reversed: bool,
    /// `CAN_NODE`: a static node ID, or 0 to ask for one.
    pub node_id: u8,
}

/// The state file.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorState {
    /// One entry per ESC that saved.
    #[serde(default)]
    pub esc: Vec<SavedEsc>,
}

/// Why a state file was refused.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// Not TOML of this shape.
    #[error("not an esc-sim state file: {0}")]
    Syntax(String),
    /// A unique ID that is not 32 hex digits.
    #[error("unique ID `{0}` is not 32 hex digits")]
    UniqueId(String),
    /// A value out of its range.
    #[error("ESC {unique_id}: {what} {value} is outside {allowed}")]
    Range {
        /// The ESC.
        unique_id: String,
        /// The parameter.
        what: &'static str,
        /// Its value.
        value: u8,
        /// Its range.
        allowed: &'static str,
    },
}

impl EmulatorState {
    /// Reads the state file's text into parameters by unique ID.
    pub fn parse(text: &str) -> Result<Vec<(UniqueId, SavedParams)>, StateError> {
        let state: Self = toml::from_str(text)
            .map_err(|error| StateError::Syntax(error.message().replace('\n', " ")))?;
        state
            .esc
            .iter()
            .map(|esc| {
                let unique_id = HexId::parse(&esc.unique_id)
                    .ok_or_else(|| StateError::UniqueId(esc.unique_id.clone()))?;
                let range = |what, value, allowed| StateError::Range {
                    unique_id: esc.unique_id.clone(),
                    what,
                    value,
                    allowed,
                };
                if esc.esc_index > 19 {
                    return Err(range("esc_index", esc.esc_index, "0..=19"));
                }
                if esc.node_id > 127 {
                    return Err(range("node_id", esc.node_id, "0..=127"));
                }
                Ok((
                    unique_id,
                    SavedParams {
                        esc_index: esc.esc_index,
                        reversed: esc.reversed,
                        node_id: esc.node_id,
                    },
                ))
            })
            .collect()
    }

    /// The state file's text for these ESCs.
    pub fn to_toml<'a>(
        nodes: impl Iterator<Item = (&'a UniqueId, SavedParams)>,
    ) -> Result<String, toml::ser::Error> {
        let state = Self {
            esc: nodes
                .map(|(unique_id, params)| SavedEsc {
                    unique_id: HexId(*unique_id).to_string(),
                    esc_index: params.esc_index,
                    reversed: params.reversed,
                    node_id: params.node_id,
                })
                .collect(),
        };
        toml::to_string(&state)
    }
}
