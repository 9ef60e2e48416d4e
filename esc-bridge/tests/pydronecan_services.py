#!/usr/bin/env python3
"""pydronecan side of tests/pydronecan_services.rs: the node-service types
(dynamic node ID allocation, GetNodeInfo, param.GetSet, param.ExecuteOpcode)
and the anonymous and service frame layouts. One JSON object per line.

    decode LOG      Reassemble every transfer of a `candump -L` log with
                    pydronecan and print kind, source, destination,
                    transfer_id, priority and fields.
    encode N SEED   Encode N pseudo-random transfers with pydronecan; print
                    the same keys (fields as pydronecan decodes its own
                    frames) and "frames" (candump lines).

Fields: compound values as objects, unions as {"tag": field, "value": ...}
(tag "empty" for an unset union), arrays as lists, float32 as its bit
pattern.
"""

import json
import random
import struct
import sys

import can
import dronecan
import dronecan.dsdl.common as common
from dronecan.transport import ArrayValue, CompoundValue, Frame, Transfer, VoidValue

PROTOCOL = dronecan.uavcan.protocol
# kind -> (type, service half or None for a message)
KINDS = {
    "Allocation": (PROTOCOL.dynamic_node_id.Allocation, None),
    "GetNodeInfoRequest": (PROTOCOL.GetNodeInfo, "request"),
    "GetNodeInfoResponse": (PROTOCOL.GetNodeInfo, "response"),
    "GetSetRequest": (PROTOCOL.param.GetSet, "request"),
    "GetSetResponse": (PROTOCOL.param.GetSet, "response"),
    "ExecuteOpcodeRequest": (PROTOCOL.param.ExecuteOpcode, "request"),
    "ExecuteOpcodeResponse": (PROTOCOL.param.ExecuteOpcode, "response"),
}
# The node every service transfer is addressed to (the Rust receiver's).
DESTINATION = 42


def f32_bits(value):
    return struct.unpack("<I", struct.pack("<f", value))[0]


def to_json(value):
    if isinstance(value, CompoundValue):
        if dronecan.is_union(value):
            tag = dronecan.get_active_union_field(value) or "empty"
            inner = getattr(value, tag)
            return {"tag": tag, "value": to_json(inner) if tag != "empty" else None}
        return {name: to_json(getattr(value, name)) for name, field in dronecan.get_fields(value).items()
                if not isinstance(field, VoidValue)}
    if isinstance(value, ArrayValue):
        return [to_json(item) for item in value]
    if isinstance(value, float):
        return f32_bits(value)
    return int(value)


def kind_of(transfer):
    full_name = dronecan.get_dronecan_data_type(transfer.payload).full_name
    half = None
    if transfer.service_not_message:
        half = "request" if transfer.request_not_response else "response"
    for kind, (cls, kind_half) in KINDS.items():
        if cls.full_name == full_name and kind_half == half:
            return kind
    raise ValueError(f"unexpected type {full_name} {half}")


def describe(transfer):
    return {
        "kind": kind_of(transfer),
        "source": transfer.source_node_id,
        "destination": transfer.dest_node_id,
        "transfer_id": transfer.transfer_id,
        "priority": transfer.transfer_priority,
        "fields": to_json(transfer.payload),
    }


def decode(path):
    in_progress = {}
    for message in can.CanutilsLogReader(path):
        if not message.is_extended_id or message.is_remote_frame or message.is_fd:
            raise ValueError(f"not an extended classic data frame: {message}")
        frame = Frame(message.arbitration_id, message.data)
        if frame.start_of_transfer:
            in_progress[frame.message_id] = []
        in_progress[frame.message_id].append(frame)
        if frame.end_of_transfer:
            transfer = Transfer()
            transfer.from_frames(in_progress.pop(frame.message_id))
            print(json.dumps(describe(transfer)))


def random_bytes(rng, most):
    return [rng.randint(0, 255) for _ in range(rng.randint(0, most))]


