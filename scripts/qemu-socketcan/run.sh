#!/usr/bin/env bash
# SocketCAN on a real Linux kernel: boots Debian's kernel under QEMU (software emulation, no
# KVM needed) with an initramfs holding busybox, the CAN modules and the statically linked
# tools/socketcan-check, and passes only if every check passed inside the guest.
# See docs/socketcan-qemu.md.
#
# Needs root for apt-get when qemu-system-x86, busybox-static or cpio are missing (CI runs as
# root on a fresh machine); no network but Debian's package archive through apt.
#
# Environment (all optional):
#   QEMU_SOCKETCAN_WORK     work dir (default target/qemu-socketcan); delete it for a cold run
#   QEMU_SOCKETCAN_DEBS     where downloaded .deb files are cached (default $WORK/debs)
#   QEMU_SOCKETCAN_KERNEL   kernel package (default: what linux-image-amd64 depends on)
#   QEMU_SOCKETCAN_TIMEOUT  seconds QEMU may run (default 300)
#   QEMU_SOCKETCAN_MODULES  modules to load (default "can can-dev can-raw vcan"; e.g. "can-raw"
#                           alone shows the harness failing when vcan is missing)
set -euo pipefail

start_ns=$(date +%s%N)
root=$(cd "$(dirname "$0")/../.." && pwd)
here="$root/scripts/qemu-socketcan"
cd "$root"
work=${QEMU_SOCKETCAN_WORK:-$root/target/qemu-socketcan}
debs=${QEMU_SOCKETCAN_DEBS:-$work/debs}
timeout_s=${QEMU_SOCKETCAN_TIMEOUT:-300}
# The modules the check needs; their dependencies are added from the modules' own metadata.
read -r -a wanted_modules <<<"${QEMU_SOCKETCAN_MODULES:-can can-dev can-raw vcan}"
mkdir -p "$work" "$debs"

say() { echo "qemu-socketcan: $*"; }
die() {
    echo "qemu-socketcan: FAILED: $*" >&2
    exit 1
}
# Seconds since the script started, with milliseconds.
elapsed() {
    local ms=$(( ($(date +%s%N) - start_ns) / 1000000 ))
    printf '%d.%03d' $((ms / 1000)) $((ms % 1000))
}

# --- host packages ------------------------------------------------------------------------

apt_updated=0
# Refreshes apt's package lists, once per run.
apt_update_once() {
    if [ "$apt_updated" -eq 0 ]; then
        say "apt-get update"
        apt-get update -qq
        apt_updated=1
    fi
}

# Installs the named Debian packages (a fresh machine may have stale or no package lists, so
# a failed attempt is retried once after apt-get update).
apt_install() {
    say "installing $*"
    export DEBIAN_FRONTEND=noninteractive
    if ! apt-get install -y -qq --no-install-recommends "$@" >"$work/apt-install.log" 2>&1; then
        apt_update_once
        apt-get install -y -qq --no-install-recommends "$@" >"$work/apt-install.log" 2>&1 \
            || { cat "$work/apt-install.log" >&2; die "apt-get install $*"; }
    fi
}

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }

missing=()
command -v qemu-system-x86_64 >/dev/null || missing+=(qemu-system-x86)
installed busybox-static || missing+=(busybox-static)
command -v cpio >/dev/null || missing+=(cpio)
command -v gzip >/dev/null || missing+=(gzip)
if [ "${#missing[@]}" -gt 0 ]; then
    apt_install "${missing[@]}"
fi
busybox=$(dpkg -L busybox-static | grep -E '/bin/busybox$' | head -n1)
[ -x "$busybox" ] || die "busybox-static installed but no bin/busybox in it"

# --- kernel package -----------------------------------------------------------------------

# The kernel image package that the linux-image-amd64 metapackage currently points at.
kernel_pkg=${QEMU_SOCKETCAN_KERNEL:-}
if [ -z "$kernel_pkg" ]; then
    find_kernel() {
        apt-cache depends linux-image-amd64 2>/dev/null \
            | sed -nE 's/^ *Depends: (linux-image-[0-9][^ ]*-amd64)$/\1/p' | head -n1
    }
    kernel_pkg=$(find_kernel)
    if [ -z "$kernel_pkg" ]; then
        apt_update_once
        kernel_pkg=$(find_kernel)
    fi
    [ -n "$kernel_pkg" ] || die "cannot tell which linux-image-*-amd64 package is current"
