//! Ship deck motion: heave, roll and pitch as sums of three sinusoids.
//!
//! Each channel is `A·(sin(ω1·t + φ1) + 0.5·sin(1.5·ω1·t + φ2) + 0.25·sin(2·ω1·t + φ3))`
//! with ω1 = 2π/T (the generator seen in open deck-motion code;
//! `docs/physics.md`, section Ship deck), so its peak is at most 1.75·A. The
//! nine phases are drawn uniformly on [0, 2π) from the scenario seed's deck
//! stream, so a scenario is repeatable and different seeds give different
//! (but statistically alike) motion. Velocities and rates are the analytic
//! time derivatives.
//!
//! The amplitudes and periods are *representative of a ~50 m vessel*, not
//! measured data. The NATO sea-state table (same section) gives SS3 Hs 0.875 m
//! Tp 6 s, SS4 Hs 1.875 m Tp 8.5 s, SS5 Hs 3.25 m Tp 11.5 s, and natural
//! periods roll 8 s, pitch 5 s, heave 6 s for such a vessel; the motion is
//! taken at the natural periods with fundamental amplitudes:
//!
//! | sea state | heave A | roll A | pitch A |
//! |---|---|---|---|
//! | 3 | 0.20 m | 2° | 1° |
//! | 4 | 0.45 m | 4° | 1.5° |
//! | 5 | 0.80 m | 7° | 3° |
//!
//! Against the recovery limits quoted there (roll 5°, pitch 3° significant
//! amplitude, deck vertical velocity 2 m/s) SS3 is comfortably within,
//! SS4 near the roll limit and SS5 beyond it.
//!
//! Deck yaw is zero and the ship has no forward speed: the deck centre moves
//! only vertically, and the deck attitude is ZYX with zero yaw, i.e.
//! R = R_y(pitch)·R_x(roll) in the world frame (X forward, Y left, Z up), so
//! positive roll lifts the left (+Y) edge and positive pitch lowers the bow
//! (+X).

use nalgebra::Vector3;

use rig_msgs::DeckState;

use crate::config::{DeckConfig, SeaState};
use crate::noise::{SourceKind, stream_rng, unit_interval};
use rand_core::RngCore;

/// Relative amplitudes of the fundamental and the two harmonics.
const HARMONIC_WEIGHTS: [f64; 3] = [1.0, 0.5, 0.25];
/// Frequencies of the harmonics as multiples of the fundamental.
const HARMONIC_MULTIPLES: [f64; 3] = [1.0, 1.5, 2.0];

/// Heave period, s (50 m vessel natural period).
pub const HEAVE_PERIOD_S: f64 = 6.0;
/// Roll period, s (50 m vessel natural period).
pub const ROLL_PERIOD_S: f64 = 8.0;
/// Pitch period, s (50 m vessel natural period).
pub const PITCH_PERIOD_S: f64 = 5.0;

/// Fundamental amplitudes of one sea state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeaStateMotion {
    /// Heave fundamental amplitude, m.
    pub heave_amplitude_m: f64,
    /// Roll fundamental amplitude, rad.
    pub roll_amplitude_rad: f64,
    /// Pitch fundamental amplitude, rad.
    pub pitch_amplitude_rad: f64,
}

impl SeaState {
    /// The representative fundamental amplitudes for this sea state (see the
    /// module table).
    pub fn motion(self) -> SeaStateMotion {
        let (heave_amplitude_m, roll_amplitude_deg, pitch_amplitude_deg): (f64, f64, f64) =
            match self {
                SeaState::Three => (0.20, 2.0, 1.0),
                SeaState::Four => (0.45, 4.0, 1.5),
                SeaState::Five => (0.80, 7.0, 3.0),
            };
        SeaStateMotion {
            heave_amplitude_m,
            roll_amplitude_rad: roll_amplitude_deg.to_radians(),
            pitch_amplitude_rad: pitch_amplitude_deg.to_radians(),
        }
    }
}

