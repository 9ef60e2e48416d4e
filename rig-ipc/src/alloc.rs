//! A counting global allocator for the process binaries, so every run can
//! report how many heap allocations its tick loop made (the contract is
//! zero in steady state).
//!
//! The count is one relaxed atomic increment per allocation: cheap enough to
//! leave on in production builds, and it sees every allocation of the
//! process, including those of iceoryx2 and the standard library.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// Whether [`TRACE_ENV`] asked for traces ([`read_trace_env`]).
static TRACE_REQUESTED: AtomicBool = AtomicBool::new(false);

/// How many more allocations print their backtrace (0: tracing off).
static TRACES_LEFT: AtomicU32 = AtomicU32::new(0);

/// Backtraces printed when [`TRACE_ENV`] is set: enough to tell the
/// sites apart, few enough that a loop allocating every tick stays usable.
const MAX_TRACES: u32 = 8;

/// The environment variable that turns tracing on for a process: each of
/// the first eight (`MAX_TRACES`) allocations after [`trace_from_now`]
/// prints its backtrace to standard error.
pub const TRACE_ENV: &str = "QUADRIG_TRACE_LOOP_ALLOCATIONS";

thread_local! {
    /// Set while this thread prints a trace: the printing allocates too, and
    /// those allocations must not trace themselves.
    static TRACING: Cell<bool> = const { Cell::new(false) };
}

/// Counts one allocation and, when tracing, prints where it came from (the
/// printing's own allocations are not counted).
fn count() {
    if TRACES_LEFT.load(Ordering::Relaxed) == 0 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        return;
    }
    // `try_with`: a thread being torn down has no locals left.
    let traced = TRACING.try_with(|tracing| {
        if tracing.replace(true) {
            return;
        }
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let left = TRACES_LEFT.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |left| {
            left.checked_sub(1)
        });
        if left.is_ok() {
            let trace = std::backtrace::Backtrace::force_capture();
            eprintln!("allocation in the tick loop:\n{trace}");
        }
        tracing.set(false);
    });
    if traced.is_err() {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

/// From now on, if [`TRACE_ENV`] was set when [`read_trace_env`] ran, the
/// next allocations print their backtraces (call where steady state begins).
pub fn trace_from_now() {
    if TRACE_REQUESTED.load(Ordering::Relaxed) {
        TRACES_LEFT.store(MAX_TRACES, Ordering::Relaxed);
    }
}

/// Stops the tracing [`trace_from_now`] started (call where the loop ends:
/// what the process does afterwards may allocate).
pub fn stop_tracing() {
    TRACES_LEFT.store(0, Ordering::Relaxed);
}

/// Reads [`TRACE_ENV`] (before the loop: reading the environment allocates).
pub fn read_trace_env() {
    let requested = std::env::var_os(TRACE_ENV).is_some_and(|value| value != "0");
    TRACE_REQUESTED.store(requested, Ordering::Relaxed);
}

/// Forwards to the system allocator and counts allocations and reallocations.
pub struct CountingAllocator;

// SAFETY: every method forwards to `System` with the caller's arguments; the
// counter does not touch the memory.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, pointer: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(pointer, layout) }
    }

    unsafe fn realloc(&self, pointer: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: as above.
        unsafe { System.realloc(pointer, layout, new_size) }
    }
}

/// Allocations made by this process so far (0 forever unless the binary
/// installed [`CountingAllocator`] as its global allocator).
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

thread_local! {
    /// Allocations of this thread, for [`ThreadCountingAllocator`].
    // Const-initialised and without Drop: touching it never allocates.
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Forwards to the system allocator and counts allocations per thread:
/// for tests that prove a loop allocates nothing while other threads of
/// the same process (libtest's, other tests') do as they please.
pub struct ThreadCountingAllocator;

fn count_on_this_thread() {
    // `try_with`: a thread being torn down has no locals left.
    let _ = THREAD_ALLOCATIONS.try_with(|count| count.set(count.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments; the
// counter does not touch the memory.
unsafe impl GlobalAlloc for ThreadCountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_on_this_thread();
        // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_on_this_thread();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_on_this_thread();
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations the calling thread made so far under
/// [`ThreadCountingAllocator`].
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.with(Cell::get)
}
