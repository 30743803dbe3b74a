#!/usr/bin/env bash
# Runs vm_driver_test inside a QEMU VM booted from Debian's own kernel, with
# the kernel's vivid (virtual video capture) and gpio-sim (simulated GPIO chip)
# drivers loaded. gpio-sim is not built in Debian's kernel, so it is built here
# out of tree from linux-source against the matching linux-headers.
#
# Usage: run_vm_test.sh --binary PATH --work-dir DIR [--timeout SECONDS]
# Exit: 0 all tests passed in the VM; 1 a failure; 77 skipped (a package is
# missing: qemu-system-x86, linux-image-amd64, linux-headers-amd64,
# linux-source-6.1, busybox-static, cpio, build-essential, bc, flex, bison,
# libelf-dev, kmod).
#
# Everything built (vmlinux, gpio-sim.ko, the initramfs tree) is cached in
# DIR/<kernel version>/, so a rerun only repacks the initramfs and boots.
set -euo pipefail

BINARY=""
WORK=""
TIMEOUT=600
while [[ $# -gt 0 ]]; do
  case "$1" in
    --binary) BINARY="$2"; shift 2 ;;
    --work-dir) WORK="$2"; shift 2 ;;
    --timeout) TIMEOUT="$2"; shift 2 ;;
    *) echo "run_vm_test.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[[ -n "$BINARY" && -x "$BINARY" ]] || { echo "run_vm_test.sh: --binary: not an executable: '$BINARY'" >&2; exit 2; }
[[ -n "$WORK" ]] || { echo "run_vm_test.sh: --work-dir missing" >&2; exit 2; }
# Kbuild runs in the kernel tree: every path handed to it must be absolute.
WORK="$(realpath -m "$WORK")"
BINARY="$(realpath "$BINARY")"

skip() { echo "SKIPPED: $*"; exit 77; }
log() { echo "[vm $(date +%H:%M:%S)] $*"; }

# ---- what this needs, resolved on this machine ----
command -v qemu-system-x86_64 >/dev/null || skip "qemu-system-x86_64 not found (package qemu-system-x86)"
BUSYBOX=""
for b in /bin/busybox /usr/bin/busybox; do
  if [[ -x "$b" ]] && ! ldd "$b" >/dev/null 2>&1; then BUSYBOX="$b"; break; fi
done
[[ -n "$BUSYBOX" ]] || skip "no static busybox (package busybox-static)"
command -v cpio >/dev/null || skip "cpio not found (package cpio)"
command -v modprobe >/dev/null || skip "modprobe not found (package kmod)"
command -v make >/dev/null && command -v gcc >/dev/null || skip "make/gcc not found (package build-essential)"

# The newest installed Debian kernel that has its image, modules and headers.
KVER=""
for vmlinuz in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V -r); do
  v="${vmlinuz#/boot/vmlinuz-}"
  if [[ -f "/lib/modules/$v/modules.dep" && -e "/lib/modules/$v/build/Makefile" ]]; then KVER="$v"; break; fi
done
[[ -n "$KVER" ]] || skip "no kernel with image, modules and headers (packages linux-image-amd64 linux-headers-amd64)"
KMAJMIN="$(echo "$KVER" | sed -E 's/^([0-9]+\.[0-9]+).*/\1/')"
SRC_TAR="$(ls -1 /usr/src/linux-source-"$KMAJMIN".tar.* 2>/dev/null | head -n1 || true)"
[[ -n "$SRC_TAR" ]] || skip "no /usr/src/linux-source-$KMAJMIN.tar.* (package linux-source-$KMAJMIN)"
VIVID="$(modinfo -k "$KVER" -n vivid 2>/dev/null || true)"
[[ -n "$VIVID" && -f "$VIVID" ]] || skip "kernel $KVER has no vivid module"

CACHE="$WORK/$KVER"
mkdir -p "$CACHE"
log "kernel $KVER, source $SRC_TAR, cache $CACHE"

# ---- 1. kernel sources we need, the uncompressed vmlinux (PVH entry) ----
SRC="$CACHE/src"
TOP="linux-source-$KMAJMIN"
if [[ ! -f "$SRC/.done" ]]; then
  log "unpacking gpio-sim, irq_sim and extract-vmlinux from $SRC_TAR"
  rm -rf "$SRC"; mkdir -p "$SRC"
  tar -C "$SRC" -xf "$SRC_TAR" "$TOP/drivers/gpio/gpio-sim.c" "$TOP/drivers/gpio/gpiolib.h" \
      "$TOP/kernel/irq/irq_sim.c" "$TOP/scripts/extract-vmlinux"
  touch "$SRC/.done"
