#!/usr/bin/env python3
"""pydronecan side of tests/pydronecan_crosscheck.rs.

pydronecan (and python-can's candump reader) are an implementation of
DroneCAN independent of the Rust codec; this script is its half of the
cross-check. It prints one JSON object per line.

    decode LOG      Read a `candump -L` log, reassemble every transfer and
                    decode it with pydronecan. Prints type, source,
                    transfer_id, priority and fields.
    encode N SEED   Encode N pseudo-random messages with pydronecan. Prints the
                    same keys (fields as pydronecan decodes its own frames),
                    plus "input" (the values given to pydronecan, before its
                    saturated casts) and "frames" (candump lines).

Float fields are written as the bit pattern of the f32 value, so the Rust
side compares them bit-exactly and NaN survives JSON.
"""

import json
import random
import struct
import sys

import can
import dronecan
from dronecan.transport import Frame, Transfer

TYPES = {
    "RawCommand": dronecan.uavcan.equipment.esc.RawCommand,
    "EscStatus": dronecan.uavcan.equipment.esc.Status,
    "NodeStatus": dronecan.uavcan.protocol.NodeStatus,
    "SafetyState": dronecan.ardupilot.indication.SafetyState,
    "ArmingStatus": dronecan.uavcan.equipment.safety.ArmingStatus,
    "EscStatusExtended": dronecan.uavcan.equipment.esc.StatusExtended,
    "RpmCommand": dronecan.uavcan.equipment.esc.RPMCommand,
}
NAME_OF_FULL_NAME = {cls.full_name: name for name, cls in TYPES.items()}
FLOAT_FIELDS = {"voltage", "current", "temperature"}


def f32_bits(value):
    return struct.unpack("<I", struct.pack("<f", value))[0]


def f32_from_bits(bits):
    return struct.unpack("<f", struct.pack("<I", bits))[0]


def fields(message):
    out = {}
    for name in dronecan.get_fields(message):
        value = getattr(message, name)
        if isinstance(value, float):
            out[name] = f32_bits(value)
        elif isinstance(value, int):
            out[name] = value
        else:  # the RawCommand and RPMCommand arrays
            out[name] = list(value)
    return out


def describe(transfer):
    full_name = dronecan.get_dronecan_data_type(transfer.payload).full_name
    return {
        "type": NAME_OF_FULL_NAME[full_name],
        "source": transfer.source_node_id,
        "transfer_id": transfer.transfer_id,
        "priority": transfer.transfer_priority,
        "fields": fields(transfer.payload),
    }


def decode(path):
    in_progress = {}  # CAN ID -> frames so far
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


def random_f32_bits(rng):
    """Plausible readings plus the float16 edge cases, as f32 bits.

    Infinities are left out on purpose: pydronecan's saturated cast turns
    them into 65504, libcanard (and the Rust codec) keep them infinite.
    """
    sign = rng.getrandbits(1) << 31
    kind = rng.random()
    if kind < 0.1:
        return 0x7FC00000  # NaN
    if kind < 0.25:
        # Exactly halfway between two normal float16 values.
        exponent = rng.randint(113, 142)
        return sign | exponent << 23 | rng.getrandbits(10) << 13 | 0x1000
    if kind < 0.3:
        return f32_bits(rng.uniform(65504.0, 1e30)) | sign  # saturates
    if kind < 0.35:
        return f32_bits(rng.uniform(0.0, 6.1e-5)) | sign  # float16 subnormal
    if kind < 0.4:
        return sign  # ±0
    return f32_bits(rng.uniform(-500.0, 500.0))


def random_inputs(rng, name):
    """Field values in the ranges of the Rust field types."""
    if name == "RawCommand":
        # Mostly int14, some beyond it to exercise the saturated cast.
        return {"cmd": [rng.randint(-8192, 8191) if rng.random() < 0.9 else rng.randint(-32768, 32767)
                        for _ in range(rng.randint(1, 20))]}
    if name == "EscStatus":
        return {
            "error_count": rng.getrandbits(32),
            "voltage": random_f32_bits(rng),
            "current": random_f32_bits(rng),
            "temperature": random_f32_bits(rng),
            "rpm": rng.randint(-300000, 300000),
            "power_rating_pct": rng.randint(0, 255),
            "esc_index": rng.randint(0, 255),
        }
    if name == "NodeStatus":
        return {
            "uptime_sec": rng.getrandbits(32),
            "health": rng.randint(0, 3),
            "mode": rng.randint(0, 7),
            "sub_mode": rng.randint(0, 255),
            "vendor_specific_status_code": rng.getrandbits(16),
        }
    if name == "EscStatusExtended":
        # Unsigned fields within their widths (pydronecan refuses wider
        # unsigned values), the temperature beyond int9 to exercise the
        # saturated cast.
        return {
            "input_pct": rng.randint(0, 127),
            "output_pct": rng.randint(0, 127),
            "motor_temperature_degC": rng.randint(-300, 300),
            "motor_angle": rng.randint(0, 511),
            "status_flags": rng.getrandbits(19),
            "esc_index": rng.randint(0, 31),
        }
    if name == "RpmCommand":
        return {"rpm": [rng.randint(-131072, 131071) if rng.random() < 0.9 else rng.randint(-400000, 400000)
                        for _ in range(rng.randint(1, 20))]}
    return {"status": rng.randint(0, 255)}


def encode(count, seed):
    rng = random.Random(seed)
    names = list(TYPES)
    for index in range(count):
        name = names[index % len(names)]
        inputs = random_inputs(rng, name)
        values = {key: f32_from_bits(value) if key in FLOAT_FIELDS else value
                  for key, value in inputs.items()}
        frames = Transfer(
            payload=TYPES[name](**values),
            source_node_id=rng.randint(1, 127),
            transfer_id=rng.randint(0, 31),
            transfer_priority=rng.randint(0, 31),
        ).to_frames()
        decoded = Transfer()
        decoded.from_frames(frames)
        line = describe(decoded)
        line["input"] = inputs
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
