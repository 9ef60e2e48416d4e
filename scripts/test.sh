#!/usr/bin/env bash
# Every test of the project (the README's test command):
#  1. installs what the tests need (idempotent; scripts/install-test-deps.sh),
#  2. builds everything once, with one feature set: the rig binaries the
#     tests start (`cargo build --release --workspace`, the README's build),
#     then every test binary of the workspace, which must compile no
#     dependency again (this script checks that),
#  3. runs the tiers, each whatever the others did:
#     - vendor:    vendor/iceoryx2 is its crates.io release plus our patch;
#     - workspace: `cargo test --workspace --release --no-fail-fast`;
#     - vcan:      tests/tests/vcan.rs (built with `--features vcan`), one
#                  test at a time on a vcan0 interface — the host's if it has
#                  one, otherwise inside a small VM with a kernel that has
#                  vcan (scripts/with-vcan.sh). A missing vcan is a failure,
#                  never a skip.
#  4. prints one summary line per tier and exits non-zero if any failed.
#
# Environment: QUADRIG_VENV (default /var/tmp/quadrig-venv) for the Python
# tools (pydronecan cross-check, virtme-ng, rerun); CARGO_TARGET_DIR as
# usual; QUADRIG_SKIP_INSTALL=1 to skip step 1 on a machine you set up
# yourself; QUADRIG_TIER_LOG_DIR to keep each tier's output (default: a
# temporary folder, removed at exit).
set -uo pipefail
cd "$(dirname "$0")/.."

export QUADRIG_VENV="${QUADRIG_VENV:-/var/tmp/quadrig-venv}"
export QUADRIG_PYTHON="${QUADRIG_PYTHON:-$QUADRIG_VENV/bin/python}"

started=$SECONDS
if [ -n "${QUADRIG_TIER_LOG_DIR:-}" ]; then
    logs=$QUADRIG_TIER_LOG_DIR
    mkdir -p "$logs"
else
    logs=$(mktemp -d)
    trap 'rm -rf "$logs"' EXIT
fi

if [ "${QUADRIG_SKIP_INSTALL:-0}" != 1 ]; then
    echo "== test dependencies"
    bash scripts/install-test-deps.sh || {
        echo "error: installing the test dependencies failed" >&2
        exit 1
    }
fi

summary=()
failed_tiers=0

# Test counts of a tier's output: the sum of libtest's "N passed; M failed"
# lines over every test binary it ran.
count_tests() {
    local log=$1
    local passed failed
    passed=$(grep -Eo 'test result: [a-zA-Z]+\. [0-9]+ passed' "$log" | awk '{s += $4} END {print s + 0}')
    failed=$(grep -Eo '[0-9]+ failed;' "$log" | awk '{s += $1} END {print s + 0}')
    echo "$passed $failed"
}

# run_tier NAME COMMAND...: runs COMMAND with its output shown and kept in
# $logs/NAME.log, and records the tier's summary line.
run_tier() {
    local name=$1
    shift
    local log="$logs/$name.log"
    local tier_started=$SECONDS
    echo "== tier $name: $*"
    "$@" 2>&1 | tee "$log"
    local status=${PIPESTATUS[0]}
    local passed failed
    read -r passed failed < <(count_tests "$log")
    local verdict=ok
    if [ "$status" -ne 0 ]; then
        verdict="FAILED (exit $status)"
        failed_tiers=$((failed_tiers + 1))
    fi
    summary+=("tier $name: $verdict, $passed tests passed, $failed failed, $((SECONDS - tier_started)) s")
}

# A tier that could not even be built fails without running.
fail_tier() {
    summary+=("tier $1: FAILED ($2), 0 tests passed, 0 failed, 0 s")
    failed_tiers=$((failed_tiers + 1))
}

echo "== build: cargo build --release --workspace, then the test binaries"
build_ok=1
build_started=$SECONDS
cargo build --release --workspace || build_ok=0
# The test binaries must reuse every dependency the README's build compiled:
# a dev-dependency that changes a shared crate's features would make them
# compile the heavy tree (arrow, rerun) a second time. Only the workspace's
# own crates (their test harnesses) may compile here.
if [ "$build_ok" = 1 ]; then
    cargo test --workspace --release --no-run >"$logs/test-build.log" 2>&1 || build_ok=0
    cat "$logs/test-build.log" >&2
    # What only the tests use compiles here once on a fresh machine:
    # criterion, and crates it shares with build scripts and proc-macros
    # (those are built for the host, apart). What must not compile here is
    # a crate of the normal dependency tree: the build above built it.
    normal_tree=$(cargo tree --workspace -e normal,no-proc-macro --prefix none -f '{p}' |
        awk '{print $1 " " $2}' | sort -u)
    rebuilt=$(grep -E '^ *Compiling ' "$logs/test-build.log" | grep -vF "($PWD/" |
        awk '{print $2 " " $3}' | sort -u | comm -12 - <(echo "$normal_tree") || true)
    if [ -z "$normal_tree" ]; then
        echo "error: \`cargo tree\` listed no dependencies: the rebuild check cannot run" >&2
        fail_tier rebuild "cargo tree failed"
    elif [ -n "$rebuilt" ]; then
        echo "error: the test build compiled again dependencies that \`cargo build --release --workspace\` built:" >&2
        echo "$rebuilt" >&2
        echo "a dev-dependency changes the features of a shared crate (compare \`cargo tree -e normal,build -f '{p} {f}'\` with \`-e normal,build,dev\`)" >&2
        fail_tier rebuild "the build and the test build differ"
    fi
fi
summary+=("build: $([ "$build_ok" = 1 ] && echo ok || echo FAILED), $((SECONDS - build_started)) s")

run_tier vendor bash scripts/check-vendor.sh

if [ "$build_ok" = 1 ]; then
    # Every test binary runs, whatever an earlier one did.
    run_tier workspace cargo test --workspace --release --no-fail-fast
else
    fail_tier workspace "the workspace did not build"
fi

# The vcan tier's test binary, built on the host (with `--features vcan`):
# its path, or nothing if it did not build. It runs wherever vcan0 exists
# (in the VM it sees the host's files read-only).
vcan_test_binary() {
    cargo test -p rig-tests --release --features vcan --test vcan --no-run \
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
'
}

vcan_test=""
if [ "$build_ok" = 1 ]; then
    vcan_test=$(vcan_test_binary)
fi
if [ "$build_ok" != 1 ]; then
    fail_tier vcan "the rig binaries did not build"
elif [ -z "$vcan_test" ] || [ ! -x "$vcan_test" ]; then
    cargo test -p rig-tests --release --features vcan --test vcan --no-run >&2
    fail_tier vcan "the vcan test binary did not build"
else
    scratch="${QUADRIG_VCAN_SCRATCH:-/var/tmp/quadrig-vcan-scratch}"
    rm -rf "$scratch"
    mkdir -p "$scratch"
    TMPDIR="$scratch" run_tier vcan bash scripts/with-vcan.sh --rwdir "$scratch" -- \
        "$vcan_test" --test-threads=1
fi

echo "== summary ($((SECONDS - started)) s)"
for line in "${summary[@]}"; do
    echo "$line"
done
if [ "$failed_tiers" -ne 0 ]; then
    echo "error: $failed_tiers tier(s) failed" >&2
    exit 1
fi