fi
if [[ ! -s "$CACHE/vmlinux" ]]; then
  log "extracting vmlinux from /boot/vmlinuz-$KVER"
  bash "$SRC/$TOP/scripts/extract-vmlinux" "/boot/vmlinuz-$KVER" > "$CACHE/vmlinux.tmp" \
    || { echo "extract-vmlinux failed on /boot/vmlinuz-$KVER" >&2; exit 1; }
  mv "$CACHE/vmlinux.tmp" "$CACHE/vmlinux"
fi
KERNEL="$CACHE/vmlinux"
# A kernel without the PVH entry note cannot boot from the ELF: use the bzImage.
if ! grep -q "^CONFIG_PVH=y" "/boot/config-$KVER" 2>/dev/null; then KERNEL="/boot/vmlinuz-$KVER"; fi

# ---- 2. gpio-sim.ko, out of tree ----
MOD="$CACHE/gpio-sim"
if [[ ! -f "$MOD/gpio-sim.ko" ]]; then
  log "building gpio-sim.ko against /lib/modules/$KVER/build"
  rm -rf "$MOD"; mkdir -p "$MOD"
  cp "$SRC/$TOP/drivers/gpio/gpio-sim.c" "$MOD/gpio-sim-main.c"
  cp "$SRC/$TOP/drivers/gpio/gpiolib.h" "$MOD/"
  # irq_sim is not built in Debian's kernel: link it into the module, with its
  # exports dropped and irq_to_desc() (not exported) replaced.
  sed -e '/EXPORT_SYMBOL_GPL/d' \
      -e 's/handle_simple_irq(irq_to_desc(irqnum))/generic_handle_irq(irqnum)/' \
      "$SRC/$TOP/kernel/irq/irq_sim.c" > "$MOD/irq_sim.c"
  grep -q "generic_handle_irq(irqnum)" "$MOD/irq_sim.c" \
    || { echo "irq_sim.c: the irq_to_desc() call to replace was not found" >&2; exit 1; }
  printf 'obj-m := gpio-sim.o\ngpio-sim-y := gpio-sim-main.o irq_sim.o\n' > "$MOD/Kbuild"
  make -s -C "/lib/modules/$KVER/build" M="$MOD" modules > "$MOD/build.log" 2>&1 \
    || { cat "$MOD/build.log"; echo "gpio-sim build failed" >&2; exit 1; }
fi

# ---- 3. the initramfs ----
ROOT="$CACHE/initramfs"
rm -rf "$ROOT"
mkdir -p "$ROOT"/{bin,sbin,dev,proc,sys,tmp,modules,test,lib,lib64,usr}
cp "$BUSYBOX" "$ROOT/bin/busybox"
# The test binary and every shared library it loads (with the loader).
cp "$BINARY" "$ROOT/test/vm_driver_test"
for lib in $(ldd "$BINARY" | awk '/=> \//{print $3} /^[ \t]*\/.*ld-linux/{print $1}'); do
  mkdir -p "$ROOT$(dirname "$lib")"
  cp -L "$lib" "$ROOT$lib"
done
# Modules in load order: vivid's and gpio-sim's dependencies, then themselves.
MODLIST="$ROOT/modules/order"
: > "$MODLIST"
add_modules() {  # add_modules <module name> [args for the last one]
  local line path
  while read -r line; do
    [[ "$line" == insmod* ]] || continue
    path="$(echo "$line" | awk '{print $2}')"
    local base; base="$(basename "$path")"
    [[ -f "$ROOT/modules/$base" ]] && continue
    case "$path" in
      *.ko.xz) xz -dc "$path" > "$ROOT/modules/${base%.xz}"; base="${base%.xz}" ;;
      *.ko.zst) zstd -qdc "$path" > "$ROOT/modules/${base%.zst}"; base="${base%.zst}" ;;
      *) cp "$path" "$ROOT/modules/$base" ;;
    esac
    echo "$base" >> "$MODLIST"
  done < <(modprobe -S "$KVER" --show-depends "$1")
}
add_modules vivid
for dep in $(modinfo -F depends "$MOD/gpio-sim.ko" | tr ',' ' '); do add_modules "$dep"; done
cp "$MOD/gpio-sim.ko" "$ROOT/modules/"
echo "gpio-sim.ko" >> "$MODLIST"

