//! `controller-proc`: the flight controller as a rig process.
//!
//! Per tick: plant state k in → motor command k out, then wake the ESC
//! bridge. Event-driven; never paces itself.

use clap::Parser;
use rig::process::{ProcessTiming, RunArgs, run_process};
use rig::sim::build_controller;
use rig_ipc::ipc::{self, CHAIN_BUFFER};
use rig_ipc::realtime::monotonic_now_ns;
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
        |shell, run, start, (mut controller, states, output, esc)| {
            let mut timing = ProcessTiming::new(run, start, ROLE);
            let mut tick = 0;
            while tick < start.ticks {
                let waiting_since = monotonic_now_ns();
                let state = shell.await_input(&states, tick, ProcessRole::Plant)?;
                timing.skipped(tick, state.stamp.tick)?;
                tick = state.stamp.tick;
                let release = timing.release(tick, waiting_since);
                let command = controller.update_from_state(&state);
                ipc::send(&output, command, "motor command")?;
                esc.wake()?;
                timing.record(tick, &release, monotonic_now_ns())?;
                tick += 1;
            }
            Ok(timing.report())
        },
    )
}
