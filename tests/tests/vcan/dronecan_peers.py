#!/usr/bin/env python3
"""pydronecan peers for the node-service vcan tests (tests/vcan/node_services.rs).
One JSON object per line on stdout.

    allocatee IFACE UNIQUE_ID_HEX SECONDS
        An anonymous node asking for a node ID with the spec's rules (the
        allocatee side; pydronecan itself has no allocatee, so its transport
        encodes and decodes the frames and this script keeps the rules).
        Prints {"node_id": N, "asked_s": T} once granted, T from its first
        request; {"node_id": null} if SECONDS pass first.

    allocator IFACE NODE_ID SECONDS
        pydronecan's own allocation server (CentralizedServer, with its
        NodeMonitor) on node NODE_ID. Prints its table at the end, one
        {"unique_id", "node_id"} line per node it allocated or saw.

    commander IFACE NODE_ID SECONDS
        A pydronecan node (NODE_ID) broadcasting esc.RawCommand [0, 0, 0, 0]
        at 50 Hz, as a flight controller left on the bench does. Prints
        {"sent": N} at the end.

All print "ready" on stderr once pydronecan is loaded (slow in the
emulated VM), then wait for a line on stdin before they start.
    monitor IFACE NODE_ID SECONDS
        A pydronecan node (NODE_ID) running pydronecan's NodeMonitor, which
        asks every node it hears for GetNodeInfo. Prints one line per node
        whose info it got: node_id, name, unique_id, health, mode.
"""

import json
import random
import socket
import sys
import time

import dronecan
from dronecan.driver.socketcan import SocketCAN
from dronecan.node import Node
from dronecan.transport import Frame, Transfer, TransferError

ALLOCATION = dronecan.uavcan.protocol.dynamic_node_id.Allocation


def allocatee(iface, unique_id_hex, seconds):
    unique_id = bytes.fromhex(unique_id_hex)
    assert len(unique_id) == 16
    driver = native_driver(iface)
    rng = random.Random(unique_id)
    deadline = time.monotonic() + seconds
    request_at = time.monotonic() + rng.uniform(0.6, 1.0)  # rule A
    followup = None  # (when, offset)
    first_request = None
    partial = {}

    def send(part, first):
        nonlocal first_request
        message = ALLOCATION(node_id=0, first_part_of_unique_id=first)
        message.unique_id = list(part)
        transfer = Transfer(payload=message, source_node_id=0, transfer_id=0, transfer_priority=24)
        transfer.discriminator = rng.getrandbits(14)
        for frame in transfer.to_frames():
            driver.send(frame.message_id, frame.bytes, extended=True)
        if first_request is None:
            first_request = time.monotonic()

    while time.monotonic() < deadline:
        now = time.monotonic()
        if followup and now >= followup[0]:
            offset = followup[1]
            followup = None
            send(unique_id[offset:offset + 6], False)
        elif now >= request_at:
            request_at = now + rng.uniform(0.6, 1.0)  # rule B
            send(unique_id[:6], True)
        raw = driver.receive(0.01)
        if raw is None or not raw.extended:
            continue
        frame = Frame(raw.id, raw.data)
        if frame.start_of_transfer:
            partial[frame.message_id] = []
        if frame.message_id not in partial:
            continue
        partial[frame.message_id].append(frame)
        if not frame.end_of_transfer:
            continue
        transfer = Transfer()
        try:
            transfer.from_frames(partial.pop(frame.message_id))
        except Exception:
            continue
        if transfer.service_not_message or dronecan.get_dronecan_data_type(transfer.payload) != ALLOCATION:
            continue
        request_at = time.monotonic() + rng.uniform(0.6, 1.0)  # rule C
        followup = None
        if transfer.source_node_id == 0:
            continue
        echo = bytes(transfer.payload.unique_id.to_bytes())
        if not unique_id.startswith(echo):
            continue
        if len(echo) == 16 and transfer.payload.node_id:  # rule E
            print(json.dumps({"node_id": transfer.payload.node_id,
                              "asked_s": time.monotonic() - first_request}))
            return
        followup = (time.monotonic() + rng.uniform(0.0, 0.4), len(echo))  # rule D
    print(json.dumps({"node_id": None}))


def native_driver(iface):
    """pydronecan's native SocketCAN driver (its python-can one takes the
    receive timeout in ms for s), with a 16 MiB receive buffer: in the
    emulated VM Python reads slower than the bus delivers."""
    driver = SocketCAN(iface)
    try:
        # Past net.core.rmem_max, as root (what `candump -r` does).
        driver.socket.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), 16 << 20)
    except OSError:
        driver.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 << 20)
    return driver


def monitor(iface, node_id, seconds):
    node = Node(native_driver(iface), node_id=node_id)
    monitor = dronecan.app.node_monitor.NodeMonitor(node)
    # What the monitor learnt, as it learnt it (it forgets a node whose
    # timestamps look stale, which the emulated VM's clock makes common).
    seen = {}

    def on_update(event):
        entry = event.entry
        if event.event_id == event.EVENT_ID_INFO_UPDATE and entry.info is not None:
            info = entry.info
            seen[entry.node_id] = {
                "node_id": entry.node_id,
                "name": info.name.decode(),
                "unique_id": bytes(info.hardware_version.unique_id.to_bytes()).hex(),
                "health": info.status.health,
                "mode": info.status.mode,
            }

    monitor.add_update_handler(on_update)
    deadline = time.monotonic() + seconds
    broken = 0
    while time.monotonic() < deadline:
        try:
            node.spin(0.1)
        except TransferError:
            # A transfer with a frame the kernel dropped (pydronecan raises
            # instead of dropping it); counted, and the node goes on.
            broken += 1
    print(json.dumps({"broken_transfers": broken}), file=sys.stderr)
    for _, line in sorted(seen.items()):
        print(json.dumps(line))


def allocator(iface, node_id, seconds):
    node = Node(native_driver(iface), node_id=node_id)
    monitor = dronecan.app.node_monitor.NodeMonitor(node)
    server = dronecan.app.dynamic_node_id.CentralizedServer(node, monitor)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            node.spin(0.1)
        except TransferError:
            pass
    for unique_id, allocated in server.get_allocation_table():
        if unique_id is not None and allocated != node_id:
            print(json.dumps({"unique_id": bytes(unique_id).hex(), "node_id": allocated}))


def commander(iface, node_id, seconds):
    node = Node(native_driver(iface), node_id=node_id)
    command = dronecan.uavcan.equipment.esc.RawCommand(cmd=[0, 0, 0, 0])
    deadline = time.monotonic() + seconds
    sent = 0
    while time.monotonic() < deadline:
        node.broadcast(command)
        sent += 1
        try:
            node.spin(0.02)
        except TransferError:
            pass
    print(json.dumps({"sent": sent}))


def wait_for_go():
    """Tell the test pydronecan is loaded, then wait until it says go."""
    print("ready", file=sys.stderr, flush=True)
    sys.stdin.readline()


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "allocatee":
        wait_for_go()
        allocatee(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    elif len(sys.argv) == 5 and sys.argv[1] == "allocator":
        wait_for_go()
        allocator(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    elif len(sys.argv) == 5 and sys.argv[1] == "monitor":
        wait_for_go()
        monitor(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    elif len(sys.argv) == 5 and sys.argv[1] == "commander":
        wait_for_go()
        commander(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    else:
        sys.exit(__doc__)
