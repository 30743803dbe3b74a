#!/usr/bin/env bash
# alignd.service under a real systemd: a Debian 12 root with systemd as init,
# the freshly built package installed in it by apt-get, aravis-tools for two
# fake GigE Vision cameras, booted under qemu from Debian's own kernel; then
# guest/service_checks.sh breaks the service in the ways a payload meets
# (watchdog, crashes, a lost camera, a bad config, another disk) and checks
# what systemd and alignd do. Each check prints one
# "ALIGND_SVM_CHECK: PASS|FAIL <name>" line on the serial console; the test
# passes when every check of guest/checks.txt passed.
#
# Usage: run_service_vm_test.sh --build-dir DIR --cpack PATH --work-dir DIR
#                               [--mirror URL] [--timeout SECONDS]
# Exit: 0 every check passed; 1 a failure; 77 skipped (not root, a host tool
# of packages.txt missing, Debian's archive not reachable), naming why.
#
# Cached in the work directory (keyed on what each depends on, older ones
# removed): the Debian root with systemd, aravis-tools and the package's
# Depends (mmdebstrap; key: guest/packages.txt, the Depends, the mirror), the
# flight the replay config plays (rendered once), and the disk image made from
# the root with the package installed (key: that root, the package's control
# and md5sums, this script's image steps). A warm run makes the package, an
# initramfs and an empty second disk, and boots.
set -euo pipefail

BUILD=""
CPACK=""
WORK=""
MIRROR="http://deb.debian.org/debian"
TIMEOUT=900
while [[ $# -gt 0 ]]; do
  case "$1" in
    --build-dir) BUILD="$2"; shift 2 ;;
    --cpack) CPACK="$2"; shift 2 ;;
    --work-dir) WORK="$2"; shift 2 ;;
    --mirror) MIRROR="$2"; shift 2 ;;
    --timeout) TIMEOUT="$2"; shift 2 ;;
    *) echo "run_service_vm_test.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[[ -n "$BUILD" && -f "$BUILD/CPackConfig.cmake" ]] || { echo "--build-dir: no CPackConfig.cmake in '$BUILD'" >&2; exit 2; }
[[ -n "$CPACK" && -x "$CPACK" ]] || { echo "--cpack: not an executable: '$CPACK'" >&2; exit 2; }
[[ -n "$WORK" ]] || { echo "--work-dir missing" >&2; exit 2; }
HERE="$(cd "$(dirname "$0")" && pwd)"
WORK="$(realpath -m "$WORK")"
# vm_boot: KVM where it runs a guest, TCG otherwise (as the other VM test).
# shellcheck source=../vm/vm_boot.sh
. "$HERE/../vm/vm_boot.sh"

skip() { echo "SKIPPED: $*"; exit 77; }
log() { echo "[service-vm $(date +%H:%M:%S)] $*"; }
T0=$SECONDS

# ---- what this needs, resolved on this machine ----
[[ $(id -u) -eq 0 ]] || skip "not root: the guest root is made with chroot and mount (as the package install test)"
for tool in qemu-system-x86_64:qemu-system-x86 mmdebstrap:mmdebstrap mke2fs:e2fsprogs \
            cpio:cpio modprobe:kmod unshare:util-linux dpkg-deb:dpkg zstd:zstd xz:xz-utils; do
  command -v "${tool%%:*}" >/dev/null || skip "${tool%%:*} not found (package ${tool#*:})"
done
BUSYBOX=""
for b in /bin/busybox /usr/bin/busybox; do
  if [[ -x "$b" ]] && ! ldd "$b" >/dev/null 2>&1; then BUSYBOX="$b"; break; fi
done
[[ -n "$BUSYBOX" ]] || skip "no static busybox (package busybox-static)"
KVER=""
for vmlinuz in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V -r); do
  v="${vmlinuz#/boot/vmlinuz-}"
  if [[ -f "/lib/modules/$v/modules.dep" ]]; then KVER="$v"; break; fi
