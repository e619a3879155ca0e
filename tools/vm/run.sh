#!/usr/bin/env bash
# Run one command inside a QEMU guest (real Debian kernel with vcan0 and vcan1 up), with the
# host's filesystem at the same paths, the same working directory and a chosen environment.
# The guest's console is streamed on stdout (stdout and stderr of the command both land there);
# the exit status is the command's.
#
# Usage: tools/vm/run.sh [options] -- CMD [ARGS...]
#   --workdir DIR     working directory in the guest (default: the current one)
#   --mem MB          guest memory (default 2048)
#   --smp N           guest CPUs (default: nproc - 1, at least 1, at most 4)
#   --timeout S       kill QEMU after S seconds, exit 124 (default 1800, or SEA_VM_TIMEOUT)
#   --env NAME[=VAL]  pass one more variable (repeatable); SEA_* and PATH, HOME, VIRTUAL_ENV,
#                     PYTHONPATH, CI, TERM, LANG, LC_ALL, TZ, NO_COLOR, FORCE_COLOR, PY_COLORS
#                     are always passed when set (TERM=dumb when stdout is not a terminal)
#   --accel A         kvm or tcg (default: kvm only if the CPU shows vmx/svm and /dev/kvm works)
# Exit codes: the command's; 124 timeout; 125 the guest failed before or around the command;
# 2 usage.
# Environment: SEA_VM_DIR (cache, default <repo>/.vm); SEA_VM_9P_CACHE (9p cache mode, default
# loose, none for strict coherence); SEA_VM_RMEM (guest net.core.rmem_*, default 8 MiB);
# SEA_VM_QEMU_ARGS (extra QEMU arguments, split on spaces).
# Pitfall: pass a resolved interpreter (e.g. .venv/bin/python), not the pyenv python3 shim,
# which costs 11-15 s per call in the guest.
set -euo pipefail

here="$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd -- "$here/../.." && pwd)"
cache="${SEA_VM_DIR:-$repo/.vm}"

workdir="$PWD"
mem=2048
# One host CPU stays free for QEMU's I/O thread (9p, timers) and the host: on 2 CPUs a 1-vCPU
# guest ran the two-process tests with 2.3 % missed deadlines against 5.8 % with 2 vCPUs.
smp="$(nproc 2>/dev/null || echo 2)"
smp=$((smp - 1))
((smp < 1)) && smp=1
((smp > 4)) && smp=4
timeout_s="${SEA_VM_TIMEOUT:-1800}"
accel=""
extra_env=()

usage() { sed -n '2,22p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
die() { echo "[sea-vm] ERROR: $*" >&2; exit "${2:-125}"; }

while (($#)); do
    case "$1" in
        --workdir) workdir="${2:?--workdir needs a folder}"; shift 2 ;;
        --mem) mem="${2:?--mem needs MB}"; shift 2 ;;
        --smp) smp="${2:?--smp needs a count}"; shift 2 ;;
        --timeout) timeout_s="${2:?--timeout needs seconds}"; shift 2 ;;
        --env) extra_env+=("${2:?--env needs NAME[=VALUE]}"); shift 2 ;;
        --accel) accel="${2:?--accel needs kvm or tcg}"; shift 2 ;;
        -h | --help) usage; exit 0 ;;
        --) shift; break ;;
        *) echo "[sea-vm] unknown option: $1 (the command goes after --)" >&2; usage >&2; exit 2 ;;
    esac
