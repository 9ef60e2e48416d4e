//! `controller-proc`: the flight controller as a rig process.
//!
//! Per tick: plant state k in → motor command k out, then wake the ESC
//! bridge. Event-driven; never paces itself.

use controller_proc::{ControllerSetup, FlightController};
use rig_ipc::ipc::CHAIN_BUFFER;
use rig_ipc::process::{relay_loop, run_process};
use rig_msgs::{MotorCommand, PlantState, ProcessRole, services};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

const ROLE: ProcessRole = ProcessRole::Controller;

fn main() -> std::process::ExitCode {
    run_process(
        ROLE,
        |shell, _run, setup: ControllerSetup| {
            let controller = FlightController::from_setup(&setup);
            let states = shell
                .node
                .subscriber::<PlantState>(services::PLANT_STATE, CHAIN_BUFFER)?;
            let output = shell
                .node
                .publisher::<MotorCommand>(services::MOTOR_COMMAND)?;
            let esc = shell.node.waker(ProcessRole::EscBridge)?;
            Ok((controller, states, output, esc))
        },
        |shell, run, start, (controller, states, output, esc)| {
            relay_loop(
                shell,
                run,
                start,
                ROLE,
                (&*states, ProcessRole::Plant),
                (&*output, "motor command"),
                esc,
                |state| Ok(controller.update_from_state(state)),
            )
        },
    )
}
