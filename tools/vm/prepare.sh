#!/usr/bin/env bash
# Prepare the QEMU test guest used by tools/vm/run.sh:
#   1. Debian packages: qemu-system-x86 busybox-static can-utils cpio
#   2. the current Debian kernel named by the linux-image-amd64 metapackage, unpacked with dpkg -x
#   3. a busybox initramfs holding tools/vm/guest-init.sh as /init plus the virtio, 9p and CAN
#      modules (dependencies resolved from each module's depends= field, in load order)
# Idempotent: every step is skipped when its result is already there.
#
# Usage: tools/vm/prepare.sh [--refresh] [--quiet]
#   --refresh  look the kernel up again even if one is cached (apt-get update first)
#   --quiet    print only errors and the final summary line
# Environment: SEA_VM_DIR  cache folder (default <repo>/.vm)
set -euo pipefail

here="$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd -- "$here/../.." && pwd)"
cache="${SEA_VM_DIR:-$repo/.vm}"
refresh=0
quiet=0

for arg in "$@"; do
    case "$arg" in
        --refresh) refresh=1 ;;
        --quiet) quiet=1 ;;
        -h | --help) sed -n '2,13p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "prepare.sh: unknown argument: $arg (try --help)" >&2; exit 2 ;;
    esac
done

say() { [[ $quiet == 1 ]] || echo "[vm-prepare] $*"; }
die() { echo "[vm-prepare] ERROR: $*" >&2; exit 1; }

# Modules the guest needs. Boot set: to reach the host's filesystem over virtio-9p.
# CAN set: loaded after the mount, in this order (dependencies are added before each).
boot_modules=(virtio virtio_ring virtio_pci 9pnet 9pnet_virtio netfs fscache 9p)
can_modules=(can can_raw can_bcm can_gw can_dev vcan vxcan)

# --- 1. Debian packages ------------------------------------------------------------------------
need_pkgs=()
command -v qemu-system-x86_64 >/dev/null 2>&1 || need_pkgs+=(qemu-system-x86)
busybox_ok() {
    # Must be the static build (the initramfs has no libc) and have the applets /init uses.
    [[ -x /bin/busybox ]] || return 1
    ! ldd /bin/busybox >/dev/null 2>&1 || return 1
    /bin/busybox --list 2>/dev/null | grep -x -e insmod -e switch_root -e ip >/dev/null
}
busybox_ok || need_pkgs+=(busybox-static)
command -v cansend >/dev/null 2>&1 && command -v candump >/dev/null 2>&1 || need_pkgs+=(can-utils)
command -v cpio >/dev/null 2>&1 || need_pkgs+=(cpio)

apt_updated=0
apt_update() {
    [[ $apt_updated == 1 ]] && return 0
    say "apt-get update"
    apt-get update -qq >/dev/null || die "apt-get update failed (are the Debian package mirrors reachable?)"
    apt_updated=1
}

