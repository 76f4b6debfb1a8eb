#!/usr/bin/env bash
# run-with-vcan.sh CMD [ARGS...]
# run-with-vcan.sh --check
#
# Runs CMD where a real SocketCAN vcan0 is up, and exits with CMD's status.
#
# - Host kernel with vcan (vcan0 exists, or `ip link add dev vcan0 type vcan`
#   works): vcan0 is brought up and CMD runs directly on the host.
# - Host kernel without CAN (containers, CI sandboxes): CMD runs inside a small
#   QEMU guest (TCG, no network) whose kernel has vcan0 up and whose root file
#   system is the host's own root, mounted over virtio-9p. The caller's working
#   directory, PATH, HOME and a few variables are carried over; CMD's
#   stdout and stderr are streamed to this script's stdout (the serial console,
#   merged, no stdin). The guest's TMPDIR is a private tmpfs.
#
# What the guest needs is installed with apt-get when missing (qemu-system-x86,
# busybox-static, cpio; can-utils for the cangen traffic of the vcan tests,
# on the host too, and optional: without it those tests skip and say why); the newest linux-image-6.1.0-N-amd64 is fetched with
# `apt-get download` and unpacked, never installed. Kernel, modules and the
# initramfs are cached in ${XDG_CACHE_HOME:-$HOME/.cache}/drive-hil-bench/vcan-guest
# (override: RUN_WITH_VCAN_CACHE) and rebuilt when missing or outdated; the
# kernel is chosen once (delete the cache folder to pick up a newer one).
#
# --check prepares everything (no boot) and tells whether CMD could be run.
#
# Exit status: CMD's status, or
#   77   neither vcan on the host nor a QEMU guest can be had (one-line reason)
#   124  the timeout expired (RUN_WITH_VCAN_TIMEOUT, seconds, default 1800)
#   125  the guest booted but did not report CMD's status (guest log shown)
#   2    usage error
#
# Environment:
#   RUN_WITH_VCAN_MODE     auto (default) | host | qemu  (qemu: even where the host has vcan)
#   RUN_WITH_VCAN_TIMEOUT  seconds for the whole guest run (default 1800)
#   RUN_WITH_VCAN_ENV      extra variable names to carry into the guest
#   RUN_WITH_VCAN_MEM      guest memory in MiB (default 2048)
#   RUN_WITH_VCAN_ACCEL    QEMU accelerator (default tcg; kvm has been seen to hang)
#   RUN_WITH_VCAN_9P_OPTS  extra 9p mount options in the guest (default cache=loose; empty: none)
#   RUN_WITH_VCAN_QEMU     the QEMU binary (default qemu-system-x86_64)
#   RUN_WITH_VCAN_CACHE    cache folder for kernel, modules, initramfs and job folders
set -euo pipefail

readonly EXIT_UNAVAILABLE=77
readonly EXIT_TIMEOUT=124
readonly EXIT_GUEST=125

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
INIT_TEMPLATE="$HERE/vcan-guest/init"
CACHE="${RUN_WITH_VCAN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/drive-hil-bench/vcan-guest}"
MODE="${RUN_WITH_VCAN_MODE:-auto}"
TIMEOUT="${RUN_WITH_VCAN_TIMEOUT:-1800}"
MEM="${RUN_WITH_VCAN_MEM:-2048}"
ACCEL="${RUN_WITH_VCAN_ACCEL:-tcg}"
QEMU="${RUN_WITH_VCAN_QEMU:-qemu-system-x86_64}"
# cache=loose: the guest caches the (mostly read-only) host tree; Python imports
# over 9p take about half the time. Host-side changes made during the run are
# not seen by the guest; the guest's writes are synced before power-off.
P9EXTRA="${RUN_WITH_VCAN_9P_OPTS-cache=loose}"
# Load order matters: each module needs the ones before it.
MODULES="virtio_ring virtio virtio_pci_legacy_dev virtio_pci_modern_dev virtio_pci netfs fscache 9pnet 9pnet_virtio 9p can can-raw can-dev vcan"
# Variables carried into the guest (if set on the caller's side).
CARRY_ENV="PATH HOME USER LOGNAME LANG LANGUAGE LC_ALL LC_CTYPE TZ TERM VIRTUAL_ENV PYTHONPATH PYTHONHASHSEED PYTHONDONTWRITEBYTECODE PYTHONUNBUFFERED PYTEST_ADDOPTS CI ${RUN_WITH_VCAN_ENV:-}"

