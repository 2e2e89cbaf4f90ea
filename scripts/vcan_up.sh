#!/usr/bin/env bash
# Bring up a SocketCAN virtual CAN interface for Swarmlink (default vcan0).
#
#   sudo scripts/vcan_up.sh [NAME]       # creates NAME (default vcan0) and sets it up
#   scripts/vcan_up.sh --check [NAME]    # exit 0 if NAME exists, 1 if not (no changes)
#
# Needs Linux with the vcan kernel module (package linux-modules-extra-* on Ubuntu)
# and root (or CAP_NET_ADMIN). Where the module is missing it says so and exits 1:
# Swarmlink then runs on python-can's in-process 'virtual' bus, and the tests
# marked 'vcan' skip with that reason.
set -euo pipefail

check_only=0
if [[ "${1:-}" == "--check" ]]; then
    check_only=1
    shift
fi
name="${1:-vcan0}"

if [[ -e "/sys/class/net/${name}" ]]; then
    if [[ $check_only -eq 0 ]]; then
        ip link set up "${name}" 2>/dev/null || true
    fi
    echo "${name} exists: $(cat "/sys/class/net/${name}/operstate" 2>/dev/null || echo unknown)"
    exit 0
fi
if [[ $check_only -eq 1 ]]; then
    echo "${name} does not exist (run: sudo scripts/vcan_up.sh ${name})"
    exit 1
fi
if [[ "$(uname -s)" != "Linux" ]]; then
    echo "vcan needs Linux SocketCAN; this is $(uname -s). Use the 'virtual' bus instead." >&2
    exit 1
fi
if ! command -v ip >/dev/null 2>&1; then
    echo "the 'ip' command (iproute2) is missing: apt-get install iproute2" >&2
    exit 1
fi
if [[ ! -d /sys/module/vcan ]]; then
    if ! modprobe vcan 2>/dev/null; then
        echo "cannot load the vcan kernel module on this kernel ($(uname -r))." >&2
        echo "Install it (Ubuntu: linux-modules-extra-$(uname -r)) or use the 'virtual' bus;" >&2
        echo "tests that need ${name} skip on this machine." >&2
        exit 1
    fi
fi
if ! error=$(ip link add dev "${name}" type vcan 2>&1); then
    echo "could not create ${name}: ${error}" >&2
    echo "(\"Unknown device type\" means this kernel has no vcan support; need root otherwise)" >&2
    exit 1
fi
ip link set up "${name}"
echo "${name} is up"
