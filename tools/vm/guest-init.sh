#!/bin/sh
# /init of the sea-daemon test guest (busybox sh, PID 1). Installed into the initramfs by
# tools/vm/prepare.sh; driven by tools/vm/run.sh through the kernel command line:
#   sea.run=DIR     host folder (seen at the same path in the guest) holding cmd.sh;
#                   the guest writes the command's exit code to DIR/rc
#   sea.keeptmp=1   do not put a tmpfs over /tmp (the run folder or workdir lives under /tmp)
#   sea.rmem=BYTES  net.core.rmem_default and rmem_max (default 8 MiB)
#   sea.9pcache=X   9p cache mode (none when absent; loose, fscache, mmap)
# Layout: the host's / is mounted over virtio-9p at /newroot; the command runs chrooted there, so
# every path is the host's, with fresh proc, sys, dev, /run, /dev/shm and /tmp.
/bin/busybox mkdir -p /proc /sys /dev /newroot
/bin/busybox mount -t proc proc /proc
/bin/busybox mount -t sysfs sysfs /sys
/bin/busybox mount -t devtmpfs devtmpfs /dev
/bin/busybox --install -s /bin
export PATH=/bin
exec </dev/console >/dev/console 2>&1
# Plain \n on the serial console, no \r\n.
stty -onlcr 2>/dev/null || true
echo 1 >/proc/sys/kernel/printk 2>/dev/null || true

RUN=""
KEEPTMP=0
RMEM=8388608
P9OPTS=""
read -r cmdline </proc/cmdline
for word in $cmdline; do
    case "$word" in
        sea.run=*) RUN="${word#sea.run=}" ;;
        sea.keeptmp=1) KEEPTMP=1 ;;
        sea.rmem=*) RMEM="${word#sea.rmem=}" ;;
        sea.9pcache=*) P9OPTS=",cache=${word#sea.9pcache=}" ;;
    esac
done

finish() {
    sync
    # Hide the kernel's "reboot: Power down" (an emergency-level message).
    echo 0 >/proc/sys/kernel/printk 2>/dev/null || true
    poweroff -f
    sleep 5
}
fail() {
    echo "[sea-vm] guest error: $*"
    if [ -n "$RUN" ] && [ -d "/newroot$RUN" ]; then
        echo 125 >"/newroot$RUN/rc"
    fi
    finish
}

load() {
    # $1: list file of module names, in dependency order
    while read -r m; do
        [ -n "$m" ] || continue
        insmod "/modules/$m.ko" || fail "insmod $m failed"
    done <"$1"
}

[ -n "$RUN" ] || fail "no sea.run= on the kernel command line"

load /modules/boot.order
mount -t 9p -o "trans=virtio,version=9p2000.L,msize=512000$P9OPTS" hostroot /newroot ||
    fail "cannot mount the host filesystem (9p tag hostroot)"
[ -f "/newroot$RUN/cmd.sh" ] || fail "no $RUN/cmd.sh on the shared filesystem"

R=/newroot
mount -t proc proc $R/proc || fail "mount proc"
mount -t sysfs sysfs $R/sys || fail "mount sysfs"
mount -t devtmpfs devtmpfs $R/dev || fail "mount devtmpfs"
mkdir -p $R/dev/pts $R/dev/shm
mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts $R/dev/pts || true
mount -t tmpfs -o mode=1777 tmpfs $R/dev/shm || fail "mount /dev/shm"
mount -t tmpfs -o mode=755 tmpfs $R/run || fail "mount /run"
mkdir -p $R/run/sea-tmp && chmod 1777 $R/run/sea-tmp
if [ "$KEEPTMP" = 1 ]; then
    echo "[sea-vm] note: /tmp is the host's (9p); TMPDIR=/run/sea-tmp"
else
    mount -t tmpfs -o mode=1777 tmpfs $R/tmp || fail "mount /tmp"
fi

load /modules/can.order

echo "$RMEM" >/proc/sys/net/core/rmem_max
echo "$RMEM" >/proc/sys/net/core/rmem_default
echo "$RMEM" >/proc/sys/net/core/wmem_max
hostname sea-vm

# busybox ip first; the host's iproute2 (through the shared root) if busybox cannot.
hostip() { chroot $R /bin/sh -c 'PATH=/usr/sbin:/sbin:/usr/bin:/bin exec ip "$@"' ip "$@"; }
ip link set lo up 2>/dev/null || hostip link set lo up || true
for dev in vcan0 vcan1; do
    { ip link add dev $dev type vcan 2>/dev/null || hostip link add dev $dev type vcan; } ||
        fail "cannot create $dev"
    ip link set $dev up 2>/dev/null || hostip link set $dev up || fail "cannot bring $dev up"
done

echo "[sea-vm] guest kernel $(uname -r): vcan0 vcan1 up"

env -i chroot $R /bin/bash "$RUN/cmd.sh" </dev/null
rc=$?
echo "$rc" >"$R$RUN/rc" || echo "[sea-vm] guest error: cannot write $RUN/rc"
finish
