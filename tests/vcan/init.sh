#!/bin/busybox sh
# /init of the vcan test guest (busybox ash; see tests/vcan/image.py, guest.py).
# Loads the modules in dependency order, mounts the host root read-only over
# 9p (tag "host") and the run directory writable (tag "results") at the same
# path it has on the host (and, if given, the writable share "state" kept
# across boots at its host path), chroots, creates vcan0, runs RUN/command.sh,
# writes RUN/output and RUN/exitcode and powers off. RUN and STATE come from
# the kernel command line (stabmon.run=PATH stabmon.state=PATH); WORK
# (stabmon.work=PATH), the working directory when a tmpfs here hides it. Progress goes
# to the serial console.
/bin/busybox mkdir -p /proc /sys /dev /bin
/bin/busybox mount -t devtmpfs devtmpfs /dev
exec </dev/console >/dev/console 2>&1
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys

RUN=
STATE=
WORK=
for arg in $(cat /proc/cmdline); do
    case "$arg" in
        stabmon.run=*) RUN="${arg#stabmon.run=}" ;;
        stabmon.state=*) STATE="${arg#stabmon.state=}" ;;
        stabmon.work=*) WORK="${arg#stabmon.work=}" ;;
    esac
done

stage() { echo "$1 $(cut -d' ' -f1 /proc/uptime)" >> /stage-times; echo "vcan-guest: $1"; }
finish() {
    # leave the stage times where the host reads them, then power off
    [ -n "$RESULTS" ] && cp /stage-times "$RESULTS/stage-times" 2>/dev/null
    sync
    poweroff -f
    echo o > /proc/sysrq-trigger
    sleep 5
}
fail() {
    echo "vcan-guest: FAILED: $*"
    [ -n "$RESULTS" ] && echo "$*" > "$RESULTS/guest-error"
    finish
}
RESULTS=
stage init
[ -n "$RUN" ] || fail "no stabmon.run=PATH on the kernel command line"

for module in $(cat /etc/modules-load-order); do
    insmod "/lib/modules/$module.ko" || fail "insmod $module"
done
stage modules

NEWROOT=/newroot
mount -t 9p -o trans=virtio,version=9p2000.L,ro,msize=512000,cache=loose host "$NEWROOT" \
    || fail "mount host root over 9p"
mount -t tmpfs -o mode=1777 tmpfs "$NEWROOT/tmp" || fail "tmpfs on /tmp"
mount -t tmpfs -o mode=755 tmpfs "$NEWROOT/run" || fail "tmpfs on /run"
mount -t proc proc "$NEWROOT/proc" || fail "proc"
mount -t sysfs sysfs "$NEWROOT/sys" || fail "sysfs"
mount -t devtmpfs devtmpfs "$NEWROOT/dev" || fail "devtmpfs"
mkdir -p "$NEWROOT/dev/pts" "$NEWROOT/dev/shm"
mount -t devpts devpts "$NEWROOT/dev/pts"
mount -t tmpfs -o mode=1777 tmpfs "$NEWROOT/dev/shm"
mkdir -p "$NEWROOT$RUN" 2>/dev/null
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 results "$NEWROOT$RUN" \
    || fail "mount results share at $RUN"
RESULTS="$NEWROOT$RUN"
if [ -n "$STATE" ]; then
    mkdir -p "$NEWROOT$STATE" 2>/dev/null
    mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 state "$NEWROOT$STATE" \
        || fail "mount state share at $STATE"
fi
if [ -n "$WORK" ]; then
    # the working directory lies under a tmpfs above (e.g. a checkout in /tmp)
    mkdir -p "$NEWROOT$WORK" 2>/dev/null
    mount -t 9p -o trans=virtio,version=9p2000.L,ro,msize=512000,cache=loose work "$NEWROOT$WORK" \
        || fail "mount work share at $WORK"
fi
mkdir -p "$NEWROOT/tmp/home"
stage mounts

chroot "$NEWROOT" ip link set lo up || fail "ip link set lo up"
chroot "$NEWROOT" ip link add dev vcan0 type vcan || fail "ip link add dev vcan0 type vcan"
chroot "$NEWROOT" ip link set vcan0 up || fail "ip link set vcan0 up"
stage ready
echo "$(cut -d' ' -f1 /proc/uptime)" > "$RESULTS/ready"

chroot "$NEWROOT" /bin/sh "$RUN/command.sh" > "$RESULTS/output" 2>&1 < /dev/null
code=$?
stage done
echo "$code" > "$RESULTS/exitcode.tmp" && mv "$RESULTS/exitcode.tmp" "$RESULTS/exitcode"
finish
