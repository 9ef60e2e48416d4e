//! Allocation end to end on frames: allocatees and the allocator exchange
//! CAN frames through the codec (anonymous requests, named answers) on a
//! simulated bus with a 1 ms clock.

use super::*;
use crate::dronecan::protocol::{Allocation, BoundedBytes, UniqueId};
use crate::dronecan::{
    CanFrame, Message, NodeHealth, NodeId, NodeMode, NodeStatus, Port, Priority, Receiver,
    TransferId, Transmitter, encode_anonymous,
};

const SERVER: u8 = 1;

fn node(id: u8) -> NodeId {
    NodeId::new(id).unwrap()
}

fn uid(tag: u8) -> UniqueId {
    core::array::from_fn(|i| tag.wrapping_mul(31).wrapping_add(i as u8 * 7))
}

fn listener() -> Receiver {
    Receiver::for_node(
        node(SERVER),
        &[
            (
                Port::Message(Allocation::DATA_TYPE_ID),
                Allocation::SIGNATURE,
            ),
            (
                Port::Message(NodeStatus::DATA_TYPE_ID),
                NodeStatus::SIGNATURE,
            ),
        ],
    )
    .unwrap()
}

fn config() -> AllocatorConfig {
    AllocatorConfig {
        own_node_id: node(SERVER),
        discovery_us: DEFAULT_DISCOVERY_US,
    }
}

/// One allocator (unless `None`) and allocatees on one bus.
struct Bus {
    allocator: Option<(Allocator, Receiver, Transmitter)>,
    nodes: Vec<(Allocatee, Receiver)>,
    events: Vec<AllocatorEvent>,
    answers: usize,
    now_us: u64,
}

impl Bus {
    fn new(allocator: Option<Allocator>, unique_ids: &[(UniqueId, u8)]) -> Self {
        Self {
            allocator: allocator.map(|a| (a, listener(), Transmitter::new(node(SERVER)))),
            nodes: unique_ids
                .iter()
                .map(|&(id, preferred)| (Allocatee::new(id, preferred, 0), listener()))
                .collect(),
            events: Vec::new(),
            answers: 0,
            now_us: 0,
        }
    }

    /// Delivers `frame` from sender `from` (`None`: the allocator) to
    /// everyone else.
    fn deliver(&mut self, frame: &CanFrame, from: Option<usize>) {
        let now = self.now_us;
        let mut answers = Vec::new();
        if from.is_some()
            && let Some((allocator, receiver, transmitter)) = &mut self.allocator
            && let Ok(Some(transfer)) = receiver.accept(frame, now)
        {
            let output = allocator.handle(&transfer, now);
            self.events.extend(output.event);
            if let Some(answer) = output.answer {
                answers.push(transmitter.broadcast(&answer, Priority::LOW).unwrap());
            }
        }
        for (index, (allocatee, receiver)) in self.nodes.iter_mut().enumerate() {
            if Some(index) == from {
                continue;
            }
            if let Ok(Some(transfer)) = receiver.accept(frame, now)
                && let Ok(message) = transfer.decode::<Allocation>()
            {
                allocatee.handle(&message, transfer.source(), now);
            }
        }
        for frames in answers {
            self.answers += 1;
            for frame in &frames {
                self.deliver(frame, None);
            }
        }
    }

    /// Runs the 1 ms clock until every node has an ID or `limit_us`.
    fn run(&mut self, limit_us: u64) {
        while self.now_us < limit_us && self.nodes.iter().any(|(n, _)| n.granted().is_none()) {
            for index in 0..self.nodes.len() {
                let now = self.now_us;
                if let Some(request) = self.nodes[index].0.poll(now) {
                    let frames =
                        encode_anonymous(&request, Priority::LOW, TransferId::ZERO).unwrap();
                    self.deliver(&frames.as_slice()[0], Some(index));
                }
            }
            self.now_us += 1000;
        }
    }

    fn granted(&self) -> Vec<Option<u8>> {
        self.nodes
            .iter()
            .map(|(n, _)| n.granted().map(NodeId::get))
            .collect()
    }
}