def random_text(rng, most):
    return bytes(rng.choice(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789.") for _ in range(rng.randint(0, most))).decode()


def random_float(rng):
    if rng.random() < 0.1:
        return struct.unpack("<f", struct.pack("<I", rng.getrandbits(32) & 0x7F7FFFFF))[0]
    return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0]


def set_value(union, rng, numeric):
    tags = ["empty", "integer_value", "real_value"] + ([] if numeric else ["boolean_value", "string_value"])
    tag = rng.choice(tags)
    if tag == "integer_value":
        union.integer_value = rng.randint(-(1 << 63), (1 << 63) - 1)
    elif tag == "real_value":
        union.real_value = random_float(rng)
    elif tag == "boolean_value":
        union.boolean_value = rng.randint(0, 255)
    elif tag == "string_value":
        union.string_value = random_text(rng, 128)


def random_payload(rng, kind):
    cls, half = KINDS[kind]
    if kind == "Allocation":
        anonymous = rng.random() < 0.5
        value = cls(node_id=rng.randint(0, 127), first_part_of_unique_id=anonymous and rng.random() < 0.5)
        value.unique_id = random_bytes(rng, 6 if anonymous else 16)
        return value, anonymous
    value = cls.Request() if half == "request" else cls.Response()
    if kind == "GetNodeInfoResponse":
        value.status.uptime_sec = rng.getrandbits(32)
        value.status.health = rng.randint(0, 3)
        value.status.mode = rng.choice([0, 1, 2, 3, 7])
        value.status.vendor_specific_status_code = rng.getrandbits(16)
        sw = value.software_version
        sw.major, sw.minor, sw.optional_field_flags = rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 3)
        sw.vcs_commit, sw.image_crc = rng.getrandbits(32), rng.getrandbits(64)
        hw = value.hardware_version
        hw.major, hw.minor = rng.randint(0, 255), rng.randint(0, 255)
        hw.unique_id = [rng.randint(0, 255) for _ in range(16)]
        hw.certificate_of_authenticity = random_bytes(rng, 255 if rng.random() < 0.2 else 8)
        value.name = random_text(rng, 80)
    elif kind == "GetSetRequest":
        value.index = rng.randint(0, 8191)
        set_value(value.value, rng, numeric=False)
        value.name = random_text(rng, 92)
    elif kind == "GetSetResponse":
        set_value(value.value, rng, numeric=False)
        set_value(value.default_value, rng, numeric=False)
        set_value(value.max_value, rng, numeric=True)
        set_value(value.min_value, rng, numeric=True)
        value.name = random_text(rng, 92)
    elif kind == "ExecuteOpcodeRequest":
        value.opcode = rng.randint(0, 255)
        value.argument = rng.randint(-(1 << 47), (1 << 47) - 1)
    elif kind == "ExecuteOpcodeResponse":
        value.argument = rng.randint(-(1 << 47), (1 << 47) - 1)
        value.ok = rng.randint(0, 1)
    return value, False


def encode(count, seed):
    rng = random.Random(seed)
    kinds = list(KINDS)
    for index in range(count):
        kind = kinds[index % len(kinds)]
        payload, anonymous = random_payload(rng, kind)
        half = KINDS[kind][1]
        transfer = Transfer(
            payload=payload,
            source_node_id=0 if anonymous else rng.randint(1, 127),
            dest_node_id=DESTINATION if half else None,
            transfer_id=rng.randint(0, 31),
            transfer_priority=rng.randint(0, 31),
            service_not_message=half is not None,
            request_not_response=half == "request",
        )
        if anonymous:
            # libcanard's discriminator: the payload's CRC-16, bits 14..1.
            transfer.discriminator = (common.crc16_from_bytes(transfer.payload) & 0x7FFE) >> 1
        frames = transfer.to_frames()
        decoded = Transfer()
        decoded.from_frames(frames)
        line = describe(decoded)
        line["frames"] = [f"({index}.000000) vcan0 {frame.message_id:08X}#{bytes(frame.bytes).hex().upper()}"
                          for frame in frames]
        print(json.dumps(line))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "decode":
        decode(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "encode":
        encode(int(sys.argv[2]), int(sys.argv[3]))
    else:
        sys.exit(__doc__)
