#!/usr/bin/env bash
# Every test of the project (the README's test command):
#  1. installs what the tests need (idempotent; scripts/install-test-deps.sh),
#  2. checks vendor/iceoryx2 is its crates.io release plus our patch,
#  3. the workspace suite: `cargo test --workspace --release`,
#  4. the vcan tier: tests/tests/vcan.rs (built with `--features vcan`),
#     run one at a time on a vcan0 interface — the host's if it has one,
#     otherwise inside a small VM with a kernel that has vcan
#     (scripts/with-vcan.sh). A missing vcan is a failure, never a skip.
#
# Environment: QUADRIG_VENV (default /var/tmp/quadrig-venv) for the Python
# tools (pydronecan cross-check, virtme-ng); CARGO_TARGET_DIR as usual;
# QUADRIG_SKIP_INSTALL=1 to skip step 1 on a machine you set up yourself.
set -euo pipefail
cd "$(dirname "$0")/.."

export QUADRIG_VENV="${QUADRIG_VENV:-/var/tmp/quadrig-venv}"
export QUADRIG_PYTHON="${QUADRIG_PYTHON:-$QUADRIG_VENV/bin/python}"

if [ "${QUADRIG_SKIP_INSTALL:-0}" != 1 ]; then
    echo "== test dependencies"
    bash scripts/install-test-deps.sh
fi

echo "== vendored crates (scripts/check-vendor.sh)"
bash scripts/check-vendor.sh

echo "== workspace tests: cargo test --workspace --release"
cargo test --workspace --release

echo "== vcan tests (tests/tests/vcan.rs)"
# Build on the host (the rig binaries the tests start, and the test binary);
# run the test binary wherever vcan0 exists.
cargo build --release --workspace --bins
vcan_test=$(cargo test -p rig-tests --release --features vcan --test vcan --no-run \
    --message-format=json 2>/dev/null |
    "$QUADRIG_PYTHON" -c '
import json, sys
for line in sys.stdin:
    try:
        message = json.loads(line)
    except ValueError:
        continue
    if message.get("reason") == "compiler-artifact" and message["target"]["name"] == "vcan" \
            and message.get("executable"):
        print(message["executable"])
')
if [ -z "$vcan_test" ] || [ ! -x "$vcan_test" ]; then
    echo "error: could not build the vcan test binary" >&2
    cargo test -p rig-tests --release --features vcan --test vcan --no-run >&2
    exit 1
fi
scratch="${QUADRIG_VCAN_SCRATCH:-/var/tmp/quadrig-vcan-scratch}"
rm -rf "$scratch"
mkdir -p "$scratch"
TMPDIR="$scratch" bash scripts/with-vcan.sh --rwdir "$scratch" -- \
    "$vcan_test" --test-threads=1