done
[[ -n "$KVER" ]] || skip "no kernel with its modules in /boot and /lib/modules (package linux-image-amd64)"
grep -q "CONFIG_RT_GROUP_SCHED=y" "/boot/config-$KVER" 2>/dev/null && \
  log "note: kernel $KVER has RT_GROUP_SCHED: SCHED_FIFO in a service's cgroup needs a runtime budget"

# The root, the flight and the image live in ALIGND_TEST_SERVICE_VM_CACHE when
# it is set (tools/test: outside the tree, so that a fresh clone reuses them),
# else in the work directory; this run's own files in the work directory.
CACHE="$(realpath -m "${ALIGND_TEST_SERVICE_VM_CACHE:-$WORK}")"
mkdir -p "$WORK" "$CACHE"
RUN="$WORK/run"
rm -rf "$RUN"
mkdir -p "$RUN"

# ---- 1. the package, as the package tests make it ----
log "cpack -G DEB of $BUILD"
"$CPACK" -G DEB --config "$BUILD/CPackConfig.cmake" -B "$RUN/deb" > "$RUN/cpack.log" 2>&1 \
  || { cat "$RUN/cpack.log"; echo "FAILED: cpack" >&2; exit 1; }
DEB="$(ls -1 "$RUN"/deb/*.deb | head -n1)"
[[ -f "$DEB" ]] || { cat "$RUN/cpack.log"; echo "FAILED: cpack made no .deb" >&2; exit 1; }
ARCH="$(dpkg-deb -f "$DEB" Architecture)"
# The Depends as package names (first of alternatives, no versions): they are
# installed with the base root, so that installing the package needs no download.
DEPENDS="$(dpkg-deb -f "$DEB" Depends | tr ',' '\n' | sed -E 's/\|.*//; s/\(.*\)//; s/[[:space:]]//g' \
  | grep . | sort -u | paste -sd, -)"

# ---- 2. the Debian 12 root with systemd (cached) ----
GUEST_PKGS="$(sed 's/#.*//' "$HERE/guest/packages.txt" | tr -s ' \n' '\n' | grep . | sort -u | paste -sd, -)"
KEY_A="$( { echo "1 $ARCH $MIRROR"; echo "$GUEST_PKGS"; echo "$DEPENDS"; } | sha256sum | cut -c1-16)"
BASE="$CACHE/base-$KEY_A.tar"
if [[ ! -f "$BASE" ]]; then
  log "mmdebstrap: Debian 12 ($ARCH) with $GUEST_PKGS and the package's Depends"
  if ! mmdebstrap --quiet --mode=root --variant=apt --architectures="$ARCH" \
       --include="$GUEST_PKGS,$DEPENDS" bookworm "$CACHE/base.partial.$$.tar" "$MIRROR" > "$RUN/mmdebstrap.log" 2>&1; then
    tail -n 20 "$RUN/mmdebstrap.log"
    rm -f "$CACHE/base.partial.$$.tar"
    skip "cannot make the Debian 12 root (mmdebstrap failed: Debian's archive $MIRROR not reachable?)"
  fi
  rm -f "$CACHE"/base-*.tar
  mv "$CACHE/base.partial.$$.tar" "$BASE"  # whole or not at all for a run beside this one
fi