#[test]
fn one_node_gets_125_after_discovery() {
    let mut bus = Bus::new(
        Some(Allocator::new(config(), AllocationTable::default(), 0)),
        &[(uid(1), 0)],
    );
    bus.run(10_000_000);
    assert_eq!(bus.granted(), [Some(125)]);
    // Discovery (1.5 s), then at most a request period and three stages.
    assert!(
        bus.now_us <= 1_500_000 + 1_000_000 + 3 * 400_000,
        "{} µs",
        bus.now_us
    );
    assert!(bus.now_us > 1_500_000, "answered while still listening");
    assert_eq!(bus.answers, 3, "one echo per stage");
    assert_eq!(
        bus.events,
        [AllocatorEvent::Granted {
            unique_id: uid(1),
            node_id: node(125),
            new: true
        }]
    );
}

#[test]
fn four_nodes_at_once_get_distinct_ids_and_keep_them_after_a_restart() {
    let ids = [(uid(1), 0), (uid(2), 0), (uid(3), 0), (uid(4), 0)];
    let mut bus = Bus::new(
        Some(Allocator::new(config(), AllocationTable::default(), 0)),
        &ids,
    );
    bus.run(30_000_000);
    let mut granted: Vec<u8> = bus.granted().into_iter().map(Option::unwrap).collect();
    let first = granted.clone();
    granted.sort_unstable();
    assert_eq!(granted, [122, 123, 124, 125]);
    let table = bus.allocator.as_ref().unwrap().0.table().clone();
    assert_eq!(table.len(), 4);

    // Both sides restart; the table comes back from its file.
    let saved = AllocationTable::parse(&table.to_text()).unwrap();
    let mut bus = Bus::new(Some(Allocator::new(config(), saved, 0)), &ids);
    bus.run(30_000_000);
    let again: Vec<u8> = bus.granted().into_iter().map(Option::unwrap).collect();
    assert_eq!(again, first);
    assert!(
        bus.events
            .iter()
            .all(|event| matches!(event, AllocatorEvent::Granted { new: false, .. }))
    );
}

#[test]
fn preferred_ids_follow_the_spec_search_and_nodes_seen_are_taken() {
    let mut table = AllocationTable::default();
    table.assign([0xEE; 16], node(20));
    let mut allocator = Allocator::new(config(), table, 0);
    // Node 124 is on the bus with a static ID.
    let status = NodeStatus {
        uptime_s: 5,
        health: NodeHealth::Ok,
        mode: NodeMode::Operational,
        sub_mode: 0,
        vendor_specific_status_code: 0,
    };
    let frames = Transmitter::new(node(124))
        .broadcast(&status, Priority::LOW)
        .unwrap();
    let transfer = listener()
        .accept(&frames.as_slice()[0], 0)
        .unwrap()
        .unwrap();
    assert_eq!(allocator.handle(&transfer, 0), AllocatorOutput::default());

    let mut bus = Bus::new(
        Some(allocator),
        &[(uid(1), 30), (uid(2), 20), (uid(3), 0), (uid(4), 125)],
    );
    bus.run(30_000_000);
    // Free preference honoured; 20 taken → up to 21; none → 125; 125 taken
    // by then → down from 125 past 124 (seen).
    let granted = bus.granted();
    assert_eq!(granted[0], Some(30));
    assert_eq!(granted[1], Some(21));
    let mut rest = [granted[2].unwrap(), granted[3].unwrap()];
    rest.sort_unstable();
    assert_eq!(rest, [123, 125]);
}

#[test]
fn another_allocator_makes_ours_stand_down_for_good() {
    let mut bus = Bus::new(
        Some(Allocator::new(config(), AllocationTable::default(), 0)),
        &[(uid(1), 0)],
    );
    // A flight controller (node 10) answers on the same bus first.
    let rival = Allocation {
        node_id: 0,
        first_part_of_unique_id: false,
        unique_id: BoundedBytes::new(&uid(9)[..6]).unwrap(),
    };
    let frames = Transmitter::new(node(10))
        .broadcast(&rival, Priority::LOW)
        .unwrap();
    bus.deliver(&frames.as_slice()[0], Some(usize::MAX));
    bus.run(5_000_000);
    assert_eq!(bus.granted(), [None]);
    assert_eq!(bus.answers, 0);
    assert_eq!(bus.events, [AllocatorEvent::StoodDown { other: node(10) }]);
    assert_eq!(bus.allocator.unwrap().0.stood_down_for(), Some(node(10)));
}

