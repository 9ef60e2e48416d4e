"""Prints the per-tick values of a quadrig recording as JSON, read with
Rerun's own reader (rerun-sdk's `rerun.experimental.RrdReader`), so that
tests compare them with telemetry.csv without our recorder's code in
between.

usage: rrd_values.py RECORDING.rrd

Output: {"series": {COMPONENT: {TICK: [values...]}},
         "vehicle": {"translation": {TICK: [x, y, z]},
                     "quaternion": {TICK: [x, y, z, w]}}}
A tick that appears twice for one component is an error (exit 1), and so
is a recording without the entities."""

import json
import sys

import rerun as rr


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    reader = rr.experimental.RrdReader(sys.argv[1])
    series: dict[str, dict[int, list[float]]] = {}
    vehicle: dict[str, dict[int, list[float]]] = {"translation": {}, "quaternion": {}}

    def put(table: dict[int, list[float]], tick: int, values: list[float], what: str) -> None:
        if tick in table:
            raise SystemExit(f"error: tick {tick} of {what} appears twice")
        table[tick] = values

    for chunk in reader.stream():
        if chunk.is_static:
            continue
        path = chunk.entity_path
        if path not in ("/series", "/world/vehicle"):
            continue
        batch = chunk.to_record_batch()
        ticks = batch.column("tick").to_pylist()
        for field in batch.schema:
            name = field.name
            if path == "/series" and name.startswith("quadrig:"):
                column = batch.column(name).to_pylist()
                table = series.setdefault(name, {})
                for tick, values in zip(ticks, column, strict=True):
                    if values is not None:
                        put(table, tick, values, name)
            elif path == "/world/vehicle" and name.startswith("Transform3D:"):
                key = name.removeprefix("Transform3D:")
                if key not in vehicle:
                    continue
                column = batch.column(name).to_pylist()
                for tick, values in zip(ticks, column, strict=True):
                    if values is not None:
                        # One instance per row: [[x, y, z]].
                        if len(values) != 1:
                            raise SystemExit(f"error: tick {tick} of {name} has {len(values)} instances")
                        put(vehicle[key], tick, values[0], name)
    if not series or not vehicle["translation"]:
        print(f"error: {sys.argv[1]} has no /series or /world/vehicle rows", file=sys.stderr)
        return 1
    json.dump({"series": series, "vehicle": vehicle}, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
