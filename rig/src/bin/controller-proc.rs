//! `controller-proc`: the flight controller as a rig process.
//!
//! Per tick: plant state k in → motor command k out, then wake the ESC
//! bridge. Event-driven; never paces itself.

use clap::Parser;
use rig::process::{RunArgs, relay_loop, run_process};
use rig::sim::build_controller;
use rig_ipc::ipc::CHAIN_BUFFER;
use rig_msgs::{MotorCommand, PlantState, ProcessRole, services};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

#[derive(Parser)]
#[command(
    name = "controller-proc",
    version,
    about = "quadrig controller process"
)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

const ROLE: ProcessRole = ProcessRole::Controller;

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_process(
        ROLE,
        &args.run,
        |shell, run| {
            let controller = build_controller(&run.scenario)?;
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