/// One channel's three-sinusoid motion.
#[derive(Clone, Copy, Debug)]
struct ThreeSinusoids {
    amplitude: f64,
    fundamental_rad_s: f64,
    phases_rad: [f64; 3],
}

impl ThreeSinusoids {
    /// Value and time derivative at `t_s`.
    fn value_and_rate(&self, t_s: f64) -> (f64, f64) {
        let mut value = 0.0;
        let mut rate = 0.0;
        let harmonics = HARMONIC_MULTIPLES
            .iter()
            .zip(HARMONIC_WEIGHTS)
            .zip(self.phases_rad);
        for ((multiple, relative_weight), phase_rad) in harmonics {
            let angular_rate_rad_s = multiple * self.fundamental_rad_s;
            let weight = relative_weight * self.amplitude;
            let (sin, cos) = (angular_rate_rad_s * t_s + phase_rad).sin_cos();
            value += weight * sin;
            rate += weight * angular_rate_rad_s * cos;
        }
        (value, rate)
    }
}

/// The configured deck motion; a pure function of time once built.
#[derive(Clone, Debug)]
pub(crate) struct DeckMotion {
    mean_position_world_m: Vector3<f64>,
    heave: ThreeSinusoids,
    roll: ThreeSinusoids,
    pitch: ThreeSinusoids,
}

impl DeckMotion {
    /// Builds the motion; the phases come from the stream of
    /// (`scenario_seed`, deck, 0), drawn in the order heave, roll, pitch,
    /// fundamental first.
    pub(crate) fn new(config: &DeckConfig, scenario_seed: u64) -> Self {
        let mut rng = stream_rng(scenario_seed, SourceKind::Deck, 0);
        let mut draw_phases =
            || [0; 3].map(|_| std::f64::consts::TAU * unit_interval(rng.next_u64()));
        let motion = config.sea_state.motion();
        let channel = |amplitude: f64, period_s: f64, phases_rad: [f64; 3]| ThreeSinusoids {
            amplitude,
            fundamental_rad_s: std::f64::consts::TAU / period_s,
            phases_rad,
        };
        let heave = channel(motion.heave_amplitude_m, HEAVE_PERIOD_S, draw_phases());
        let roll = channel(motion.roll_amplitude_rad, ROLL_PERIOD_S, draw_phases());
        let pitch = channel(motion.pitch_amplitude_rad, PITCH_PERIOD_S, draw_phases());
        Self {
            mean_position_world_m: Vector3::from(config.position_world_m),
            heave,
            roll,
            pitch,
        }
    }

