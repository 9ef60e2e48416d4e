#!/usr/bin/env bash
# Measures the CAN path (README "Performance / ESCs on CAN"):
#  - lockstep ticks/s of the four-process rig without CAN and through
#    esc-bridge --can + esc-sim on vcan0, in the same session, alternating,
#    so the per-tick cost the CAN path adds is their difference;
#  - the bus load a realtime run puts on a 1 Mbit/s bus (`rig can-load` on
#    the bridge's --can-log), with esc.Status at 100 Hz per ESC (twice
#    AP_Periph's default of 50 Hz: the load with margin).
#    The realtime run is slowed to 5 ms per 1 ms tick (--period-us 5000),
#    which the VM can hold, and can-load scales its log back to real time.
# Runs on the host's vcan0 or inside the VM of scripts/with-vcan.sh (where
# everything is ~20x slower than on the host: compare the two numbers of
# one run, not across machines).
#
# Usage: scripts/can-bench.sh [ROUNDS] (default 3); release binaries must be
# built (cargo build --release --workspace --bins).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-3}"
target="${CARGO_TARGET_DIR:-target}"
rig="$target/release/rig"
[ -x "$rig" ] || { echo "error: $rig not built (cargo build --release --workspace --bins)" >&2; exit 1; }
out="${QUADRIG_BENCH_OUT:-/var/tmp/quadrig-can-bench}"
rm -rf "$out"
mkdir -p "$out"
export QUADRIG_PYTHON="${QUADRIG_PYTHON:-${QUADRIG_VENV:-/var/tmp/quadrig-venv}/bin/python}"

cat > "$out/inner.sh" <<EOF
set -euo pipefail
cd "$(pwd)"
ticks_per_s() { "$QUADRIG_PYTHON" -c 'import json,sys; print(round(json.load(open(sys.argv[1]))["ticks_per_s"]))' "\$1/timing.json"; }
for round in \$(seq 1 $rounds); do
    "$rig" run scenarios/hover-pulse.toml --mode lockstep --duration-s 5 --rig-id bench \
        --out "$out/nocan-\$round" >/dev/null
    "$rig" run scenarios/hover-pulse.toml --mode lockstep --duration-s 5 --rig-id bench \
        --can vcan0 --out "$out/can-\$round" >/dev/null
    echo "round \$round: lockstep without CAN \$(ticks_per_s "$out/nocan-\$round") ticks/s, through vcan \$(ticks_per_s "$out/can-\$round") ticks/s"
done
# Realtime at 5 ms per tick, with the limits raised for an emulated VM's
# stalls (the load depends on frame counts per simulated second, not on
# deadline quality).
"$rig" run scenarios/hover-pulse.toml --mode realtime --period-us 5000 --duration-s 10 \
    --rig-id bench --peer-timeout-ms 5000 --esc-offline-ms 5000 --spin-us 0 \
    --can vcan0 --esc-status-rate-hz 100 --can-log "$out/realtime-can.log" --out "$out/realtime" >/dev/null
"$rig" can-load --period-us 5000 "$out/realtime-can.log"
EOF

bash scripts/with-vcan.sh --rwdir "$out" -- bash "$out/inner.sh" | tee "$out/summary.txt"
"$QUADRIG_PYTHON" - "$out" "$rounds" <<'EOF'
import json, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
def timing(name):
    return [json.load(open(f"{out}/{name}-{r}/timing.json")) for r in range(1, rounds + 1)]
def rate(name):
    return [t["ticks_per_s"] for t in timing(name)]
def bridge_exec_p50(name):
    return statistics.median(
        p["execution"]["p50_us"] for t in timing(name) for p in t["processes"] if p["process"] == "esc-bridge")
nocan, can = statistics.median(rate("nocan")), statistics.median(rate("can"))
print(f"esc-bridge execution p50 (command in -> feedback out): without CAN {bridge_exec_p50('nocan'):.0f} us, "
      f"through vcan {bridge_exec_p50('can'):.0f} us")
print(f"median lockstep: without CAN {nocan:.0f} ticks/s ({1e6 / nocan:.1f} us/tick), "
      f"through vcan {can:.0f} ticks/s ({1e6 / can:.1f} us/tick); "
      f"the CAN path adds {1e6 / can - 1e6 / nocan:.1f} us per tick ({nocan / can:.2f}x)")
EOF
