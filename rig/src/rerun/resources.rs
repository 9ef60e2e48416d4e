//! How recording shares the machine with the rig it records: every
//! recording thread (the stream's, the recorders', the `.rrd` writers')
//! runs at the lowest CPU priority, and the recording's large buffers stay
//! in the heap instead of being handed back to the kernel after each batch.

/// nice(2) value of every recording thread: the lowest priority.
const RECORDING_NICE: libc::c_int = 19;

/// Largest allocation glibc serves from its heaps instead of a fresh
/// mapping (glibc's own ceiling on 64-bit); set, it also stops glibc from
/// moving the threshold on its own.
#[cfg(all(target_os = "linux", target_env = "gnu", target_pointer_width = "64"))]
const HEAP_SERVED_BYTES: libc::c_int = 32 << 20;

/// Free memory at the top of a heap that glibc keeps instead of handing it
/// back to the kernel.
#[cfg(all(target_os = "linux", target_env = "gnu", target_pointer_width = "64"))]
const HEAP_KEPT_BYTES: libc::c_int = 256 << 20;

/// Keeps the recording's large buffers (a batch's columns, the encoded
/// chunks: 0.1–3 MB each, new every batch) in the heap.
///
/// By default glibc hands free memory at the top of a thread's heap back to
/// the kernel once more than its trim threshold is free, so the next
/// batch's buffers fault their pages in again: `rig sim … --duration-s 100
/// --rerun save` had 11 800 page faults (and 24 `madvise` calls) without
/// this, 3 000 (and 5) with it. Call before any thread starts; best effort
/// (a refused setting only costs speed), glibc on 64-bit Linux only.
pub fn keep_large_buffers_in_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu", target_pointer_width = "64"))]
    // SAFETY: mallopt only changes allocator parameters; no memory passed.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, HEAP_SERVED_BYTES);
        libc::mallopt(libc::M_TRIM_THRESHOLD, HEAP_KEPT_BYTES);
    }
}

/// Lowers the calling thread to the recording's priority, nice 19.
///
/// Recording is throughput work beside a control loop: on a loaded machine
/// (the lockstep rig keeps every core busy) it should take the CPU the rig
/// leaves over, not preempt it. Lockstep still loses nothing (the queues in
/// front of the recording apply backpressure); realtime drops and counts.
/// On Linux nice values are per thread, and threads inherit their creator's.
pub fn lower_own_priority() {
    // SAFETY: plain syscalls on the calling thread's id; no memory passed.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        // Best effort: at normal priority recording only competes more.
        libc::setpriority(libc::PRIO_PROCESS, tid, RECORDING_NICE);
    }
}