# ---- 3. the disk image: the root with the package installed by apt-get (cached) ----
# What the image steps below are: a change to them makes a new image.
IMAGE_STEPS_REV="$(sed -n '/^# ---- 3\./,/^# ---- 4\./p' "$0" | sha256sum | cut -c1-16)"
KEY_B="$( { echo "$KEY_A $IMAGE_STEPS_REV"; dpkg-deb -f "$DEB"; dpkg-deb -I "$DEB" md5sums; } | sha256sum | cut -c1-16)"
IMAGE="$CACHE/root-$KEY_B.ext4"
if [[ ! -f "$IMAGE" ]]; then
  log "making the guest image (package $(basename "$DEB"))"
  TREE="$CACHE/tree.$$"
  rm -rf "$TREE"
  trap 'rm -rf "$TREE" "$CACHE/root.partial.$$.ext4"' EXIT  # a failed step leaves no tree behind
  mkdir -p "$TREE"
  tar -C "$TREE" -xf "$BASE"
  cp "$DEB" "$TREE/tmp/alignd.deb"
  inroot() {
    unshare --mount --fork /bin/sh -c 'mount -t proc proc "$0/proc" && exec chroot "$0" /bin/sh -c "$1"' \
      "$TREE" "export DEBIAN_FRONTEND=noninteractive LC_ALL=C.UTF-8; $1"
  }
  # apt-get as a payload engineer runs it; every Depends is in the root already.
  inroot "apt-get install -y -q --no-install-recommends -o Dpkg::Options::=--force-unsafe-io /tmp/alignd.deb" \
    > "$RUN/apt-install.log" 2>&1 || { cat "$RUN/apt-install.log"; echo "FAILED: apt-get install of the package" >&2; exit 1; }
  inroot "dpkg-query -W -f='\${Status}' alignd" | grep -q "install ok installed" \
    || { cat "$RUN/apt-install.log"; echo "FAILED: alignd is not installed after apt-get" >&2; exit 1; }
  rm -f "$TREE/tmp/alignd.deb"
  # A recorded flight for the replay config: 100 pairs at 5 Hz (20 s), rendered
  # once by the packaged simulator (30 s) and kept.
  FLIGHT="$CACHE/flight-320x256-100"
  if [[ ! -f "$FLIGHT/calibration.yml" ]]; then
    inroot "alignd-simulate --out /tmp/flight --frames 100 --fps 5 --altitude 80 \
            --width 320 --height 256 --format pgm" > "$RUN/simulate.log" 2>&1 \
      || { tail -c 2000 "$RUN/simulate.log"; echo "FAILED: alignd-simulate in the guest root" >&2; exit 1; }
    rm -rf "$FLIGHT"
    mv "$TREE/tmp/flight" "$FLIGHT"
  fi
  mkdir -p "$TREE/var/lib/alignd-vmtest"
  cp -a "$FLIGHT" "$TREE/var/lib/alignd-vmtest/flight"
  echo alignd-vm > "$TREE/etc/hostname"
  # A machine id: not a first boot (no presets applied, nothing enabled behind the test's back).
  echo 0123456789abcdef0123456789abcdef > "$TREE/etc/machine-id"
  : > "$TREE/etc/fstab"
  # The console belongs to the checks; nothing else runs on its own.
  for unit in serial-getty@ttyS0.service getty@tty1.service apt-daily.timer apt-daily-upgrade.timer \
              e2scrub_all.timer e2scrub_reap.service fstrim.timer; do
    ln -sf /dev/null "$TREE/etc/systemd/system/$unit"
  done
  cat > "$TREE/etc/systemd/system/alignd-vmtest.service" <<'UNIT'
[Unit]
Description=alignd service checks (the VM test)
After=multi-user.target
[Service]
Type=oneshot
ExecStart=/bin/bash /usr/local/lib/alignd-vmtest/service_checks.sh
TimeoutStartSec=900
FailureAction=poweroff-force
StandardOutput=tty
StandardError=tty
TTYPath=/dev/ttyS0
UNIT
  mkdir -p "$TREE/etc/systemd/system/multi-user.target.wants"
  ln -sf ../alignd-vmtest.service "$TREE/etc/systemd/system/multi-user.target.wants/alignd-vmtest.service"
  mkdir -p "$TREE/mnt/payload-ssd"
  SIZE_MB=$(( $(du -sm "$TREE" | cut -f1) * 13 / 10 + 300 ))
  rm -f "$CACHE"/root-*.ext4
  mke2fs -q -t ext4 -L alignd-root -d "$TREE" "$CACHE/root.partial.$$.ext4" "${SIZE_MB}M" \
    || { echo "FAILED: mke2fs -d of the guest root" >&2; exit 1; }
  mv "$CACHE/root.partial.$$.ext4" "$IMAGE"
  rm -rf "$TREE"
fi

