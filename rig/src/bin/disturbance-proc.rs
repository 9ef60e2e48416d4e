//! `disturbance-proc`: the disturbance model as a rig process.
//!
//! Per tick: plant state k in → disturbance k out (wind, force, torque,
//! deck), then wake the plant. Event-driven; never paces itself.

use clap::Parser;
use rig::process::{RunArgs, relay_loop, run_process};
use rig::sim::build_disturbance;
use rig_ipc::ipc::CHAIN_BUFFER;
use rig_msgs::{Disturbance, PlantState, ProcessRole, services};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

#[derive(Parser)]
#[command(
    name = "disturbance-proc",
    version,
    about = "quadrig disturbance process"
)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

const ROLE: ProcessRole = ProcessRole::Disturbance;

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_process(
        ROLE,
        &args.run,
        |shell, run| {
            let model = build_disturbance(&run.scenario)?;
            let states = shell
                .node
                .subscriber::<PlantState>(services::PLANT_STATE, CHAIN_BUFFER)?;
            let output = shell.node.publisher::<Disturbance>(services::DISTURBANCE)?;
            let plant = shell.node.waker(ProcessRole::Plant)?;
            Ok((model, states, output, plant))
        },
        |shell, run, start, (model, states, output, plant)| {
            relay_loop(
                shell,
                run,
                start,
                ROLE,
                (&*states, ProcessRole::Plant),
                (&*output, "disturbance"),
                plant,
                |state| Ok(model.sample_for(state)),
            )
        },
    )
}
