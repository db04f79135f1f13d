#!/usr/bin/env bash
# Install what the vcan tests need on a Debian machine and prepare the QEMU
# guest image (kernel from linux-image-amd64's versioned dependency, busybox
# initramfs; cached in ~/.cache/stabmon/vcan-guest). Idempotent: when the tools
# and the cached image are there it only checks and returns in about a second.
# Called by .ci/run; a developer can run it as root too. Non-interactive.
set -euo pipefail
cd "$(dirname "$0")/../.."

packages=()
command -v qemu-system-x86_64 >/dev/null || packages+=(qemu-system-x86)
dpkg-query -W -f='${Status}' busybox-static 2>/dev/null | grep -q "ok installed" || packages+=(busybox-static)
command -v candump >/dev/null && command -v cangen >/dev/null && command -v canplayer >/dev/null || packages+=(can-utils)
command -v ip >/dev/null || packages+=(iproute2)

updated=0
apt_update() {
    if [ "$updated" = 0 ]; then
        for attempt in 1 2 3; do
            DEBIAN_FRONTEND=noninteractive apt-get update -q && { updated=1; return 0; }
            echo "vcan setup: apt-get update failed (attempt $attempt)" >&2
            sleep 5
        done
        return 1
    fi
}

if [ "${#packages[@]}" -gt 0 ]; then
    if [ "$(id -u)" != 0 ]; then
        echo "vcan setup: missing ${packages[*]} and not root; the vcan tests will skip" >&2
        exit 0
    fi
    apt_update
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${packages[@]}"
fi

PY=python3
[ -x .venv/bin/python ] && PY=.venv/bin/python
if ! "$PY" -c "import tests.vcan.image as i, sys; sys.exit(i.cached_image() is None)"; then
    # resolving linux-image-amd64 needs current apt lists
    apt-cache depends linux-image-amd64 2>/dev/null | grep -q "Depends: linux-image-" || apt_update
    "$PY" -m tests.vcan.guest prepare
fi
echo "vcan setup: qemu-system-x86_64, busybox-static, can-utils ready; guest image cached"
