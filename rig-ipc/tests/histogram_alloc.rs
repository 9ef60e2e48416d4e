//! `LatencyHistogram` allocates only in `new()`: recording, merging,
//! percentiles, summaries and clearing must not touch the allocator, so the
//! histogram can live inside a 1 kHz tick loop.
//!
//! A counting global allocator counts allocations made by *this* thread
//! while a thread-local switch is on, so the test harness's own threads
//! cannot disturb the count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use rig_ipc::realtime::{LatencyHistogram, LatencySummary};

struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note_allocation() {
    // `try_with`: the allocator may run during thread teardown.
    let counting = COUNTING.try_with(Cell::get).unwrap_or(false);
    if counting {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Allocations made by this thread while running `f`.
fn allocations_during<T>(f: impl FnOnce() -> T) -> (u64, T) {
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (ALLOCATIONS.with(Cell::get), out)
}

#[test]
fn the_counter_sees_allocations() {
    // Without this the other test could pass with a broken counter.
    let (n, v) = allocations_during(|| vec![1u8; 64]);
    assert!(n >= 1, "counting allocator saw {n} allocations");
    assert_eq!(v.len(), 64);
    let (n, h) = allocations_during(LatencyHistogram::new);
    assert!(n >= 1, "new() is expected to allocate its bins once");
    assert_eq!(h.count(), 0);
}

#[test]
fn record_merge_percentile_summary_allocate_nothing() {
    let mut a = LatencyHistogram::new();
    let mut b = LatencyHistogram::new();
    let (n, summary): (u64, LatencySummary) = allocations_during(|| {
        for i in 0..100_000u64 {
            // in range, exact bin edges, overflow and the extremes
            a.record(i * 137);
            b.record(i % 13 * 1_000_000);
        }
        a.record(0);
        a.record(u64::MAX);
        a.merge(&b);
        let p50 = a.percentile_ns(0.5);
        let p99 = a.percentile_ns(0.99);
        let p_nan = a.percentile_ns(f64::NAN);
        assert!(p_nan <= p50 && p50 <= p99);
        let s = a.summary();
        b.clear();
        s
    });
    assert_eq!(n, 0, "the histogram allocated {n} times after new()");
    assert_eq!(summary.count, 200_002);
    assert_eq!(b.count(), 0);
}