# ---- 4. the initramfs: virtio and ext4, then the root's systemd ----
INITRD="$RUN/initramfs"
mkdir -p "$INITRD"/{bin,dev,proc,sys,newroot,modules,payload}
cp "$BUSYBOX" "$INITRD/bin/busybox"
: > "$INITRD/modules/order"
add_modules() {  # add_modules <module>: it and its dependencies, in load order
  local line path base
  while read -r line; do
    [[ "$line" == insmod* ]] || continue
    path="$(echo "$line" | awk '{print $2}')"
    base="$(basename "$path")"
    base="${base%.xz}"; base="${base%.zst}"
    [[ -f "$INITRD/modules/$base" ]] && continue
    case "$path" in
      *.ko.xz) xz -dc "$path" > "$INITRD/modules/$base" ;;
      *.ko.zst) zstd -qdc "$path" > "$INITRD/modules/$base" ;;
      *) cp "$path" "$INITRD/modules/$base" ;;
    esac
    echo "$base" >> "$INITRD/modules/order"
  done < <(modprobe -S "$KVER" --show-depends "$1")
}
for m in virtio_pci virtio_blk crc32c_generic ext4; do add_modules "$m"; done
cp "$HERE/guest/service_checks.sh" "$HERE/guest/checks.txt" "$INITRD/payload/"
cat > "$INITRD/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
echo "alignd-vm: initramfs"
fail() { echo "ALIGND_SVM_RESULT: FAIL initramfs: $*"; poweroff -f; }
for m in $(cat /modules/order); do insmod /modules/$m 2>/dev/null || grep -q "^${m%.ko} " /proc/modules || fail "insmod $m"; done
for i in $(seq 50); do [ -b /dev/vda ] && break; sleep 0.1; done
mount -t ext4 /dev/vda /newroot || fail "mount /dev/vda"
mkdir -p /newroot/usr/local/lib/alignd-vmtest
cp /payload/* /newroot/usr/local/lib/alignd-vmtest/
umount /proc /sys
mount --move /dev /newroot/dev
exec switch_root /newroot /lib/systemd/systemd
INIT
chmod +x "$INITRD/init"
(cd "$INITRD" && find . -print0 | cpio --null -o -H newc --quiet) > "$RUN/initramfs.cpio"

# ---- 5. the second disk (empty ext4, mounted at /mnt/payload-ssd in the guest) ----
truncate -s 256M "$RUN/payload-ssd.img"
mke2fs -q -t ext4 -L payload-ssd "$RUN/payload-ssd.img"

# ---- 6. boot ----
CONSOLE="$RUN/console.log"
log "booting $(basename "$IMAGE") (prepared in $((SECONDS - T0)) s), timeout ${TIMEOUT}s"
BOOT0=$SECONDS
vm_boot "$CONSOLE" "$TIMEOUT" -machine q35 -smp 2 -m 2048 -nic none \
  -kernel "/boot/vmlinuz-$KVER" -initrd "$RUN/initramfs.cpio" \
  -append "console=ttyS0 panic=-1 quiet loglevel=3 systemd.show_status=false" \
  -drive "file=$IMAGE,if=virtio,format=raw,snapshot=on" \
  -drive "file=$RUN/payload-ssd.img,if=virtio,format=raw" -no-reboot
log "qemu ($VM_BOOT_ACCEL) ended with $VM_BOOT_STATUS after $((SECONDS - BOOT0)) s; $((SECONDS - T0)) s in all"
[[ $VM_BOOT_STATUS -eq 124 ]] && { echo "FAILED: the VM did not finish within ${TIMEOUT}s" >&2; exit 1; }

# ---- 7. the verdict: every check listed ran and passed ----
# (grep -q on a file: in a pipeline under pipefail its early exit would fail the writer.)
tr -d '\r' < "$CONSOLE" > "$RUN/console.txt"
fails=0
while read -r name; do
  [[ -z "$name" || "$name" == \#* ]] && continue
  if ! grep -a -q "^ALIGND_SVM_CHECK: PASS $name\$" "$RUN/console.txt"; then
    echo "FAILED: check $name did not pass"
    fails=$((fails + 1))
  fi
done < "$HERE/guest/checks.txt"
grep -a -q "^ALIGND_SVM_RESULT: PASS" "$RUN/console.txt" || { echo "FAILED: no ALIGND_SVM_RESULT: PASS"; fails=$((fails + 1)); }
((fails == 0)) || exit 1
log "all checks passed"