say() { echo "run-with-vcan: $*" >&2; }
unavailable() { say "no vcan: $*"; exit "$EXIT_UNAVAILABLE"; }
usage() { sed -n '2,3p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; exit 2; }

as_root() {
    if [ "$(id -u)" = 0 ]; then "$@"
    elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then sudo -n "$@"
    else return 1
    fi
}

# ---------------------------------------------------------------- host vcan
host_vcan_up() {
    command -v ip >/dev/null 2>&1 || return 1
    if ! ip link show dev vcan0 >/dev/null 2>&1; then
        as_root modprobe vcan >/dev/null 2>&1 || true
        as_root ip link add dev vcan0 type vcan >/dev/null 2>&1 || return 1
    fi
    as_root ip link set vcan0 up >/dev/null 2>&1 || true
    local state
    state="$(ip link show dev vcan0 2>/dev/null)" || return 1
    [[ "$state" =~ [\<,]UP[,\>] ]]
}

# ---------------------------------------------------------------- guest parts
APT_UPDATED=
apt_install() {  # apt_install PKG... ; installs the missing ones
    command -v apt-get >/dev/null 2>&1 || return 1
    say "installing $* (apt-get)"
    if ! as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" >"$CACHE/apt.log" 2>&1; then
        [ -n "$APT_UPDATED" ] && return 1
        APT_UPDATED=1
        as_root apt-get update -qq >>"$CACHE/apt.log" 2>&1 || return 1
        as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" >>"$CACHE/apt.log" 2>&1 || return 1
    fi
}

find_busybox() {
    local b info
    for b in /bin/busybox /usr/bin/busybox; do
        [ -x "$b" ] || continue
        if command -v file >/dev/null 2>&1; then info="$(file -L "$b" 2>/dev/null)" || continue
        else info="$(dpkg -S "$b" 2>/dev/null)" || continue  # busybox-static's binary is static
        fi
        case "$info" in *"statically linked"*|*busybox-static*) echo "$b"; return 0 ;; esac
    done
    return 1
}

ensure_tools() {
    local need=()
    command -v "$QEMU" >/dev/null 2>&1 || need+=(qemu-system-x86)
    find_busybox >/dev/null || need+=(busybox-static)
    command -v cpio >/dev/null 2>&1 || need+=(cpio)
    command -v dpkg-deb >/dev/null 2>&1 || unavailable "no dpkg-deb to unpack a Debian kernel package"
    if [ ${#need[@]} -gt 0 ]; then
        apt_install "${need[@]}" || unavailable "cannot install ${need[*]} (need root and a Debian package source; log: $CACHE/apt.log)"
    fi
    command -v "$QEMU" >/dev/null 2>&1 || unavailable "$QEMU not found after installing qemu-system-x86"
    find_busybox >/dev/null || unavailable "no static busybox after installing busybox-static"
}

# can-utils (cangen) for the vcan tests' foreign traffic: wanted, not needed.
ensure_can_utils() {
    command -v cangen >/dev/null 2>&1 && return 0
    mkdir -p "$CACHE" 2>/dev/null || return 0
    apt_install can-utils || say "can-utils could not be installed (log: $CACHE/apt.log): tests that need cangen will skip"
}

kernel_candidates() {  # newest first: linux-image-6.1.0-N-amd64 with a download candidate
    local pkgs p
    pkgs="$(apt-cache search --names-only '^linux-image-6\.1\.0-[0-9]+-amd64$' 2>/dev/null | awk '{print $1}' | sort -V -r)"
    if [ -z "$pkgs" ] && [ -z "$APT_UPDATED" ]; then
        APT_UPDATED=1
        as_root apt-get update -qq >>"$CACHE/apt.log" 2>&1 || true
        pkgs="$(apt-cache search --names-only '^linux-image-6\.1\.0-[0-9]+-amd64$' 2>/dev/null | awk '{print $1}' | sort -V -r)"
    fi
    for p in $pkgs; do
        case "$(apt-cache policy "$p" 2>/dev/null)" in *"Candidate: (none)"*) ;; *) echo "$p" ;; esac
    done
}

decompress_module() {  # decompress_module SRC DEST.ko
    case "$1" in
        *.ko) cp "$1" "$2" ;;
        *.ko.xz) xz -dc "$1" >"$2" ;;
        *.ko.zst) zstd -qdc "$1" >"$2" ;;
        *.ko.gz) gzip -dc "$1" >"$2" ;;
        *) return 1 ;;
    esac
}

