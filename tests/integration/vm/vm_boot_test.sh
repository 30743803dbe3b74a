#!/usr/bin/env bash
# The KVM fallback of vm_boot.sh, against a stand-in qemu-system-x86_64 on
# PATH: a KVM that reports an internal error and pauses, one that pauses
# without a word, one that runs but never writes a line, and one that works.
# Each broken KVM must be given up for TCG within seconds.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
mkdir "$tmp/bin"
cat > "$tmp/bin/qemu-system-x86_64" <<'FAKE'
#!/usr/bin/env bash
# Stand-in qemu: FAKE_QEMU_KVM says what KVM does (error, paused, silent,
# works); under TCG it prints the result line and exits, or hangs when
# FAKE_QEMU_TCG=hang.
accel="" mon=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    -accel) accel="$2"; shift 2 ;;
    -monitor) mon="${2#pipe:}"; shift 2 ;;
    *) shift ;;
  esac
done
echo "$accel" >> "$FAKE_QEMU_LOG"
if [[ "$accel" == tcg ]]; then
  [[ "${FAKE_QEMU_TCG:-}" == hang ]] && while :; do sleep 0.2; done
  echo "ALIGND_VM_RESULT: PASS"; exit 0
fi
state=running
case "$FAKE_QEMU_KVM" in
  works) echo "ALIGND_VM_RESULT: PASS"; exit 0 ;;
  error) echo "KVM internal error. Suberror: 1"
         echo "emulation failure"
         echo "RAX=0000000000000000 RBX=0000000000000000"; state="paused (internal-error)" ;;
  paused) state="paused (internal-error)" ;;
  silent) ;;
esac
exec 3< "$mon.in" 4> "$mon.out"
echo "QEMU 7.2.0 monitor - type 'help' for more information" >&4
while :; do
  if read -r -t 0.2 -u 3 cmd; then
    echo "(qemu) $cmd" >&4
    [[ "$cmd" == "info status" ]] && echo "VM status: $state" >&4
  fi
done
FAKE
chmod +x "$tmp/bin/qemu-system-x86_64"
export PATH="$tmp/bin:$PATH" FAKE_QEMU_LOG="$tmp/qemu.log"
. "$here/vm_boot.sh"

failures=0
# check <name> <KVM behaviour> <want accel> <want status> <most seconds> [env...]
# (the boot's timeout: 30 s, or VM_TIMEOUT in env)
check() {
  local name="$1" kvm="$2" want_accel="$3" want_status="$4" most="$5"; shift 5
  local timeout=30 kv
  for kv in "$@"; do [[ "$kv" == VM_TIMEOUT=* ]] && timeout="${kv#VM_TIMEOUT=}"; done
  : > "$FAKE_QEMU_LOG"
  local start=$SECONDS took
  env "$@" FAKE_QEMU_KVM="$kvm" bash -c '. "$1"; shift; vm_boot "$@"; echo "$VM_BOOT_ACCEL $VM_BOOT_STATUS" > "$0/outcome"' \
    "$tmp" "$here/vm_boot.sh" "$tmp/console.log" "$timeout" -kernel none
  took=$((SECONDS - start))
  read -r accel status < "$tmp/outcome"
  local runs; runs="$(tr '\n' ' ' < "$FAKE_QEMU_LOG")"
  if [[ "$accel" != "$want_accel" || "$status" != "$want_status" ]] || ((took > most)); then
    echo "FAIL $name: ended under $accel with status $status after ${took}s (qemu runs: $runs);" \
         "wanted $want_accel, status $want_status, within ${most}s"
    failures=$((failures + 1))
  else
    echo "ok   $name: $accel, status $status, ${took}s (qemu runs: $runs)"
  fi
}
# The console deadline is long where the error or the monitor must be what
# is seen; short where the silence is.
check "KVM internal error" error tcg 0 10 ALIGND_VM_ACCEL=kvm ALIGND_VM_KVM_DEADLINE=25
check "KVM paused, no message" paused tcg 0 10 ALIGND_VM_ACCEL=kvm ALIGND_VM_KVM_DEADLINE=25
check "KVM running, no output" silent tcg 0 10 ALIGND_VM_ACCEL=kvm ALIGND_VM_KVM_DEADLINE=3
check "KVM working" works kvm 0 10 ALIGND_VM_ACCEL=kvm
check "TCG forced" error tcg 0 10 ALIGND_VM_ACCEL=tcg
check "TCG hangs: the timeout" error tcg 124 12 ALIGND_VM_ACCEL=kvm FAKE_QEMU_TCG=hang VM_TIMEOUT=8
grep -q "KVM internal error" "$tmp/console.log.kvm" || { echo "FAIL: the KVM run's console was not kept"; failures=$((failures + 1)); }
((failures == 0)) || exit 1
echo "all passed"
