#!/usr/bin/env bash
# Run a command with a working, UP `vcan0` interface and return its exit status.
#
# usage: scripts/with-vcan.sh [--rwdir DIR]... [--rodir DIR]... -- COMMAND [ARGS...]
#
# 1. Host: if vcan0 already exists and is UP, or can be created
#    (`modprobe vcan` + `ip link add dev vcan0 type vcan` + `ip link set up`),
#    COMMAND runs directly on the host (vcan0 is left in place afterwards).
# 2. Otherwise (kernel without CONFIG_CAN) COMMAND runs inside a virtme-ng VM:
#    QEMU without KVM boots the newest installed distro kernel (/boot/vmlinuz-*
#    with a vcan module), the host root filesystem is shared read-only over
#    9p, and vcan0 is created inside the guest.  See
#    docs/can.md, section "vcan on a kernel without CAN support", and
#    scripts/install-test-deps.sh.
#
# Inside the VM:
#   * `/` (including the cwd, target/, $HOME) is READ-ONLY; give writable host
#     dirs with --rwdir DIR (writes reach the host).
#   * /tmp, /etc, /usr, /var, /home, /opt, /srv are copy-on-write overlays and
#     /dev/shm, /var/tmp, /run are tmpfs: writable, but nothing reaches the host,
#     all is lost at exit and it counts against guest RAM.
#   * /var/tmp is an EMPTY tmpfs, so host paths under /var/tmp (e.g. the venv)
#     are invisible unless given with --rodir/--rwdir; the venv, the cwd and
#     $CARGO_TARGET_DIR are added automatically with --rodir when under /var/tmp.
#   * The environment is NOT inherited by vng; this script exports PATH, HOME,
#     TMPDIR, LANG, LC_ALL, TZ, TERM, RUST_*, RUSTFLAGS, CARGO_*, NEXTEST_*,
#     QUADRIG_*, ICEORYX*, IOX2_* and the names in
#     $QUADRIG_VCAN_PASSENV (space separated) into the guest.
#
# Environment knobs:
#   QUADRIG_VENV            venv with virtme-ng (default /var/tmp/quadrig-venv)
#   QUADRIG_VCAN_TIMEOUT_S  hard limit for the whole VM run incl. boot (default 2700)
#   QUADRIG_VCAN_MEMORY     guest RAM (default 4G; /dev/shm and /tmp get ~half)
#   QUADRIG_VCAN_CPUS       guest CPUs (default 2)
#   QUADRIG_VCAN_KERNEL     guest kernel image (default: newest /boot/vmlinuz-* with vcan.ko)
#   QUADRIG_VCAN_FORCE_VM=1 skip the host attempt and always use the VM
#   QUADRIG_VCAN_VERBOSE=1  show the guest kernel console (vng --verbose)
#   QUADRIG_VCAN_APPEND     extra guest kernel command line (vng --append)
#   QUADRIG_VCAN_PASSENV    extra environment variable names to pass to the guest
#
# Exit status: COMMAND's status; 125 when no vcan could be provided (host
# and VM both unavailable / VM failed before COMMAND started); 124 on timeout.
set -euo pipefail

IFACE=vcan0
VENV="${QUADRIG_VENV:-/var/tmp/quadrig-venv}"
TIMEOUT_S="${QUADRIG_VCAN_TIMEOUT_S:-2700}"
MEMORY="${QUADRIG_VCAN_MEMORY:-4G}"
CPUS="${QUADRIG_VCAN_CPUS:-2}"

log() { printf 'with-vcan: %s\n' "$*" >&2; }
die() {
    printf 'with-vcan: ERROR: %s\n' "$*" >&2
    exit 125
}
usage() {
    sed -n 's/^# \{0,1\}usage: /usage: /p' "$0" >&2
    exit 2
}

