//! `controller-proc`: the flight controller as a rig process.
//!
//! Per tick: plant state k in → motor command k out, then wake the ESC
//! bridge. Event-driven; never paces itself.

use controller_proc::{ControllerSetup, FlightController};
use rig_ipc::process::run_relay;
use rig_msgs::{MotorCommand, PlantState, ProcessRole, services};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

fn main() -> std::process::ExitCode {
    run_relay(
        ProcessRole::Controller,
        (services::PLANT_STATE, ProcessRole::Plant),
        (services::MOTOR_COMMAND, "motor command"),
        ProcessRole::EscBridge,
        |setup: ControllerSetup| Ok(FlightController::from_setup(&setup)),
        |controller, state: &PlantState| -> MotorCommand { controller.update_from_state(state) },
    )
}
