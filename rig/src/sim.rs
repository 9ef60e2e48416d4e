//! The closed loop in one process (`rig sim`).
//!
//! Per tick k, in the order the multi-process rig uses:
//! 1. the plant publishes its state k;
//! 2. the disturbance node computes disturbance k from it, and the
//!    controller computes command k from it (independent of each other);
//! 3. the ESC side answers command k with the rotor speeds for k → k+1;
//! 4. the plant integrates to k+1 with exactly the inputs stamped k.
//!
//! Each node is the same struct the corresponding process wraps, so the
//! in-process loop is the reference the multi-process rig must reproduce
//! bit for bit.

use controller_proc::{ControllerKind, FlightController};
use disturbance_proc::DisturbanceModel;
use esc_bridge::SimEscBank;
use plant_proc::{PlantNode, StaleInput};
use rig_msgs::{Disturbance, EscFeedback, InvalidField, MotorCommand, PlantState};

use rig_scenario::Scenario;

/// Everything exchanged during one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickRecord {
    /// Plant state k, which the other three were computed from.
    pub plant: PlantState,
    /// Disturbance k, computed from that state (input of the step k → k+1).
    pub disturbance: Disturbance,
    /// Motor command k, computed from that state.
    pub command: MotorCommand,
    /// The ESC side's answer to command k: the rotor speeds for k → k+1.
    pub esc: EscFeedback,
}

/// The four nodes of the rig, chained in one process.
#[derive(Clone, Debug)]
pub struct Simulation {
    plant: PlantNode,
    disturbance: DisturbanceModel,
    controller: FlightController,
    esc: SimEscBank,
    ticks: u64,
}

/// The plant node of a scenario, built from the same setup `plant-proc`
/// receives.
pub fn build_plant(scenario: &Scenario) -> Result<PlantNode, InvalidField> {
    PlantNode::from_setup(&scenario.plant_setup())
}

/// The disturbance node of a scenario.
pub fn build_disturbance(scenario: &Scenario) -> Result<DisturbanceModel, InvalidField> {
    DisturbanceModel::from_setup(&scenario.disturbance_setup())
}

/// The controller of a scenario, initialised on the plant's initial state.
pub fn build_controller(scenario: &Scenario) -> Result<FlightController, InvalidField> {
    Ok(FlightController::from_setup(&scenario.controller_setup()?))
}

/// The simulated ESC bank of a scenario.
pub fn build_esc(scenario: &Scenario) -> SimEscBank {
    SimEscBank::from_setup(&scenario.esc_setup(None))
}

impl Simulation {
    /// Builds every node from a validated scenario.
    pub fn new(scenario: &Scenario) -> Result<Self, InvalidField> {
        Ok(Self {
            plant: build_plant(scenario)?,
            disturbance: build_disturbance(scenario)?,
            controller: build_controller(scenario)?,
            esc: build_esc(scenario),
            ticks: scenario.ticks(),
        })
    }

    /// The attitude law the controller runs.
    pub fn controller_kind(&self) -> ControllerKind {
        self.controller.kind()
    }

    /// Total ticks of the scenario.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The tick the next [`Self::step`] computes.
    pub fn tick(&self) -> u64 {
        self.plant.tick()
    }

    /// Earliest event or gust start of the disturbance model, s (`None`
    /// without either): where recovery is measured from by default.
    pub fn disturbance_onset_s(&self) -> Option<f64> {
        self.disturbance.onset_s()
    }

    /// One tick of the chain.
    pub fn step(&mut self) -> Result<TickRecord, StaleInput> {
        let plant = self.plant.publish();
        let disturbance = self.disturbance.sample_for(&plant);
        let command = self.controller.update_from_state(&plant);
        let esc = self.esc.update(&command);
        self.plant.advance(&disturbance, &esc)?;
        Ok(TickRecord {
            plant,
            disturbance,
            command,
            esc,
        })
    }
}