fi
kver=${kernel_pkg#linux-image-}

deb=$(find "$debs" -maxdepth 1 -name "${kernel_pkg}_*_amd64.deb" | head -n1)
if [ -z "$deb" ]; then
    say "downloading $kernel_pkg"
    # Older kernels' packages in the cache are no longer needed.
    find "$debs" -maxdepth 1 -name 'linux-image-*.deb' -delete
    # The sandbox option: apt's _apt user may not write into the work dir.
    download() { (cd "$debs" && apt-get download -qq -o APT::Sandbox::User=root "$kernel_pkg"); }
    download || { apt_update_once; download; } || die "apt-get download $kernel_pkg"
    deb=$(find "$debs" -maxdepth 1 -name "${kernel_pkg}_*_amd64.deb" | head -n1)
    [ -n "$deb" ] || die "apt-get download left no ${kernel_pkg}_*.deb in $debs"
fi
say "kernel package $(basename "$deb") ($(du -k "$deb" | cut -f1) KiB)"

# Only the kernel image and the CAN modules are unpacked.
kdir="$work/kernel/$kver"
if [ ! -e "$kdir/.unpacked" ]; then
    rm -rf "$kdir"
    mkdir -p "$kdir"
    dpkg-deb --fsys-tarfile "$deb" | tar -x -C "$kdir" --wildcards \
        './boot/vmlinuz-*' './lib/modules/*/kernel/net/can/*' \
        './lib/modules/*/kernel/drivers/net/can/*'
    touch "$kdir/.unpacked"
fi
vmlinuz="$kdir/boot/vmlinuz-$kver"
[ -f "$vmlinuz" ] || die "no boot/vmlinuz-$kver in $deb"
moddir="$kdir/lib/modules/$kver/kernel"

# --- modules in load order ----------------------------------------------------------------

# Path of module $1 (either spelling, - or _), compressed or not.
module_file() {
    local name=$1 f
    for f in "${name//_/-}" "${name//-/_}"; do
        find "$moddir" -name "$f.ko" -o -name "$f.ko.xz" -o -name "$f.ko.zst" -o -name "$f.ko.gz" \
            | head -n1 | grep . && return 0
    done
    return 1
}

# Uncompressed contents of module file $1 on stdout (busybox insmod may not read .xz).
module_bytes() {
    case $1 in
        *.ko) cat "$1" ;;
        *.ko.xz)
            command -v xz >/dev/null || apt_install xz-utils
            xz -dc "$1"
            ;;
        *.ko.zst)
            command -v zstd >/dev/null || apt_install zstd
            zstd -dc "$1"
            ;;
        *.ko.gz) gzip -dc "$1" ;;
    esac
}