# Fetches and unpacks the kernel into $CACHE/kernel/<version>/ (vmlinuz and the
# needed modules, decompressed) and records the version in $CACHE/kernel/current.
ensure_kernel() {
    local cur=""
    [ -f "$CACHE/kernel/current" ] && cur="$(cat "$CACHE/kernel/current")"
    if [ -n "$cur" ] && [ -f "$CACHE/kernel/$cur/.complete" ]; then KVER="$cur"; return 0; fi
    command -v apt-get >/dev/null 2>&1 || unavailable "no apt-get to fetch a linux-image-6.1.0-*-amd64 kernel"
    local pkg work deb=""
    work="$(mktemp -d "$CACHE/kernel-download.XXXXXX")"
    chmod 755 "$work"  # apt-get download as root runs its fetcher as _apt
    for pkg in $(kernel_candidates); do
        say "fetching $pkg (apt-get download)"
        if (cd "$work" && apt-get download "$pkg" >>"$CACHE/apt.log" 2>&1); then
            deb="$(ls "$work"/*.deb 2>/dev/null | head -n1)"
            [ -n "$deb" ] && break
        fi
    done
    if [ -z "$deb" ]; then rm -rf "$work"; unavailable "cannot download a linux-image-6.1.0-*-amd64 package (log: $CACHE/apt.log)"; fi
    dpkg-deb -x "$deb" "$work/x"
    local vmlinuz kver dest m src
    vmlinuz="$(ls "$work"/x/boot/vmlinuz-* | head -n1)"
    kver="${vmlinuz##*/vmlinuz-}"
    dest="$CACHE/kernel/$kver"
    rm -rf "$dest"; mkdir -p "$dest/modules"
    cp "$vmlinuz" "$dest/vmlinuz"
    for m in $MODULES; do
        src="$(find "$work/x/lib/modules/$kver" -name "$m.ko" -o -name "$m.ko.*" | head -n1)"
        [ -n "$src" ] || { rm -rf "$work"; say "module $m missing from $pkg"; exit "$EXIT_GUEST"; }
        decompress_module "$src" "$dest/modules/$m.ko"
    done
    echo "$pkg" >"$dest/package"
    touch "$dest/.complete"
    echo "$kver" >"$CACHE/kernel/current"
    rm -rf "$work"
    KVER="$kver"
}

