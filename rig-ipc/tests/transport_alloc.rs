//! What the iceoryx2 operations of the tick loop allocate in steady state,
//! measured with the rig's counting allocator on a private rig id.
//!
//! Publish, receive, notify and wait allocate nothing. Publishing did
//! allocate one small block per sample in iceoryx2 0.10.0 as released: its
//! `loan_uninit` put every loaned sample's `ChunkMutSharedState` behind a
//! fresh reference count (`send_copy` loans too). The workspace builds
//! iceoryx2 with that state inline for fixed-size samples
//! (`vendor/README.md`); this test is what fails if the patch is lost, e.g.
//! in an upgrade.

use core::time::Duration;

use rig_ipc::alloc::{CountingAllocator, allocations};
use rig_ipc::ipc::{self, CHAIN_BUFFER, RigNode};
use rig_msgs::{PlantState, ProcessRole, Stamp, services};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const ITERATIONS: u64 = 200;

/// Allocations made by `operation` over [`ITERATIONS`] calls after a warm-up.
fn measure(mut operation: impl FnMut(u64)) -> u64 {
    for warmup in 0..10 {
        operation(warmup);
    }
    let before = allocations();
    for index in 0..ITERATIONS {
        operation(10 + index);
    }
    allocations() - before
}

#[test]
fn tick_loop_transport_allocations() {
    let rig_id = format!("alloc{}", std::process::id());
    let node = RigNode::new(&rig_id, ProcessRole::Plant).unwrap();
    let publisher = node.publisher::<PlantState>(services::PLANT_STATE).unwrap();
    let subscriber = node
        .subscriber::<PlantState>(services::PLANT_STATE, CHAIN_BUFFER)
        .unwrap();
    let inbox = node.inbox(ProcessRole::Controller).unwrap();
    let waker = node.waker(ProcessRole::Controller).unwrap();

    let mut receive_allocations = 0;
    let send_allocations = measure(|tick| {
        let state = PlantState {
            stamp: Stamp::new(tick, tick),
            ..Default::default()
        };
        ipc::send(&publisher, state, "state").unwrap();
        let before = allocations();
        let received = ipc::receive(&subscriber, "state").unwrap();
        receive_allocations += allocations() - before;
        assert_eq!(received.map(|state| state.stamp.tick), Some(tick));
    }) - receive_allocations;
    let event_allocations = measure(|_| {
        waker.wake().unwrap();
        inbox.wait(Duration::from_millis(10)).unwrap();
    });

    drop((publisher, subscriber, inbox, waker, node));
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for entry in entries.flatten() {
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(&rig_ipc::ipc::rig_prefix(&rig_id))
            {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
    assert_eq!(receive_allocations, 0, "receive allocates");
    assert_eq!(event_allocations, 0, "notify + wait allocate");
    assert_eq!(
        send_allocations, 0,
        "publishing allocates ({send_allocations} in {ITERATIONS} sends): is vendor/iceoryx2 still patched?"
    );
}
