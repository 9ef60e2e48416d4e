//! The tick loop allocates nothing in steady state: a counting global
//! allocator around `Simulation::step`.
//!
//! The count is per thread. libtest's main thread finishes its own
//! bookkeeping for the test thread it just spawned while the test already
//! runs; on a loaded machine that lands inside the measured window (4
//! allocations, in 1 of 5 runs while a build ran), and those are not the
//! loop's.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use controller_proc::ControllerKind;
use rig::Scenario;
use rig::sim::Simulation;
use rig_tests::scenario_path;

thread_local! {
    // Const-initialised and without Drop: touching it never allocates.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: a thread being torn down has no locals left.
    let _ = ALLOCATIONS.try_with(|count| count.set(count.get() + 1));
}

/// Allocations made by the calling thread so far.
fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// Forwards to the system allocator and counts allocations per thread.
struct ThreadCountingAllocator;

// SAFETY: every method forwards to `System` with the caller's arguments; the
// counter does not touch the memory.
unsafe impl GlobalAlloc for ThreadCountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
}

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