done
(($#)) || { echo "[sea-vm] no command given" >&2; usage >&2; exit 2; }
[[ $mem =~ ^[0-9]+$ ]] || die "--mem must be a number of MB" 2
[[ $smp =~ ^[0-9]+$ ]] || die "--smp must be a number" 2
[[ $timeout_s =~ ^[0-9]+$ ]] || die "--timeout must be whole seconds" 2
[[ $(id -u) == 0 ]] || die "must run as root (virtio-9p passthrough of / needs it)"
wd="$(cd -- "$workdir" 2>/dev/null && pwd)" || die "no such working directory: $workdir" 2
workdir="$wd"

# A pyenv shim costs 11-15 s per call in the guest: swap it for the interpreter it points at.
cmd0="$1"
[[ $cmd0 == */* ]] || cmd0="$(command -v -- "$cmd0" 2>/dev/null || echo "$cmd0")"
if [[ $cmd0 == */.pyenv/shims/* ]] && command -v pyenv >/dev/null 2>&1; then
    if real="$(cd -- "$workdir" && pyenv which "${cmd0##*/}" 2>/dev/null)" && [[ -x $real ]]; then
        echo "[sea-vm] note: using $real instead of the pyenv shim $cmd0" >&2
        set -- "$real" "${@:2}"
    fi
fi

# Prepared already? If not, prepare now (idempotent).
if [[ ! -f $cache/current.env ]]; then
    echo "[sea-vm] not prepared yet: running tools/vm/prepare.sh" >&2
    SEA_VM_DIR="$cache" bash "$here/prepare.sh" --quiet >&2 || die "prepare.sh failed"
fi
# shellcheck source=/dev/null
. "$cache/current.env"
[[ -f ${SEA_VM_KERNEL:-} && -f ${SEA_VM_INITRD:-} ]] ||
    die "kernel or initramfs missing (${SEA_VM_KERNEL:-?}): run tools/vm/prepare.sh"
if [[ $here/guest-init.sh -nt $SEA_VM_INITRD ]]; then
    SEA_VM_DIR="$cache" bash "$here/prepare.sh" --quiet >&2 || die "prepare.sh failed"
    # shellcheck source=/dev/null
    . "$cache/current.env"
fi
qemu="$(command -v qemu-system-x86_64)" || die "qemu-system-x86_64 missing: run tools/vm/prepare.sh"

# Accelerator: KVM only where it can work (a nested guest without vmx/svm hangs under KVM).
if [[ -z $accel ]]; then
    accel=tcg
    if grep -qwE 'vmx|svm' /proc/cpuinfo && [[ -r /dev/kvm && -w /dev/kvm ]]; then
        accel=kvm
    fi
fi
# shellcheck disable=SC2054  # commas belong to QEMU option values
case "$accel" in
    kvm) accel_args=(-accel kvm -cpu host) ;;
    tcg) accel_args=(-accel tcg,thread=multi -cpu max) ;;
    *) die "--accel must be kvm or tcg" 2 ;;
esac

# Per-run folder on the shared filesystem: cmd.sh in, rc out.
mkdir -p "$cache/runs"
rundir="$(mktemp -d "$cache/runs/run.XXXXXX")"
qpid=""
# shellcheck disable=SC2317  # called by traps
cleanup() { rm -rf -- "$rundir"; }
# shellcheck disable=SC2317
on_signal() {
    # timeout(1) runs QEMU in its own process group, out of reach of the terminal's Ctrl-C.
    if [[ -n $qpid ]]; then
        kill -TERM "$qpid" 2>/dev/null || true
        wait "$qpid" 2>/dev/null || true
    fi
    echo "[sea-vm] interrupted: QEMU stopped" >&2
    exit "$1"
}
trap cleanup EXIT
trap 'on_signal 130' INT
trap 'on_signal 143' TERM
[[ $rundir != *[[:space:]]* ]] || die "the cache path must not contain spaces: $cache"