cat > "$ROOT/init" <<'INIT'
#!/bin/busybox sh
# A line at once: the boot's KVM check waits for the console's first output.
/bin/busybox echo "vm: init started"
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
mount -t tmpfs tmpfs /tmp
result() { echo "ALIGND_VM_RESULT: $*"; sync; poweroff -f; reboot -f; }
for m in $(cat /modules/order); do
  args=""
  [ "$m" = "vivid.ko" ] && args="n_devs=2 node_types=0x1,0x1"
  insmod /modules/$m $args || result "FAIL insmod $m"
done
mount -t configfs configfs /sys/kernel/config || result "FAIL mount configfs"
# One simulated chip: line 0 is the trigger output, line 1 the strobe input.
G=/sys/kernel/config/gpio-sim/chip0
mkdir $G $G/bank0 || result "FAIL gpio-sim configfs"
echo 4 > $G/bank0/num_lines
mkdir $G/bank0/line0 $G/bank0/line1
echo trigger_out > $G/bank0/line0/name
echo strobe_in > $G/bank0/line1/name
echo 1 > $G/live || result "FAIL gpio-sim live"
export ALIGND_VM_GPIO_CHIP=$(cat $G/bank0/chip_name)
export ALIGND_VM_GPIO_SYSFS=/sys/devices/platform/$(cat $G/dev_name)/$ALIGND_VM_GPIO_CHIP
export ALIGND_VM_VIDEO="$(ls /dev/video* | tr '\n' ' ')"
echo "vm: video nodes: $ALIGND_VM_VIDEO; gpio: $ALIGND_VM_GPIO_CHIP at $ALIGND_VM_GPIO_SYSFS"
# The removal tests take vivid and gpio-sim down: they run last.
/test/vm_driver_test --gtest_color=no --gtest_filter=-DeviceRemoval*
rc=$?
/test/vm_driver_test --gtest_color=no --gtest_filter=DeviceRemoval*
rc2=$?
if [ $rc -eq 0 ] && [ $rc2 -eq 0 ]; then result "PASS"; else result "FAIL rc=$rc,$rc2"; fi
INIT
chmod +x "$ROOT/init"
(cd "$ROOT" && find . -print0 | cpio --null -o -H newc --quiet) > "$CACHE/initramfs.cpio"
log "initramfs $(du -h "$CACHE/initramfs.cpio" | cut -f1), kernel $KERNEL"

# ---- 4. boot ----
# KVM when this host offers it and it works (real timing for vivid); TCG
# otherwise, which is slower (vivid drops frames; every test still holds) but
# needs nothing. A KVM that fails (an internal error, a paused guest, no
# console output) is given up within seconds (vm_boot.sh). ALIGND_VM_ACCEL=tcg
# forces TCG.
. "$(dirname "${BASH_SOURCE[0]}")/vm_boot.sh"
CONSOLE="$CACHE/console.log"
QEMU_ARGS=(-machine q35 -smp 2 -m 1536 -kernel "$KERNEL" -initrd "$CACHE/initramfs.cpio"
           -append "console=ttyS0 rdinit=/init panic=-1 quiet loglevel=4" -no-reboot)
result_line() { tr -d '\r' < "$CONSOLE" | grep -a '^ALIGND_VM_RESULT:' | tail -n1 || true; }
vm_boot "$CONSOLE" "$TIMEOUT" "${QEMU_ARGS[@]}"
status=$VM_BOOT_STATUS
line="$(result_line)"
if [[ -z "$line" && $status -ne 124 && "$VM_BOOT_ACCEL" == kvm ]]; then
  log "qemu with KVM ended without a result (exit $status): running under TCG instead"
  ALIGND_VM_ACCEL=tcg vm_boot "$CONSOLE" "$TIMEOUT" "${QEMU_ARGS[@]}"
  status=$VM_BOOT_STATUS
  line="$(result_line)"
fi
[[ $status -eq 124 ]] && { echo "FAILED: the VM did not finish within ${TIMEOUT}s" >&2; exit 1; }
log "result: ${line:-none}"
[[ "$line" == "ALIGND_VM_RESULT: PASS" ]] || exit 1
exit 0