if ((${#need_pkgs[@]})); then
    [[ $(id -u) == 0 ]] || die "need root to install ${need_pkgs[*]} (or install them yourself)"
    apt_update
    say "installing ${need_pkgs[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" \
        >/dev/null || die "apt-get install ${need_pkgs[*]} failed"
else
    say "packages present: qemu-system-x86 busybox-static can-utils cpio"
fi
busybox_ok || die "/bin/busybox is missing or not the static build (apt-get install busybox-static)"
command -v cpio >/dev/null 2>&1 || die "cpio missing: without it the initramfs comes out empty"

# --- 2. Kernel -----------------------------------------------------------------------------------
mkdir -p "$cache"
current_env="$cache/current.env"

resolve_kernel_pkg() {
    # Prints e.g. linux-image-6.1.0-42-amd64 (the one the metapackage depends on right now).
    apt-cache depends linux-image-amd64 2>/dev/null |
        sed -n 's/^ *Depends: \(linux-image-[0-9][0-9.]*-[0-9][0-9]*-amd64\)$/\1/p' | head -n 1
}

kpkg=""
if [[ $refresh == 1 ]]; then
    apt_update
    kpkg="$(resolve_kernel_pkg)"
elif [[ -f $current_env ]]; then
    # shellcheck source=/dev/null
    kpkg="$(. "$current_env" && echo "${SEA_VM_KPKG:-}")"
    [[ -d $cache/kernel/$kpkg/boot ]] || kpkg=""
fi
if [[ -z $kpkg ]]; then
    kpkg="$(resolve_kernel_pkg)"
    if [[ -z $kpkg ]]; then
        apt_update
        kpkg="$(resolve_kernel_pkg)"
    fi
fi
[[ -n $kpkg ]] || die "apt-cache depends linux-image-amd64 names no linux-image-<ver>-amd64 package"
kver="${kpkg#linux-image-}"
kdir="$cache/kernel/$kpkg"

if [[ -f $kdir/.extracted ]]; then
    say "kernel $kver already unpacked in $kdir"
else
    dl="$cache/download"
    rm -rf "$dl" "$kdir"
    mkdir -p "$dl" "$kdir"
    say "downloading $kpkg"
    # apt-get download writes into the current directory; _apt must be able to write there.
    chmod 777 "$dl"
    if ! (cd "$dl" && apt-get download -qq "$kpkg" >/dev/null 2>&1); then
        apt_update
        (cd "$dl" && apt-get download -qq "$kpkg" >/dev/null) ||
            die "apt-get download $kpkg failed (the mirror may have dropped it: rerun with --refresh)"
    fi
    deb="$(find "$dl" -maxdepth 1 -name "${kpkg}_*.deb" | head -n 1)"
    [[ -n $deb ]] || die "apt-get download $kpkg produced no .deb"
    say "unpacking $(basename "$deb")"
    dpkg -x "$deb" "$kdir"
    rm -rf "$dl"
    touch "$kdir/.extracted"
fi

vmlinuz="$kdir/boot/vmlinuz-$kver"
moddir="$kdir/lib/modules/$kver"
[[ -f $vmlinuz ]] || die "no kernel image at $vmlinuz"
[[ -d $moddir/kernel ]] || die "no modules in $moddir"

# Drop kernels other than the current one (each takes about 400 MB unpacked).
for old in "$cache"/kernel/*; do
    [[ -d $old && $old != "$kdir" ]] || continue
    say "removing old kernel $(basename "$old")"
    rm -rf "$old"
done

# --- 3. Initramfs ---------------------------------------------------------------------------------
# The module lists follow from the kernel version and this script, so the stamp needs no resolving.
initrd="$cache/initrd-$kver.cpio.gz"
stamp_want="$(
    {
        echo "$kver"
        sha256sum /bin/busybox "$here/guest-init.sh" "${BASH_SOURCE[0]}" | cut -d' ' -f1
    } | sha256sum | cut -d' ' -f1
)"
if [[ -f $initrd && -f $initrd.stamp && $(cat "$initrd.stamp") == "$stamp_want" ]]; then
    say "initramfs up to date: $initrd"
else
    # Module dependencies, from each module's depends= field.
    declare -A modpath=()   # module name (underscores) -> file
    while IFS= read -r -d '' f; do
        base="${f##*/}"
        base="${base%%.ko*}"
        modpath["${base//-/_}"]="$f"
    done < <(find "$moddir/kernel" -name '*.ko*' -print0)

    declare -A builtin=()
    if [[ -f $moddir/modules.builtin ]]; then
        while IFS= read -r line; do
            base="${line##*/}"
            base="${base%%.ko*}"
            builtin["${base//-/_}"]=1
        done <"$moddir/modules.builtin"
    fi

    # Print a module file uncompressed on stdout.
    module_cat() {
        case "$1" in
            *.ko) cat -- "$1" ;;
            *.ko.xz) xz -dc -- "$1" ;;
            *.ko.zst) zstd -qdc -- "$1" ;;
            *.ko.gz) gzip -dc -- "$1" ;;
            *) die "unknown module format: $1" ;;
        esac
    }

    module_depends() {
        local f="$1" deps
        if command -v modinfo >/dev/null 2>&1; then
            deps="$(modinfo -F depends "$f" 2>/dev/null || true)"
        else
            # The .modinfo section is a list of NUL-terminated key=value strings.
            deps="$(module_cat "$f" | tr '\0' '\n' | sed -n 's/^depends=//p' | head -n 1)"
        fi
        echo "${deps//,/ }"
    }

    declare -A visited=()
    order=()
    visit() {
        local m="${1//-/_}" d
        [[ -n ${visited[$m]:-} ]] && return 0
        visited[$m]=1
        if [[ -n ${builtin[$m]:-} ]]; then
            return 0
        fi
        [[ -n ${modpath[$m]:-} ]] || return 1
        for d in $(module_depends "${modpath[$m]}"); do
            visit "$d" || die "module $m depends on $d, which is neither a module nor built in"
        done
        order+=("$m")
    }

    for m in "${boot_modules[@]}"; do
        # Optional members (netfs, fscache, virtio_ring...) may be built in or absent in some kernels.
        visit "$m" || say "note: $m is neither a module nor built in; skipping"
    done
    boot_order=("${order[@]}")
    order=()
    for m in "${can_modules[@]}"; do
        visit "$m" || die "kernel $kver has no module $m (and it is not built in)"
    done
    can_order=("${order[@]}")
    for m in 9p 9pnet_virtio virtio_pci; do
        [[ -n ${builtin[$m]:-} || " ${boot_order[*]} " == *" $m "* ]] ||
            die "kernel $kver has no $m: cannot mount the host filesystem"
    done

    say "building initramfs (boot modules: ${boot_order[*]:-none}; CAN modules: ${can_order[*]})"
    stage="$(mktemp -d "$cache/initrd-stage.XXXXXX")"
    trap 'rm -rf "$stage"' EXIT
    mkdir -p "$stage"/{bin,dev,proc,sys,newroot,modules}
    cp /bin/busybox "$stage/bin/busybox"
    ln -s busybox "$stage/bin/sh"
    install -m 0755 "$here/guest-init.sh" "$stage/init"
    for m in "${boot_order[@]}" "${can_order[@]}"; do
        module_cat "${modpath[$m]}" >"$stage/modules/$m.ko"
    done
    printf '%s\n' "${boot_order[@]}" >"$stage/modules/boot.order"
    printf '%s\n' "${can_order[@]}" >"$stage/modules/can.order"
    echo "$kver" >"$stage/modules/kernel.version"
    (cd "$stage" && find . -print0 | sort -z | cpio --null -o -H newc --quiet) | gzip -1 >"$initrd.tmp"
    [[ $(gzip -dc "$initrd.tmp" | cpio -t --quiet 2>/dev/null | grep -c .) -gt 5 ]] ||
        die "the initramfs came out empty (is cpio working?)"
    mv "$initrd.tmp" "$initrd"
    echo "$stamp_want" >"$initrd.stamp"
    rm -rf "$stage"
    trap - EXIT
fi
for f in "$cache"/initrd-*.cpio.gz; do
    [[ $f == "$initrd" ]] || rm -f "$f" "$f.stamp"
done

cat >"$current_env.tmp" <<EOF
SEA_VM_KPKG=$kpkg
SEA_VM_KVER=$kver
SEA_VM_KERNEL=$vmlinuz
SEA_VM_INITRD=$initrd
EOF
mv "$current_env.tmp" "$current_env"
mkdir -p "$cache/runs"
say "ready: kernel $kver, initramfs $initrd"
