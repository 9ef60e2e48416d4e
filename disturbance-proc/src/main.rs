//! `disturbance-proc`: the disturbance model as a rig process.
//!
//! Per tick: plant state k in → disturbance k out (wind, force, torque,
//! deck), then wake the plant. Event-driven; never paces itself.

use disturbance_proc::{DisturbanceModel, DisturbanceSetup};
use rig_ipc::process::run_relay;
use rig_msgs::{Disturbance, PlantState, ProcessRole, services};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

fn main() -> std::process::ExitCode {
    run_relay(
        ProcessRole::Disturbance,
        (services::PLANT_STATE, ProcessRole::Plant),
        (services::DISTURBANCE, "disturbance"),
        ProcessRole::Plant,
        |setup: DisturbanceSetup| Ok(DisturbanceModel::from_setup(&setup)?),
        |model, state: &PlantState| -> Disturbance { model.sample_for(state) },
    )
}
