//! The disturbance model as a node of the tick chain: plant state k in,
//! [`rig_msgs::Disturbance`] k out. The in-process loop and the
//! `disturbance-proc` process both call exactly this.

use nalgebra::Vector3;
use rig_msgs::{DeckObservation, Disturbance, PlantState, Stamp, tick_time_s};

use crate::{DisturbanceModel, VehicleKinematics};

impl DisturbanceModel {
    /// Disturbance k from plant state k (true kinematics: the environment
    /// acts on the real vehicle, not on what its sensors think).
    pub fn sample_for(&mut self, state: &PlantState) -> Disturbance {
        let tick = state.stamp.tick;
        let vehicle = VehicleKinematics {
            position_world_m: Vector3::from(state.truth.position_world_m),
            velocity_world_m_s: Vector3::from(state.truth.velocity_world_m_s),
        };
        let sample = self.update(tick, tick_time_s(tick), &vehicle);
        Disturbance {
            stamp: Stamp::new(tick, tick),
            wind_world_m_s: sample.wind_world_m_s.into(),
            force_world_n: sample.force_world_n.into(),
            torque_body_n_m: sample.torque_body_n_m.into(),
            deck: sample
                .deck
                .map_or_else(DeckObservation::default, |deck| deck.to_observation(tick)),
            // The shell fills it in: a pure node has no clock.
            timing: Default::default(),
        }
    }
}
