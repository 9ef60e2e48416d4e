//! The tick loop allocates nothing in steady state: a counting global
//! allocator around `Simulation::step`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use controller_proc::ControllerKind;
use rig::Scenario;
use rig::sim::Simulation;
use rig_tests::scenario_path;

struct CountingAllocator;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, pointer: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(pointer, layout) }
    }

    unsafe fn realloc(&self, pointer: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(pointer, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn simulation_step_does_not_allocate() {
    // One test function only: the counter is process-wide.
    for name in ["hover-waves", "ship-deck", "gust-1cos"] {
        let scenario = Scenario::load(&scenario_path(name)).unwrap();
        for kind in ControllerKind::ALL {
            let mut simulation = Simulation::new(&scenario.with_controller(kind)).unwrap();
            for _ in 0..100 {
                simulation.step().unwrap();
            }
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            for _ in 100..simulation.ticks() {
                std::hint::black_box(simulation.step().unwrap());
            }
            let allocated = ALLOCATIONS.load(Ordering::Relaxed) - before;
            assert_eq!(
                allocated,
                0,
                "{name} / {}: {allocated} allocations",
                kind.name()
            );
        }
    }
    // The counter works.
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    std::hint::black_box(vec![1u8; 16]);
    assert!(ALLOCATIONS.load(Ordering::Relaxed) > before);
}
