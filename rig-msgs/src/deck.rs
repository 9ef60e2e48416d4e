//! The ship deck's state at one instant, shared by the disturbance model
//! (which produces it) and the plant (which lands on it). It crosses the
//! process boundary as [`DeckObservation`]; this is its working form, with
//! the plane geometry both sides need.
//!
//! Deck yaw is zero and the ship has no forward speed: the deck centre moves
//! only vertically, and the deck attitude is ZYX with zero yaw, i.e.
//! R = R_y(pitch)·R_x(roll) in the world frame (X forward, Y left, Z up), so
//! positive roll lifts the left (+Y) edge and positive pitch lowers the bow
//! (+X).

use nalgebra::Vector3;

use crate::DeckObservation;

/// The deck at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DeckState {
    /// Deck centre (touchdown point) in the world frame, m; mean position
    /// plus heave along world Z.
    pub position_world_m: Vector3<f64>,
    /// Velocity of the deck centre in the world frame, m/s (vertical only:
    /// no forward speed).
    pub velocity_world_m_s: Vector3<f64>,
    /// Deck roll (rotation about world X), rad.
    pub roll_rad: f64,
    /// Deck pitch (rotation about world Y), rad.
    pub pitch_rad: f64,
    /// Time derivative of `roll_rad`, rad/s.
    pub roll_rate_rad_s: f64,
    /// Time derivative of `pitch_rad`, rad/s.
    pub pitch_rate_rad_s: f64,
}

impl DeckState {
    /// Unit normal of the deck plane in the world frame: the deck's +Z axis
    /// under R = R_y(pitch)·R_x(roll) (ZYX with zero yaw),
    /// n = (sin θ·cos φ, −sin φ, cos θ·cos φ).
    pub fn normal_world(&self) -> Vector3<f64> {
        let (sin_roll, cos_roll) = self.roll_rad.sin_cos();
        let (sin_pitch, cos_pitch) = self.pitch_rad.sin_cos();
        Vector3::new(sin_pitch * cos_roll, -sin_roll, cos_pitch * cos_roll)
    }

    /// Height (world z, m) of the deck plane at world (`x_m`, `y_m`): the
    /// plane through the deck centre with normal [`Self::normal_world`],
    /// z = z_c − tan θ·Δx + (tan φ / cos θ)·Δy with Δ measured from the
    /// centre. Exact for any |roll|, |pitch| < 90°.
    pub fn height_at_m(&self, x_m: f64, y_m: f64) -> f64 {
        let forward_offset_m = x_m - self.position_world_m.x;
        let left_offset_m = y_m - self.position_world_m.y;
        let normal = self.normal_world();
        self.position_world_m.z
            - (normal.x * forward_offset_m + normal.y * left_offset_m) / normal.z
    }

    /// Vertical velocity, m/s, of the deck surface under the fixed world
    /// point (`x_m`, `y_m`): the exact time derivative of
    /// [`Self::height_at_m`] at fixed (x, y), i.e. heave rate
    /// − sec²θ·θ̇·Δx + (sec²φ·secθ·φ̇ + tanφ·secθ·tanθ·θ̇)·Δy. For small
    /// angles this is the familiar ż_c − θ̇·Δx + φ̇·Δy (heave rate plus
    /// angular rate × lever arm). It is the rate at which the surface rises
    /// under a vehicle hovering over that point, which is what a touchdown
    /// velocity is measured against.
    pub fn vertical_velocity_at_m_s(&self, x_m: f64, y_m: f64) -> f64 {
        let forward_offset_m = x_m - self.position_world_m.x;
        let left_offset_m = y_m - self.position_world_m.y;
        let (sin_roll, cos_roll) = self.roll_rad.sin_cos();
        let (sin_pitch, cos_pitch) = self.pitch_rad.sin_cos();
        let tan_roll = sin_roll / cos_roll;
        let tan_pitch = sin_pitch / cos_pitch;
        let sec_roll = 1.0 / cos_roll;
        let sec_pitch = 1.0 / cos_pitch;
        let forward_slope_rate = sec_pitch * sec_pitch * self.pitch_rate_rad_s;
        let left_slope_rate = sec_roll * sec_roll * sec_pitch * self.roll_rate_rad_s
            + tan_roll * sec_pitch * tan_pitch * self.pitch_rate_rad_s;
        self.velocity_world_m_s.z - forward_slope_rate * forward_offset_m
            + left_slope_rate * left_offset_m
    }

    /// Wire form of this deck state, sampled at `tick`.
    pub fn to_observation(&self, tick: u64) -> DeckObservation {
        DeckObservation {
            valid: 1,
            _pad: [0; 7],
            source_tick: tick,
            position_world_m: self.position_world_m.into(),
            velocity_world_m_s: self.velocity_world_m_s.into(),
            roll_pitch_rad: [self.roll_rad, self.pitch_rad],
            roll_pitch_rate_rad_s: [self.roll_rate_rad_s, self.pitch_rate_rad_s],
        }
    }

    /// The deck state carried by a wire observation (`None` when not valid).
    pub fn from_observation(observation: &DeckObservation) -> Option<Self> {
        observation.is_valid().then(|| Self {
            position_world_m: Vector3::from(observation.position_world_m),
            velocity_world_m_s: Vector3::from(observation.velocity_world_m_s),
            roll_rad: observation.roll_pitch_rad[0],
            pitch_rad: observation.roll_pitch_rad[1],
            roll_rate_rad_s: observation.roll_pitch_rate_rad_s[0],
            pitch_rate_rad_s: observation.roll_pitch_rate_rad_s[1],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deck_tilts_as_documented() {
        let tilted = |roll_rad, pitch_rad| DeckState {
            roll_rad,
            pitch_rad,
            ..DeckState::default()
        };
        // Positive roll lifts the left (+Y) edge; positive pitch lowers the bow (+X).
        assert!(tilted(0.1, 0.0).height_at_m(0.0, 1.0) > 0.0);
        assert!(tilted(0.0, 0.1).height_at_m(1.0, 0.0) < 0.0);
        assert!((tilted(0.0, 0.1).height_at_m(1.0, 0.0) + 0.1_f64.tan()).abs() < 1e-15);
        assert_eq!(tilted(0.0, 0.0).normal_world(), Vector3::z());
    }

    #[test]
    fn deck_observation_round_trips() {
        let deck = DeckState {
            position_world_m: Vector3::new(1.0, 2.0, 0.3),
            velocity_world_m_s: Vector3::new(0.0, 0.0, -0.2),
            roll_rad: 0.05,
            pitch_rad: -0.02,
            roll_rate_rad_s: 0.01,
            pitch_rate_rad_s: 0.03,
        };
        let observation = deck.to_observation(42);
        assert_eq!(observation.source_tick, 42);
        assert_eq!(DeckState::from_observation(&observation), Some(deck));
        assert_eq!(
            DeckState::from_observation(&DeckObservation::default()),
            None
        );
    }
}