    /// The deck at time `t_s`.
    pub(crate) fn state_at(&self, t_s: f64) -> DeckState {
        let (heave_m, heave_rate_m_s) = self.heave.value_and_rate(t_s);
        let (roll_rad, roll_rate_rad_s) = self.roll.value_and_rate(t_s);
        let (pitch_rad, pitch_rate_rad_s) = self.pitch.value_and_rate(t_s);
        DeckState {
            position_world_m: self.mean_position_world_m + Vector3::new(0.0, 0.0, heave_m),
            velocity_world_m_s: Vector3::new(0.0, 0.0, heave_rate_m_s),
            roll_rad,
            pitch_rad,
            roll_rate_rad_s,
            pitch_rate_rad_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deck(sea_state: SeaState, seed: u64) -> DeckMotion {
        DeckMotion::new(
            &DeckConfig {
                sea_state,
                position_world_m: [3.0, -2.0, 1.5],
            },
            seed,
        )
    }

    #[test]
    fn height_at_centre_equals_heave_and_normal_is_unit() {
        let motion = deck(SeaState::Five, 17);
        for step in 0..2_000 {
            let t_s = f64::from(step) * 0.037;
            let state = motion.state_at(t_s);
            let centre = state.position_world_m;
            assert_eq!(centre.x, 3.0);
            assert_eq!(centre.y, -2.0);
            assert!((state.height_at_m(centre.x, centre.y) - centre.z).abs() < 1e-15);
            assert!((state.normal_world().norm() - 1.0).abs() < 1e-15);
            // Every point of the plane is orthogonal to the normal from the centre.
            let point = Vector3::new(
                centre.x + 4.0,
                centre.y - 2.5,
                state.height_at_m(centre.x + 4.0, centre.y - 2.5),
            );
            assert!((point - centre).dot(&state.normal_world()).abs() < 1e-12);
        }
    }

    #[test]
    fn velocities_and_rates_match_central_differences() {
        // Central difference with h = 1e-4 s: truncation error h²/6·|f'''|,
        // for heave ≈ 1e-9·0.8·(2π/3 s)³·1.75 ≈ 1e-8 m/s, and round-off
        // ≈ 1e-16/1e-4 ≈ 1e-12; a 1e-6 tolerance is safely above both and far
        // below the signals (≈ 1 m/s, 0.1 rad/s).
        let motion = deck(SeaState::Five, 23);
        let step_s = 1e-4;
        for sample in 0..500 {
            let t_s = 0.1 + f64::from(sample) * 0.113;
            let before = motion.state_at(t_s - step_s);
            let after = motion.state_at(t_s + step_s);
            let now = motion.state_at(t_s);
            let derivative = |a: f64, b: f64| (b - a) / (2.0 * step_s);
            let numerical_velocity =
                (after.position_world_m - before.position_world_m) / (2.0 * step_s);
            assert!((numerical_velocity - now.velocity_world_m_s).norm() < 1e-6);
            assert!(
                (derivative(before.roll_rad, after.roll_rad) - now.roll_rate_rad_s).abs() < 1e-6
            );
            assert!(
                (derivative(before.pitch_rad, after.pitch_rad) - now.pitch_rate_rad_s).abs() < 1e-6
            );
            // Off-centre surface point: the analytic vertical velocity equals the
            // numerical derivative of height_at_m at that fixed world point.
            let (x_m, y_m) = (3.0 + 5.0, -2.0 - 4.0);
            let numerical_vertical =
                derivative(before.height_at_m(x_m, y_m), after.height_at_m(x_m, y_m));
            assert!((numerical_vertical - now.vertical_velocity_at_m_s(x_m, y_m)).abs() < 1e-6);
        }
    }

    #[test]
    fn amplitudes_scale_with_sea_state_and_stay_within_the_harmonic_bound() {
        let mut previous_peaks = [0.0; 3];
        for sea_state in [SeaState::Three, SeaState::Four, SeaState::Five] {
            let motion = deck(sea_state, 4);
            let amplitudes = sea_state.motion();
            let mut peaks = [0.0_f64; 3];
            for step in 0..120_000 {
                let state = motion.state_at(f64::from(step) * 0.01);
                peaks[0] = peaks[0].max((state.position_world_m.z - 1.5).abs());
                peaks[1] = peaks[1].max(state.roll_rad.abs());
                peaks[2] = peaks[2].max(state.pitch_rad.abs());
            }
            let bounds = [
                amplitudes.heave_amplitude_m,
                amplitudes.roll_amplitude_rad,
                amplitudes.pitch_amplitude_rad,
            ];
            for channel in 0..3 {
                // The peak of the three-sinusoid sum is at most 1.75·A (all in
                // phase) and at least its RMS, A·sqrt((1 + 0.25 + 0.0625)/2)
                // ≈ 0.81·A, over the 20 min window (100 common periods).
                assert!(peaks[channel] <= 1.75 * bounds[channel] + 1e-12);
                assert!(peaks[channel] >= 0.8 * bounds[channel]);
                assert!(peaks[channel] > previous_peaks[channel]);
            }
            previous_peaks = peaks;
        }
    }

    #[test]
    fn phases_are_deterministic_per_seed() {
        let same_a = deck(SeaState::Four, 9).state_at(12.3);
        let same_b = deck(SeaState::Four, 9).state_at(12.3);
        let other = deck(SeaState::Four, 10).state_at(12.3);
        assert_eq!(same_a, same_b);
        assert_ne!(same_a, other);
    }
}
