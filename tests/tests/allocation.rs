//! The tick loop allocates nothing in steady state: a counting global
//! allocator around `Simulation::step`.
//!
//! The count is per thread. libtest's main thread finishes its own
//! bookkeeping for the test thread it just spawned while the test already
//! runs; on a loaded machine that lands inside the measured window (4
//! allocations, in 1 of 5 runs while a build ran), and those are not the
//! loop's.

use controller_proc::ControllerKind;
use rig::Scenario;
use rig::sim::Simulation;
use rig_ipc::alloc::{ThreadCountingAllocator, thread_allocations as allocations};
use rig_tests::scenario_path;

#[global_allocator]
static GLOBAL: ThreadCountingAllocator = ThreadCountingAllocator;

#[test]
fn simulation_step_does_not_allocate() {
    for name in ["hover-waves", "ship-deck", "gust-1cos"] {
        let scenario = Scenario::load(&scenario_path(name)).unwrap();
        for kind in ControllerKind::ALL {
            let mut simulation = Simulation::new(&scenario.with_controller(kind)).unwrap();
            for _ in 0..100 {
                simulation.step().unwrap();
            }
            let before = allocations();
            for _ in 100..simulation.ticks() {
                std::hint::black_box(simulation.step().unwrap());
            }
            let allocated = allocations() - before;
            assert_eq!(
                allocated,
                0,
                "{name} / {}: {allocated} allocations",
                kind.name()
            );
        }
    }
    // The counter works.
    let before = allocations();
    std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before);
}