# Anything the guest must see that lives under /tmp would be hidden by the guest's tmpfs /tmp.
keeptmp=0
for p in "$rundir" "$workdir" "${VIRTUAL_ENV:-}" "$repo" "$1"; do
    [[ $p == /tmp || $p == /tmp/* ]] && keeptmp=1
done

{
    echo '# generated by tools/vm/run.sh'
    echo 'umask 022'
    names=(PATH HOME VIRTUAL_ENV PYTHONPATH CI TERM LANG LC_ALL TZ NO_COLOR FORCE_COLOR PY_COLORS)
    while IFS= read -r n; do names+=("$n"); done < <(compgen -e | grep '^SEA_' || true)
    for n in "${names[@]}"; do
        [[ -n ${!n+x} ]] && printf 'export %s=%q\n' "$n" "${!n}"
    done
    for e in "${extra_env[@]}"; do
        if [[ $e == *=* ]]; then
            printf 'export %s=%q\n' "${e%%=*}" "${e#*=}"
        elif [[ -n ${!e+x} ]]; then
            printf 'export %s=%q\n' "$e" "${!e}"
        fi
    done
    # The guest console is always a terminal; when ours is not (a pipe, a CI log), say so, so that
    # tools such as pytest do not print colour codes.
    [[ -t 1 ]] || echo 'export TERM=dumb'
    [[ -n ${PATH+x} ]] || echo 'export PATH=/usr/local/bin:/usr/bin:/bin:/usr/local/sbin:/usr/sbin:/sbin'
    echo 'export SEA_VM_GUEST=1'
    if [[ $keeptmp == 1 ]]; then echo 'export TMPDIR=/run/sea-tmp'; else echo 'export TMPDIR=/tmp'; fi
    printf 'cd -- %q || { echo "[sea-vm] no working directory %s in the guest"; exit 125; }\n' \
        "$workdir" "$workdir"
    printf 'exec'
    printf ' %q' "$@"
    printf '\n'
} >"$rundir/cmd.sh"

append="console=ttyS0 quiet loglevel=1 panic=-1 sea.run=$rundir"
[[ $keeptmp == 1 ]] && append+=" sea.keeptmp=1"
# cache=loose: about 3x faster imports than cache=none under TCG (the host's files are not
# expected to change while a guest runs). SEA_VM_9P_CACHE=none gives strict coherence.
p9cache="${SEA_VM_9P_CACHE:-loose}"
[[ $p9cache == none ]] || append+=" sea.9pcache=$p9cache"
[[ -n ${SEA_VM_RMEM:-} ]] && append+=" sea.rmem=$SEA_VM_RMEM"

# qboot instead of SeaBIOS: about 1 s less to boot under TCG.
firmware=()
[[ -f /usr/share/qemu/qboot.rom ]] && firmware=(-bios /usr/share/qemu/qboot.rom)

# shellcheck disable=SC2206  # deliberate word splitting of the extra arguments
extra_qemu=(${SEA_VM_QEMU_ARGS:-})
# shellcheck disable=SC2054  # commas belong to QEMU option values
qemu_cmd=(
    "$qemu" -nodefaults -no-user-config -machine pc "${accel_args[@]}"
    -smp "$smp" -m "$mem" -no-reboot -display none "${firmware[@]}"
    -kernel "$SEA_VM_KERNEL" -initrd "$SEA_VM_INITRD" -append "$append"
    -chardev stdio,id=con0,signal=off -serial chardev:con0
    -virtfs local,path=/,mount_tag=hostroot,security_model=passthrough,multidevs=remap
    "${extra_qemu[@]}"
)

# stdin from /dev/null: QEMU then leaves the terminal alone and the guest gets no input.
timeout --kill-after=5 "$timeout_s" "${qemu_cmd[@]}" </dev/null &
qpid=$!
qrc=0
wait "$qpid" || qrc=$?
qpid=""

if [[ -f $rundir/rc ]]; then
    rc="$(cat "$rundir/rc")"
    [[ $rc =~ ^[0-9]+$ ]] || die "guest wrote a bad exit code: $rc"
    exit "$rc"
fi
if ((qrc == 124 || qrc == 137)); then
    echo "[sea-vm] ERROR: timed out after ${timeout_s} s: QEMU killed (raise --timeout?)" >&2
    exit 124
fi
die "the guest exited without reporting the command's exit code (QEMU status $qrc)"