# Builds $CACHE/initrd-<kver>.gz: static busybox, the modules, /init.
ensure_initrd() {
    local busybox stamp want stage m
    busybox="$(find_busybox)"
    want="$KVER $(sha256sum "$INIT_TEMPLATE" "$busybox" | awk '{print $1}' | tr '\n' ' ')$MODULES"
    INITRD="$CACHE/initrd-$KVER.gz"
    stamp="$INITRD.stamp"
    if [ -f "$INITRD" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then return 0; fi
    say "building the guest initramfs for $KVER"
    stage="$(mktemp -d "$CACHE/initrd-stage.XXXXXX")"
    mkdir -p "$stage"/{bin,dev,proc,sys,newroot,modules}
    cp "$busybox" "$stage/bin/busybox"
    for m in $("$busybox" --list); do
        [ "$m" = busybox ] || ln -s busybox "$stage/bin/$m"
    done
    ln -s bin "$stage/sbin"
    cp "$INIT_TEMPLATE" "$stage/init"; chmod 755 "$stage/init"
    for m in $MODULES; do cp "$CACHE/kernel/$KVER/modules/$m.ko" "$stage/modules/"; done
    echo "$MODULES" >"$stage/modules/order"
    mknod -m 600 "$stage/dev/console" c 5 1 2>/dev/null || true
    (cd "$stage" && find . | cpio -o -H newc --quiet | gzip -1) >"$INITRD.part"
    mv "$INITRD.part" "$INITRD"
    echo "$want" >"$stamp"
    rm -rf "$stage"
}

prepare_guest() {
    [ "$(uname -m)" = x86_64 ] || unavailable "the QEMU guest recipe is for x86_64 hosts (this is $(uname -m))"
    mkdir -p "$CACHE/kernel" "$CACHE/jobs" 2>/dev/null || unavailable "cannot create the cache folder $CACHE"
    [ -f "$INIT_TEMPLATE" ] || { say "missing $INIT_TEMPLATE"; exit "$EXIT_GUEST"; }
    exec 9>"$CACHE/.lock"
    flock 9  # one builder at a time; parallel runs share the result
    # Job folders left behind by killed runs (a normal run removes its own).
    find "$CACHE/jobs" -mindepth 1 -maxdepth 1 -mmin +1440 -exec rm -rf {} + 2>/dev/null || true
    ensure_tools
    ensure_can_utils
    ensure_kernel
    ensure_initrd
    flock -u 9
}

shquote() { printf "'%s'" "${1//\'/\'\\\'\'}"; }

run_in_guest() {
    local job name cwd rc qemu_rc fsmodel start qpid interrupted
    job="$(mktemp -d "$CACHE/jobs/job.XXXXXX")"
    JOB="$job"
    trap 'rm -rf "$JOB"' EXIT
    mkdir "$job/tmp"
    cwd="$(pwd)"
    {
        echo "# written by run-with-vcan.sh; run by the guest's /init after chroot"
        for name in $CARRY_ENV; do
            [ -n "${!name+x}" ] && echo "export $name=$(shquote "${!name}")"
        done
        echo "export TMPDIR=$(shquote "$job/tmp")"
        echo "export RUN_WITH_VCAN_GUEST=1"
        echo "cd $(shquote "$cwd") || exit 126"
        printf 'exec'
        for a in "$@"; do printf ' %s' "$(shquote "$a")"; done
        printf '\n'
    } >"$job/run"
    case "$job" in *[[:space:]]*) say "the cache path must not contain white space: $job"; exit "$EXIT_GUEST" ;; esac

    # passthrough keeps owners and modes but needs root on the host side.
    if [ "$(id -u)" = 0 ]; then fsmodel=passthrough; else fsmodel=none; fi
    start=$(date +%s)
    # ttyS0 (stdio) carries the job's output; ttyS1 the kernel console, to a file.
    timeout -k 10 "$TIMEOUT" "$QEMU" \
        -accel "$ACCEL" -cpu Haswell-noTSX -smp 1 -m "$MEM" \
        -nographic -monitor none -serial stdio -serial "file:$job/kernel.log" \
        -vga none -no-reboot -net none -fw_cfg name=etc/sercon-port,string=0 \
        -kernel "$CACHE/kernel/$KVER/vmlinuz" -initrd "$INITRD" \
        -append "console=ttyS1 quiet loglevel=3 panic=-1 vcan_job=$job${P9EXTRA:+ vcan_9p=$P9EXTRA}" \
        -fsdev "local,id=r,path=/,security_model=$fsmodel,multidevs=remap" \
        -device virtio-9p-pci,fsdev=r,mount_tag=hostroot \
        </dev/null 2>"$job/qemu.stderr" &
    qpid=$!
    interrupted=
    trap 'interrupted=1; kill -TERM "$qpid" 2>/dev/null' INT TERM HUP
    while :; do
        qemu_rc=0
        wait "$qpid" || qemu_rc=$?
        kill -0 "$qpid" 2>/dev/null || break
    done
    trap - INT TERM HUP
    if [ -n "$interrupted" ]; then
        say "interrupted; the guest was stopped"
        exit 130
    fi
    if [ "$qemu_rc" = 124 ] || [ "$qemu_rc" = 137 ]; then
        say "timeout: the guest run exceeded ${TIMEOUT}s (RUN_WITH_VCAN_TIMEOUT); killed"
        exit "$EXIT_TIMEOUT"
    fi
    if [ ! -f "$job/status" ]; then
        say "the guest did not report a status (qemu exit $qemu_rc after $(( $(date +%s) - start ))s)"
        [ -s "$job/qemu.stderr" ] && { echo "--- qemu stderr"; cat "$job/qemu.stderr"; } >&2
        [ -s "$job/kernel.log" ] && { echo "--- guest kernel console (last 40 lines)"; tail -n 40 "$job/kernel.log"; } >&2
        exit "$EXIT_GUEST"
    fi
    rc="$(cat "$job/status")"
    return "$rc"
}

# ---------------------------------------------------------------- main
[ $# -gt 0 ] || usage
case "$1" in -h|--help) usage ;; esac
CHECK=
if [ "$1" = --check ]; then CHECK=1; shift; fi

case "$MODE" in
    auto|host)
        if host_vcan_up; then
            ensure_can_utils
            if [ -n "$CHECK" ]; then say "vcan0 is up on the host"; exit 0; fi
            exec "$@"
        fi
        [ "$MODE" = host ] && unavailable "the host kernel has no vcan (RUN_WITH_VCAN_MODE=host)"
        ;;
    qemu) ;;
    *) say "RUN_WITH_VCAN_MODE must be auto, host or qemu"; exit 2 ;;
esac

prepare_guest
if [ -n "$CHECK" ]; then say "the host kernel has no vcan; the QEMU guest is ready ($KVER)"; exit 0; fi
[ $# -gt 0 ] || usage
rc=0
run_in_guest "$@" || rc=$?
exit "$rc"
