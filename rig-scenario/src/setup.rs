//! Each process's resolved configuration, taken from a validated scenario.
//! The in-process loop (`rig sim`) builds its nodes from exactly these, so
//! the two modes cannot drift apart.

use controller_proc::ControllerSetup;
use disturbance_proc::DisturbanceSetup;
use esc_bridge::MotorParams;
use esc_bridge::setup::{CanSetup, EmulatorSetup, EscSetup};
use plant_proc::{PlantNode, PlantSetup};
use rig_msgs::InvalidField;

use crate::Scenario;

impl Scenario {
    /// What the plant is built from.
    pub fn plant_setup(&self) -> PlantSetup {
        PlantSetup {
            vehicle: self.vehicle.clone(),
            initial: self.initial.clone(),
            sensors: self.sensors.clone(),
            seed: self.scenario.seed,
            plant_substeps: self.simulation.plant_substeps,
        }
    }

    /// What the disturbance model is built from.
    pub fn disturbance_setup(&self) -> DisturbanceSetup {
        DisturbanceSetup {
            disturbance: self.disturbance.clone(),
            seed: self.scenario.seed,
        }
    }

    /// What the controller is built from: its tuning, the reference, its
    /// model of the airframe and the plant's initial state (the plant is
    /// built to read it, so the controller starts from exactly the state
    /// the plant publishes at tick 0).
    pub fn controller_setup(&self) -> Result<ControllerSetup, InvalidField> {
        let initial_state = PlantNode::from_setup(&self.plant_setup())?
            .quadrotor()
            .vehicle_state();
        Ok(ControllerSetup {
            controller: self.controller.clone(),
            reference: self.reference.clone(),
            model: self.controller_model(),
            initial_state,
        })
    }

    /// The motor model of the scenario's ESCs and their initial speed
    /// (hover, matching the plant's initial specific force). The simulated
    /// bank and the CAN ESC emulator use exactly this.
    pub fn esc_motor(&self) -> (MotorParams, f64) {
        let rotor = &self.vehicle.rotor;
        (
            MotorParams {
                min_speed_rad_s: rotor.min_speed_rad_s,
                max_speed_rad_s: rotor.max_speed_rad_s,
                time_constant_s: rotor.time_constant_s,
            },
            self.vehicle.hover_speed_rad_s(),
        )
    }

    /// The emulated ESCs (`esc-sim`) of this scenario's motors on
    /// `interface`, with the emulator's defaults.
    pub fn emulator_setup(&self, interface: String) -> EmulatorSetup {
        let (motor, initial_speed_rad_s) = self.esc_motor();
        EmulatorSetup::new(interface, motor, initial_speed_rad_s)
    }

    /// What the ESC process is built from; `can` is the bench's CAN side
    /// (none: the simulated bank).
    pub fn esc_setup(&self, can: Option<CanSetup>) -> EscSetup {
        let (motor, initial_speed_rad_s) = self.esc_motor();
        EscSetup {
            motor,
            initial_speed_rad_s,
            can,
        }
    }
}