# Appends module $1 to load_order after its dependencies (read from the module's .modinfo
# "depends=" entry, which is what depmod turns into modules.dep).
load_order=()
add_module() {
    local name=${1//_/-} file deps dep m
    for m in "${load_order[@]}"; do [ "$m" = "$name" ] && return 0; done
    file=$(module_file "$name") || die "module $name not found under $moddir"
    deps=$(module_bytes "$file" | tr '\0' '\n' | sed -n 's/^depends=//p')
    for dep in ${deps//,/ }; do add_module "$dep"; done
    load_order+=("$name")
}
for m in "${wanted_modules[@]}"; do add_module "$m"; done
say "modules in load order: ${load_order[*]}"

# --- the test binary ----------------------------------------------------------------------

# Statically linked, in its own target dir so the workspace's normal build cache stays valid.
say "building socketcan-check (static, release)"
# Symbols and line tables stripped (the workspace's release profile keeps line tables): a
# smaller initramfs loads and unpacks faster under emulation. Not optimised: it sends a few
# frames, and at opt-level 3 its build was 120 of the script's 141 s.
RUSTFLAGS="-C target-feature=+crt-static" CARGO_PROFILE_RELEASE_DEBUG=false \
    CARGO_PROFILE_RELEASE_OPT_LEVEL=0 CARGO_PROFILE_RELEASE_INCREMENTAL=false \
    CARGO_PROFILE_RELEASE_STRIP=symbols cargo build --quiet --locked --release \
    --target x86_64-unknown-linux-gnu -p socketcan-check --target-dir "$work/build"
check_bin="$work/build/x86_64-unknown-linux-gnu/release/socketcan-check"
if command -v readelf >/dev/null && readelf -l "$check_bin" | grep -q 'program interpreter'; then
    die "$check_bin is dynamically linked"
fi

# --- initramfs ----------------------------------------------------------------------------

stage="$work/initramfs"
rm -rf "$stage"
mkdir -p "$stage"/{bin,sbin,dev,proc,sys,tmp,etc,lib/modules}
cp "$busybox" "$stage/bin/busybox"
# One symlink per busybox applet (mount, insmod, poweroff, sh, ...), all in /bin.
for applet in $("$busybox" --list); do
    [ -e "$stage/bin/$applet" ] || ln -s busybox "$stage/bin/$applet"
done
for m in "${load_order[@]}"; do
    module_bytes "$(module_file "$m")" >"$stage/lib/modules/$m.ko"
done
cp "$check_bin" "$stage/bin/socketcan-check"
sed "s/@MODULES@/${load_order[*]}/g" "$here/init.in" >"$stage/init"
chmod 755 "$stage/init"
# A console node lets the kernel give PID 1 its stdin/stdout before devtmpfs is mounted
# (needs root; without it the init script still reopens /dev/console itself).
mknod -m 600 "$stage/dev/console" c 5 1 2>/dev/null || true
initrd="$work/initramfs.cpio.gz"
(cd "$stage" && find . -print0 | LC_ALL=C sort -z | cpio --null -o -H newc -R 0:0 --quiet) \
    | gzip -1 >"$initrd"
say "initramfs $(du -k "$initrd" | cut -f1) KiB; built at $(elapsed) s"

# --- boot ---------------------------------------------------------------------------------

log="$work/console.log"
# The serial console's CRs and the firmware's terminal escapes (reset, clear) go, so that the
# guest's lines start at the beginning of a line in the log.
strip_terminal() { sed -E $'s/\r//g; s/\x1b\\[[0-9;?]*[A-Za-z]//g; s/\x1bc//g'; }
say "booting $kver under qemu-system-x86_64 -accel tcg (timeout ${timeout_s} s)"
boot_ns=$(date +%s%N)
qemu_rc=0
timeout "$timeout_s" qemu-system-x86_64 -accel tcg -m 512 -nographic -no-reboot -net none \
    -kernel "$vmlinuz" -initrd "$initrd" -append "console=ttyS0 panic=-1 quiet" \
    </dev/null 2>&1 | strip_terminal >"$log" || qemu_rc=$?
boot_ms=$(( ($(date +%s%N) - boot_ns) / 1000000 ))
boot_s=$(printf '%d.%03d' $((boot_ms / 1000)) $((boot_ms % 1000)))

marker=$(grep -E '^SOCKETCAN-QEMU-RESULT: ' "$log" | tail -n1 || true)
if [ "${marker#SOCKETCAN-QEMU-RESULT: PASS exit=0 }" = "$marker" ]; then
    echo "----- guest console ($log) -----" >&2
    cat "$log" >&2
    echo "----- end of guest console -----" >&2
    [ "$qemu_rc" -eq 124 ] && echo "qemu-socketcan: QEMU timed out after ${timeout_s} s" >&2
    die "no PASS marker (${marker:-no marker at all}; qemu exit $qemu_rc)"
fi
# The guest's own report, then the figures.
grep -E '^(CHECK |socketcan-check: |socketcan-qemu: )' "$log" | grep -v ' passed, ' || true
say "PASS: guest uptime at result ${marker##*uptime=} s, QEMU wall time $boot_s s, script total $(elapsed) s"
# Last, the guest's closing count ("socketcan-check: N passed, N failed").
grep -E '^socketcan-check: [0-9]+ passed, [0-9]+ failed$' "$log"
