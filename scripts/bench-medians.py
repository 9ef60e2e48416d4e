#!/usr/bin/env python3
"""Print the median of every criterion benchmark of the last `cargo bench` run.

Criterion's console output gives a mean-based interval; the README quotes
medians, which criterion stores in target/criterion/<bench>/new/estimates.json.
"""
import glob
import json
import os
import sys

target = os.environ.get("CARGO_TARGET_DIR", "target")
rows = []
for path in sorted(glob.glob(os.path.join(target, "criterion", "*", "new", "estimates.json"))):
    folder = os.path.dirname(path)
    with open(os.path.join(folder, "benchmark.json")) as handle:
        title = json.load(handle)["title"]
    with open(path) as handle:
        median_ns = json.load(handle)["median"]["point_estimate"]
    rows.append((title, median_ns))
if not rows:
    sys.exit(f"no criterion results under {target}/criterion: run `cargo bench -p rig --bench tick` first")
print("| benchmark | median | real-time factor at 1 kHz |")
print("|---|---:|---:|")
for title, median_ns in rows:
    # Only a full tick is a whole 1 ms step of the rig.
    factor = f"{1e6 / median_ns:.0f}×" if title.startswith("full_tick") else "—"
    print(f"| {title} | {median_ns:.0f} ns | {factor} |")
