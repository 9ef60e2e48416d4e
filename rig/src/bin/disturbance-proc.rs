//! `disturbance-proc`: the disturbance model as a rig process.
//!
//! Per tick: plant state k in → disturbance k out (wind, force, torque,
//! deck), then wake the plant. Event-driven; never paces itself.

use clap::Parser;
use rig::process::{ProcessTiming, RunArgs, run_process};
use rig::sim::build_disturbance;
use rig_ipc::ipc::{self, CHAIN_BUFFER};
use rig_ipc::realtime::monotonic_now_ns;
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
        |shell, run, start, (mut model, states, output, plant)| {
            let mut timing = ProcessTiming::new(run, start, ROLE);
            let mut tick = 0;
            while tick < start.ticks {
                let waiting_since = monotonic_now_ns();
                let state = shell.await_input(&states, tick, ProcessRole::Plant)?;
                timing.skipped(tick, state.stamp.tick)?;
                tick = state.stamp.tick;
                let release = timing.release(tick, waiting_since);
                let disturbance = model.sample_for(&state);
                ipc::send(&output, disturbance, "disturbance")?;
                plant.wake()?;
                timing.record(tick, &release, monotonic_now_ns())?;
                tick += 1;
            }
            Ok(timing.report())
        },
    )
}
