//! Which RawCommand slot (= ESC index) drives each motor, and its
//! `--esc-map 0,1,2,3` form.

use rig_msgs::MOTOR_COUNT;

/// Largest RawCommand slot index (`int14[<=20] cmd`).
pub const MAX_ESC_INDEX: u8 = 19;

/// Which RawCommand slot (= ESC index) drives each motor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EscMap([u8; MOTOR_COUNT]);

/// Why an `--esc-map` value was refused.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum EscMapError {
    #[error(
        "ESC map {given:?}: expected {MOTOR_COUNT} comma-separated ESC indices (0..={MAX_ESC_INDEX}), one per motor in motor order 1..{MOTOR_COUNT}, e.g. 0,1,2,3"
    )]
    /// Not exactly one comma-separated index per motor.
    Shape {
        /// The map as given.
        given: String,
    },
    #[error("ESC map {given:?}: index {index} is out of range 0..={MAX_ESC_INDEX}")]
    /// An index that is not a number in 0..=[`MAX_ESC_INDEX`].
    OutOfRange {
        /// The map as given.
        given: String,
        /// The offending index, as written.
        index: String,
    },
    #[error("ESC map {given:?}: ESC index {index} is given to two motors")]
    /// Two motors on the same ESC index.
    Duplicate {
        /// The map as given.
        given: String,
        /// The repeated ESC index.
        index: u8,
    },
}

impl EscMap {
    /// Motor i on ESC index i.
    pub const IDENTITY: Self = Self([0, 1, 2, 3]);

    /// The map motor i → ESC index `indices[i]`; refuses an index above
    /// [`MAX_ESC_INDEX`] or one used twice.
    pub fn new(indices: [u8; MOTOR_COUNT]) -> Result<Self, EscMapError> {
        let given = format!("{indices:?}");
        for (position, index) in indices.iter().enumerate() {
            if *index > MAX_ESC_INDEX {
                return Err(EscMapError::OutOfRange {
                    given,
                    index: index.to_string(),
                });
            }
            if indices[..position].contains(index) {
                return Err(EscMapError::Duplicate {
                    given,
                    index: *index,
                });
            }
        }
        Ok(Self(indices))
    }

    /// Parses `"0,1,2,3"`.
    pub fn parse(text: &str) -> Result<Self, EscMapError> {
        let given = text.to_string();
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != MOTOR_COUNT {
            return Err(EscMapError::Shape { given });
        }
        let mut indices = [0u8; MOTOR_COUNT];
        for (slot, part) in indices.iter_mut().zip(&parts) {
            *slot = part.parse().map_err(|_| EscMapError::OutOfRange {
                given: given.clone(),
                index: part.to_string(),
            })?;
        }
        Self::new(indices).map_err(|error| match error {
            EscMapError::OutOfRange { index, .. } => EscMapError::OutOfRange { given, index },
            EscMapError::Duplicate { index, .. } => EscMapError::Duplicate { given, index },
            shape => shape,
        })
    }

    /// The ESC index of motor `motor` (0-based).
    pub fn esc_index(&self, motor: usize) -> u8 {
        self.0[motor]
    }

    /// The motor driven by ESC index `esc_index`, if any.
    pub fn motor_of(&self, esc_index: u8) -> Option<usize> {
        self.0.iter().position(|index| *index == esc_index)
    }

    /// Slots the RawCommand needs: the highest index in use + 1.
    pub fn command_len(&self) -> usize {
        usize::from(self.0.iter().copied().max().unwrap_or(0)) + 1
    }
}

impl std::fmt::Display for EscMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [a, b, c, d] = self.0;
        write!(f, "{a},{b},{c},{d}")
    }
}