rwdirs=()
rodirs=()
while [[ $# -gt 0 ]]; do
    case $1 in
    --rwdir) [[ $# -ge 2 ]] || usage; rwdirs+=("$2"); shift 2 ;;
    --rwdir=*) rwdirs+=("${1#--rwdir=}"); shift ;;
    --rodir) [[ $# -ge 2 ]] || usage; rodirs+=("$2"); shift 2 ;;
    --rodir=*) rodirs+=("${1#--rodir=}"); shift ;;
    --) shift; break ;;
    -h | --help) usage ;;
    *) log "unknown option: $1"; usage ;;
    esac
done
[[ $# -ge 1 ]] || usage

if [[ $(id -u) -eq 0 ]]; then
    SUDO=()
elif command -v sudo >/dev/null 2>&1; then
    SUDO=(sudo -n)
else
    SUDO=()
fi
export PATH="$PATH:/usr/sbin:/sbin" # ip/modprobe live in sbin on Debian

# ------------------------------------------------------------ host path ---
iface_up() { ip link show dev "$IFACE" 2>/dev/null | head -n1 | grep -q '[<,]UP[,>]'; }

host_vcan() {
    [[ ${QUADRIG_VCAN_FORCE_VM:-0} == 1 ]] && return 1
    iface_up && return 0
    if ! ip link show dev "$IFACE" >/dev/null 2>&1; then
        "${SUDO[@]}" modprobe vcan >/dev/null 2>&1 || return 1
        "${SUDO[@]}" ip link add dev "$IFACE" type vcan >/dev/null 2>&1 || return 1
    fi
    "${SUDO[@]}" ip link set up "$IFACE" >/dev/null 2>&1 || return 1
    iface_up
}

if host_vcan; then
    log "using host $IFACE"
    set +e
    "$@"
    exit $?
fi

# -------------------------------------------------------------- VM path ---
if [[ ${QUADRIG_VCAN_FORCE_VM:-0} == 1 ]]; then
    log "QUADRIG_VCAN_FORCE_VM=1: using a virtme-ng VM"
else
    log "host cannot provide $IFACE (kernel without CAN/vcan?); using a virtme-ng VM"
fi

missing=()
[[ -x $VENV/bin/vng && -x $VENV/bin/virtme-run ]] || missing+=("vng/virtme-run in $VENV/bin (pip virtme-ng)")
command -v qemu-system-x86_64 >/dev/null 2>&1 || missing+=("qemu-system-x86_64 (apt qemu-system-x86)")
command -v busybox >/dev/null 2>&1 || [[ -x /bin/busybox || -x /usr/bin/busybox ]] ||
    missing+=("busybox (apt busybox-static)")
command -v modprobe >/dev/null 2>&1 || missing+=("modprobe (apt kmod)")

kernel="${QUADRIG_VCAN_KERNEL:-}"
if [[ -z $kernel ]]; then
    for k in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sed 's|^/boot/vmlinuz-||' | sort -V -r); do
        if [[ -d /lib/modules/$k ]] &&
            find "/lib/modules/$k" -name 'vcan.ko*' -print -quit 2>/dev/null | grep -q .; then
            kernel=/boot/vmlinuz-$k
            break
        fi
    done
    [[ -n $kernel ]] || missing+=("a distro kernel /boot/vmlinuz-<ver> with /lib/modules/<ver>/.../vcan.ko (apt linux-image-amd64)")
fi
if [[ -n $kernel && ! -e $kernel ]]; then
    missing+=("guest kernel $kernel (does not exist)")
elif [[ -n $kernel && ! -r $kernel ]]; then
    missing+=("read permission on $kernel")
fi
if [[ ${#missing[@]} -gt 0 ]]; then
    die "no vcan: host kernel cannot create $IFACE and the VM fallback is missing: $(
        IFS=';'
        echo "${missing[*]}"
    ) -- run scripts/install-test-deps.sh"
fi

work=$(mktemp -d /tmp/with-vcan.XXXXXX)
cleanup() {
    [[ -n ${watcher:-} ]] && kill "$watcher" 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT
chmod 755 "$work"

# Paths that are hidden in the guest (tmpfs over /var/tmp etc.) must be
# exported explicitly.
hidden_in_guest() {
    case $1 in
    /var/tmp | /var/tmp/* | /var/log/* | /var/cache/* | /var/lib/apt/* | /run/* | /dev/shm/*) return 0 ;;
    esac
    return 1
}
covered() { # is $1 at or below one of the given --rwdir/--rodir dirs?
    local p=$1 d
    for d in "${rwdirs[@]}" "${rodirs[@]}"; do
        d=$(realpath -m "$d")
        [[ $p == "$d" || $p == "$d"/* ]] && return 0
    done
    return 1
}
cwd=$(pwd -P)
for p in "$VENV" "$cwd" "${CARGO_TARGET_DIR:-}"; do
    [[ -n $p && -d $p ]] || continue
    p=$(realpath -m "$p")
    if hidden_in_guest "$p" && ! covered "$p"; then
        rodirs+=("$p")
    fi
done

if [[ -n ${TMPDIR:-} ]]; then
    t=$(realpath -m "$TMPDIR")
    if hidden_in_guest "$t" && ! covered "$t"; then
        log "WARNING: TMPDIR=$TMPDIR does not exist in the guest (tmpfs there); pass --rwdir $TMPDIR"
    fi
fi

# Guest script: environment, vcan setup, command.  Written to a file (the
# --exec string ends up base64-encoded on the kernel command line, which is
# limited to 2048 bytes).
{
    echo '#!/bin/bash'
    echo 'W=$(dirname "$0")'
    # Environment pass-through (vng does not forward the host environment).
    passenv=(PATH HOME TMPDIR LANG LC_ALL TZ TERM ${QUADRIG_VCAN_PASSENV:-})
    while IFS= read -r name; do passenv+=("$name"); done < <(
        compgen -e | grep -E '^(QUADRIG_|RUST_|RUSTFLAGS$|CARGO_|NEXTEST_|ICEORYX|IOX2_)' || true
    )
    for name in "${passenv[@]}"; do
        [[ -n ${!name+x} ]] || continue
        printf 'export %s=%q\n' "$name" "${!name}"
    done
    printf 'export QUADRIG_VENV=%q\n' "$VENV"
    printf 'export PATH="$PATH:/usr/sbin:/sbin:/usr/bin:/bin"\n'
    cat <<'EOF'
fail() { echo "with-vcan(guest): ERROR: $*" >&2; echo "$*" > "$W/setup-failed"; exit 125; }
modprobe vcan || fail "modprobe vcan failed in the guest (kernel $(uname -r))"
ip link add dev vcan0 type vcan || fail "ip link add dev vcan0 type vcan failed in the guest"
ip link set up vcan0 || fail "ip link set up vcan0 failed in the guest"
# Host /tmp is the read-only lower layer of the guest's /tmp overlay: give
# iceoryx2 a fresh, empty state dir so stale host nodes/services are not seen.
if [ -d /tmp/iceoryx2 ] && ! mountpoint -q /tmp/iceoryx2; then
    mount -t tmpfs -o mode=0755 iceoryx2 /tmp/iceoryx2 || fail "cannot mount tmpfs on /tmp/iceoryx2"
fi
read -r up _ < /proc/uptime
echo "$up" > "$W/ready"
EOF
    printf 'cd %q || fail "cannot cd to %q in the guest"\n' "$cwd" "$cwd"
    printf 'set +e\n'
    printf '%q ' "$@"
    printf '\nrc=$?\n'
    cat <<'EOF'
read -r end _ < /proc/uptime
echo "$rc $end" > "$W/status"
exit $rc
EOF
} >"$work/guest.sh"
chmod 755 "$work/guest.sh"

vng_args=(--disable-kvm --force-9p --run "$kernel" --user root
    --cpus "$CPUS" --memory "$MEMORY" --rwdir "$work")
for d in "${rwdirs[@]}"; do
    [[ -d $d ]] || die "--rwdir $d: no such directory"
    vng_args+=(--rwdir "$(realpath "$d")")
done
for d in "${rodirs[@]}"; do
    [[ -d $d ]] || die "--rodir $d: no such directory"
    vng_args+=(--rodir "$(realpath "$d")")
done
if [[ ${QUADRIG_VCAN_VERBOSE:-0} == 1 ]]; then vng_args+=(--verbose); fi
if [[ -n ${QUADRIG_VCAN_APPEND:-} ]]; then vng_args+=(--append "$QUADRIG_VCAN_APPEND"); fi
vng_args+=(--exec "/bin/bash $work/guest.sh")

log "booting $kernel in QEMU (TCG, no KVM; ${CPUS} CPUs, ${MEMORY}; timeout ${TIMEOUT_S}s)"
t0=$(date +%s.%N)
# Announce the boot time as soon as the guest reports vcan0 is up.
(
    while [[ ! -e $work/ready && ! -e $work/setup-failed ]]; do sleep 0.2; done
    if [[ -e $work/ready ]]; then
        log "VM booted and $IFACE up after $(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}') s (guest uptime $(cat "$work/ready") s)"
    fi
) &
watcher=$!

# stdin from /dev/null: timeout runs vng in its own process group, and QEMU
# reading a terminal from a background group would be stopped (SIGTTIN).
# stdout/stderr go through pipes: QEMU re-opens /proc/self/fd/{1,2} with
# O_TRUNC, which truncates/garbles a redirected log *file* (NUL bytes, lost lines).
run_vm() {
    {
        {
            PATH="$VENV/bin:$PATH" timeout -k 30 "$TIMEOUT_S" "$VENV/bin/vng" "${vng_args[@]}" </dev/null 3>&- &
            echo $! >"$work/timeout.pid"
            rc=0
            wait $! || rc=$?
            echo "$rc" >"$work/vng_rc"
        } 2>&1 1>&3 3>&- | cat >&2 3>&-
    } 3>&1 | cat
}
# The VM runs in timeout's own process group, which a Ctrl-C or a CI job
# cancel does not reach: forward INT/TERM/HUP so QEMU never outlives us.
on_signal() {
    log "got SIG$1, stopping the VM"
    [[ -s $work/timeout.pid ]] && kill -TERM "$(cat "$work/timeout.pid")" 2>/dev/null
    wait "$vm_pid" 2>/dev/null
    exit $((128 + $(kill -l "$1")))
}
run_vm &
vm_pid=$!
trap 'on_signal INT' INT
trap 'on_signal TERM' TERM
trap 'on_signal HUP' HUP
set +e
wait "$vm_pid"
vng_rc=$(cat "$work/vng_rc" 2>/dev/null || echo 255)
set -e
trap - INT TERM HUP
t1=$(date +%s.%N)
kill "$watcher" 2>/dev/null || true
wait "$watcher" 2>/dev/null || true
watcher=

total=$(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b-a}')
if [[ -e $work/status ]]; then
    read -r rc end <"$work/status"
    ready=$(cat "$work/ready")
    log "VM total ${total} s (guest boot+vcan setup ${ready} s of guest uptime, command $(awk -v a="$ready" -v b="$end" 'BEGIN{printf "%.1f", b-a}') s), exit status $rc"
    exit "$rc"
fi
if [[ $vng_rc -eq 124 || $vng_rc -eq 137 ]]; then
    log "ERROR: VM timed out after ${TIMEOUT_S} s (QUADRIG_VCAN_TIMEOUT_S); command $(
        [[ -e $work/ready ]] && echo "was still running" || echo "never started"
    )"
    exit 124
fi
if [[ -e $work/setup-failed ]]; then
    die "VM booted but vcan setup failed: $(cat "$work/setup-failed")"
fi
if [[ -e $work/ready ]]; then
    # Command started but the status file is missing (guest crash / panic).
    log "ERROR: VM exited (vng status $vng_rc) before the command finished; rerun with QUADRIG_VCAN_VERBOSE=1"
    exit $((vng_rc == 0 ? 125 : vng_rc))
fi
die "VM failed before running the command (vng exit status $vng_rc after ${total} s); rerun with QUADRIG_VCAN_VERBOSE=1"
