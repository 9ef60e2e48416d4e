//! The plant as a node of the tick chain.
//!
//! [`PlantNode::publish`] gives plant state k; [`PlantNode::advance`]
//! integrates to k+1 with *exactly* the disturbance and ESC feedback stamped
//! k — an input from another tick is refused, never silently used. The
//! in-process loop and the `plant-proc` process both drive this struct.
//!
//! The ship deck the plant receives with disturbance k is relayed in plant
//! state k+1, so the controller sees the deck one tick late, the way a deck
//! motion link would deliver it, while the chain stays strictly ordered.

use nalgebra::Vector3;
use rig_msgs::{
    DeckObservation, DeckState, Disturbance, EscFeedback, PlantState, Stamp, TICK_PERIOD_S,
};

use crate::{
    ForceInputs, InitialState, Quadrotor, SensorModel, SensorParams, StepInputs, SurfaceSample,
    VehicleParams,
};
use rig_msgs::InvalidField;
use serde::{Deserialize, Serialize};

/// An input whose stamp does not belong to the tick being integrated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("plant at tick {expected} received {input} stamped tick {received}")]
pub struct StaleInput {
    /// Which input was refused: `disturbance` or `ESC feedback`.
    pub input: &'static str,
    /// The tick the plant is integrating from.
    pub expected: u64,
    /// The tick the input was stamped with.
    pub received: u64,
}

/// Everything the plant node is built from, as the launcher resolved it
/// from the scenario (`plant-proc` receives exactly this).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSetup {
    /// The airframe, rotors and aerodynamics.
    pub vehicle: VehicleParams,
    /// State at tick 0.
    pub initial: InitialState,
    /// The sensor model (off by default).
    pub sensors: SensorParams,
    /// The scenario seed (the sensor noise streams derive from it).
    pub seed: u64,
    /// RK4 substeps per 1 ms tick, 1..=100.
    pub plant_substeps: u32,
}

/// Quadrotor, sensors and the deck relay.
#[derive(Clone, Debug)]
pub struct PlantNode {
    quadrotor: Quadrotor,
    sensors: SensorModel,
    tick: u64,
    relayed_deck: DeckObservation,
}

impl PlantNode {
    /// A node at tick 0; `substeps` RK4 substeps per tick (1..=100). Fails
    /// when a parameter is out of range.
    pub fn new(
        params: &VehicleParams,
        initial: &InitialState,
        sensors: &SensorParams,
        scenario_seed: u64,
        substeps: u32,
    ) -> Result<Self, InvalidField> {
        sensors.validate()?;
        Ok(Self {
            quadrotor: Quadrotor::new(params, initial, substeps)?,
            sensors: SensorModel::new(sensors, scenario_seed),
            tick: 0,
            relayed_deck: DeckObservation::default(),
        })
    }

    /// The node of a resolved setup.
    pub fn from_setup(setup: &PlantSetup) -> Result<Self, InvalidField> {
        Self::new(
            &setup.vehicle,
            &setup.initial,
            &setup.sensors,
            setup.seed,
            setup.plant_substeps,
        )
    }

    /// The tick of the next [`Self::publish`]: the number of steps taken.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The simulated vehicle.
    pub fn quadrotor(&self) -> &Quadrotor {
        &self.quadrotor
    }

    /// Plant state k. Draws this tick's sensor noise: call once per tick.
    pub fn publish(&mut self) -> PlantState {
        let truth = self.quadrotor.vehicle_state();
        PlantState {
            stamp: Stamp::new(self.tick, self.tick.saturating_sub(1)),
            truth,
            measured: self.sensors.measure(&truth),
            rotor_speed_rad_s: self.quadrotor.rotor_speed_rad_s(),
            contact: self.quadrotor.contact(),
            deck: self.relayed_deck,
            // The shell fills it in: a pure node has no clock.
            timing: Default::default(),
        }
    }

    /// Integrates from k to k+1 with the inputs stamped k.
    pub fn advance(
        &mut self,
        disturbance: &Disturbance,
        esc: &EscFeedback,
    ) -> Result<(), StaleInput> {
        for (input, stamp) in [
            ("disturbance", disturbance.stamp),
            ("ESC feedback", esc.stamp),
        ] {
            if stamp.tick != self.tick {
                return Err(StaleInput {
                    input,
                    expected: self.tick,
                    received: stamp.tick,
                });
            }
        }
        let position = self.quadrotor.rigid_body().position_world_m;
        // Surface under the vehicle at the end of the step: the deck plane
        // moved on by one step of its own velocity, or flat ground at z = 0.
        let surface = match DeckState::from_observation(&disturbance.deck) {
            Some(deck) => {
                let vertical_velocity_m_s = deck.vertical_velocity_at_m_s(position.x, position.y);
                SurfaceSample {
                    height_m: deck.height_at_m(position.x, position.y)
                        + vertical_velocity_m_s * TICK_PERIOD_S,
                    vertical_velocity_m_s,
                }
            }
            None => SurfaceSample::default(),
        };
        let inputs = StepInputs {
            forces: ForceInputs {
                rotor_speed_rad_s: esc.rotor_speed_rad_s,
                wind_world_m_s: Vector3::from(disturbance.wind_world_m_s),
                force_world_n: Vector3::from(disturbance.force_world_n),
                torque_body_n_m: Vector3::from(disturbance.torque_body_n_m),
            },
            surface,
        };
        self.quadrotor.step(&inputs, TICK_PERIOD_S);
        self.relayed_deck = disturbance.deck;
        self.tick += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_inputs_from_another_tick() {
        let mut node = PlantNode::new(
            &VehicleParams::default(),
            &InitialState::default(),
            &SensorParams::default(),
            1,
            1,
        )
        .unwrap();
        let state = node.publish();
        assert_eq!(state.stamp.tick, 0);
        let disturbance = Disturbance {
            stamp: Stamp::new(0, 0),
            ..Default::default()
        };
        let stale = EscFeedback {
            stamp: Stamp::new(3, 3),
            ..Default::default()
        };
        let error = node.advance(&disturbance, &stale).unwrap_err();
        assert_eq!(
            (error.input, error.expected, error.received),
            ("ESC feedback", 0, 3)
        );
        assert_eq!(node.tick(), 0);
        let fresh = EscFeedback {
            stamp: Stamp::new(0, 0),
            ..Default::default()
        };
        node.advance(&disturbance, &fresh).unwrap();
        assert_eq!(node.publish().stamp.tick, 1);
    }
}
