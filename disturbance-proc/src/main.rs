//! `disturbance-proc`: the disturbance model as a rig process.
//!
//! Per tick: plant state k in → disturbance k out (wind, force, torque,
//! deck), then wake the plant. Event-driven; never paces itself.

use disturbance_proc::{DisturbanceModel, DisturbanceSetup};
use rig_ipc::ipc::CHAIN_BUFFER;
use rig_ipc::process::{relay_loop, run_process};
use rig_msgs::{Disturbance, PlantState, ProcessRole, services};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

const ROLE: ProcessRole = ProcessRole::Disturbance;

fn main() -> std::process::ExitCode {
    run_process(
        ROLE,
        |shell, _run, setup: DisturbanceSetup| {
            let model = DisturbanceModel::from_setup(&setup)?;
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
