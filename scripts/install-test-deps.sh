#!/usr/bin/env bash
# Install everything needed to run the vcan (virtual CAN) tests, including the
# virtme-ng + QEMU fallback used by scripts/with-vcan.sh on hosts whose kernel
# has no CAN support.
#
# Idempotent and fast when everything is already present: packages are checked
# with `dpkg -s` / pip metadata first; `apt-get update` runs only if an apt
# package is actually missing.  Prints one line per item ("found" / "installed").
#
# Environment:
#   QUADRIG_VENV   Python venv for virtme-ng / dronecan / python-can
#                  (default /var/tmp/quadrig-venv)
#
# Works as root (CI) or as a normal user with sudo.
set -euo pipefail

VENV="${QUADRIG_VENV:-/var/tmp/quadrig-venv}"

# apt packages:
#   qemu-system-x86   QEMU for the VM (software emulation; no KVM needed)
#   linux-image-amd64 Debian distro kernel with can/can-raw/can-dev/vcan modules
#   busybox-static    virtme-ng puts busybox into the guest initramfs (needed
#                     to load the virtio/9p modules of a modular distro kernel)
#   kmod              modprobe (host check and inside the guest)
#   iproute2          ip link add ... type vcan
#   can-utils         cansend / candump
#   python3-venv      to create the venv if missing
#   chromium          headless browser for the Rerun web-viewer screenshot test
#   curl, patch       scripts/check-vendor.sh (the vendored iceoryx2 against
#                     its crates.io release)
APT_PKGS=(qemu-system-x86 linux-image-amd64 busybox-static kmod iproute2 can-utils python3-venv chromium curl patch)

# Pinned PyPI packages for the venv.
PIP_PKGS=("virtme-ng==1.42" "dronecan==1.0.27" "python-can==4.6.1" "rerun-sdk==0.36.3" "websocket-client==1.8.0")

log() { printf 'install-test-deps: %s\n' "$*"; }

if [[ $(id -u) -eq 0 ]]; then
    SUDO=()
elif command -v sudo >/dev/null 2>&1; then
    SUDO=(sudo)
else
    SUDO=()
fi

need_root() {
    if [[ $(id -u) -ne 0 && ${#SUDO[@]} -eq 0 ]]; then
        log "ERROR: need root or sudo to $*" >&2
        exit 1
    fi
}

# ---------------------------------------------------------------- apt ------
missing=()
for pkg in "${APT_PKGS[@]}"; do
    if dpkg -s "$pkg" >/dev/null 2>&1 &&
        [[ $(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null) == "install ok installed" ]]; then
        log "found apt $pkg $(dpkg-query -W -f='${Version}' "$pkg")"
    else
        missing+=("$pkg")
    fi
done

if [[ ${#missing[@]} -gt 0 ]]; then
    need_root "apt-get install ${missing[*]}"
    log "apt-get update (missing: ${missing[*]})"
    "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    for pkg in "${missing[@]}"; do
        log "installed apt $pkg $(dpkg-query -W -f='${Version}' "$pkg")"
    done
fi

# The guest kernel: newest /boot/vmlinuz-* that has matching CAN modules.
kver=""
for k in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sed 's|^/boot/vmlinuz-||' | sort -V -r); do
    if [[ -d /lib/modules/$k ]] &&
        find "/lib/modules/$k" -name 'vcan.ko*' -print -quit | grep -q .; then
        kver=$k
        break
    fi
done
if [[ -z $kver ]]; then
    log "ERROR: no /boot/vmlinuz-* with a vcan module under /lib/modules/<ver>" >&2
    exit 1
fi
log "found guest kernel /boot/vmlinuz-$kver (vcan module present)"
if [[ ! -r /boot/vmlinuz-$kver ]]; then
    # Ubuntu ships vmlinuz 0600; virtme-ng/QEMU must be able to read it.
    log "WARNING: /boot/vmlinuz-$kver is not readable by $(id -un); run as root or chmod a+r it" >&2
fi

# ---------------------------------------------------------------- venv -----
if [[ -x $VENV/bin/python ]]; then
    log "found venv $VENV"
else
    mkdir -p "$(dirname "$VENV")" 2>/dev/null || "${SUDO[@]}" mkdir -p "$(dirname "$VENV")"
    # Use the system python3 so the venv does not depend on a user-local python.
    py=/usr/bin/python3
    [[ -x $py ]] || py=$(command -v python3)
    "$py" -m venv "$VENV"
    log "installed venv $VENV ($("$VENV/bin/python" --version 2>&1))"
fi

# Which pinned packages are not installed at exactly that version?
pip_missing=()
for spec in "${PIP_PKGS[@]}"; do
    name=${spec%%==*}
    want=${spec##*==}
    have=$("$VENV/bin/python" - "$name" <<'EOF' 2>/dev/null || true
import sys
from importlib.metadata import version, PackageNotFoundError
try:
    print(version(sys.argv[1]))
except PackageNotFoundError:
    pass
EOF
    )
    if [[ $have == "$want" ]]; then
        log "found pip $name $have"
    else
        pip_missing+=("$spec")
        [[ -n $have ]] && log "pip $name is $have, want $want"
    fi
done
if [[ ${#pip_missing[@]} -gt 0 ]]; then
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check "${pip_missing[@]}"
    for spec in "${pip_missing[@]}"; do
        log "installed pip $spec"
    done
fi

# ---------------------------------------------------------------- check ----
for tool in vng virtme-run; do
    if [[ ! -x $VENV/bin/$tool ]]; then
        log "ERROR: $VENV/bin/$tool missing after install" >&2
        exit 1
    fi
done
for tool in qemu-system-x86_64 cansend candump ip modprobe; do
    if command -v "$tool" >/dev/null 2>&1 || [[ -x /usr/sbin/$tool || -x /sbin/$tool ]]; then
        :
    else
        log "ERROR: $tool not found after install" >&2
        exit 1
    fi
done
log "ok"