fn request(part: &[u8], first: bool) -> crate::dronecan::ReceivedTransfer {
    let message = Allocation {
        node_id: 0,
        first_part_of_unique_id: first,
        unique_id: BoundedBytes::new(part).unwrap(),
    };
    let frames = encode_anonymous(&message, Priority::LOW, TransferId::ZERO).unwrap();
    listener()
        .accept(&frames.as_slice()[0], 0)
        .unwrap()
        .unwrap()
}

#[test]
fn late_or_orphan_stages_are_ignored() {
    let start = DEFAULT_DISCOVERY_US;
    let mut allocator = Allocator::new(config(), AllocationTable::default(), 0);
    let id = uid(5);
    // Still listening: no answer.
    assert_eq!(
        allocator.handle(&request(&id[..6], true), start - 1).answer,
        None
    );
    // A second stage with no first one.
    assert_eq!(
        allocator.handle(&request(&id[6..12], false), start).answer,
        None
    );
    let echo = allocator
        .handle(&request(&id[..6], true), start)
        .answer
        .unwrap();
    assert_eq!(echo.unique_id.as_slice(), &id[..6]);
    assert_eq!(echo.node_id, 0);
    // The follow-up comes 501 ms later: forgotten.
    let late = start + 501_000;
    assert_eq!(
        allocator.handle(&request(&id[6..12], false), late).answer,
        None
    );
    // Started again, then too many bytes.
    allocator.handle(&request(&id[..6], true), late);
    allocator.handle(&request(&id[6..12], false), late);
    assert_eq!(
        allocator.handle(&request(&id[..6], false), late).answer,
        None
    );
    assert!(allocator.table().is_empty());
}

#[test]
fn a_full_table_grants_nothing_and_says_so() {
    let mut table = AllocationTable::default();
    for id in 2..=125u8 {
        table.assign([id; 16], node(id));
    }
    let mut allocator = Allocator::new(config(), table, 0);
    let id = uid(7);
    let t = DEFAULT_DISCOVERY_US;
    allocator.handle(&request(&id[..6], true), t);
    allocator.handle(&request(&id[6..12], false), t);
    let output = allocator.handle(&request(&id[12..], false), t);
    assert_eq!(output.answer, None);
    assert_eq!(
        output.event,
        Some(AllocatorEvent::NoFreeId { unique_id: id })
    );
}

#[test]
fn an_allocatee_ignores_echoes_of_other_ids_and_requests_again() {
    let mut node_a = Allocatee::new(uid(1), 0, 0);
    let first_at = node_a.next_event_us().unwrap();
    assert!((600_000..=1_000_000).contains(&first_at));
    let stage = node_a.poll(first_at).unwrap();
    assert!(stage.first_part_of_unique_id);
    assert_eq!(stage.unique_id.as_slice(), &uid(1)[..6]);
    // An echo of someone else's ID: only the timer restarts.
    let other = Allocation {
        node_id: 0,
        first_part_of_unique_id: false,
        unique_id: BoundedBytes::new(&uid(2)[..6]).unwrap(),
    };
    node_a.handle(&other, Some(node(SERVER)), first_at + 10);
    assert!(node_a.next_event_us().unwrap() >= first_at + 10 + 600_000);
    // A whole-ID echo with a node ID for us grants it.
    let grant = Allocation {
        node_id: 77,
        first_part_of_unique_id: false,
        unique_id: BoundedBytes::new(&uid(1)).unwrap(),
    };
    node_a.handle(&grant, Some(node(SERVER)), first_at + 20);
    assert_eq!(node_a.granted(), Some(node(77)));
    assert_eq!(node_a.poll(u64::MAX), None);
}
