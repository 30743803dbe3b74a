# Boots a QEMU guest under KVM when this host offers it and it works, under
# TCG otherwise: a broken KVM costs seconds, not the test's timeout. Sourced by
# the VM tests (bash):
#
#   . tests/integration/vm/vm_boot.sh
#   vm_boot <console log> <timeout s> <qemu arguments...>
#
# The qemu arguments are the machine's (kernel, initrd, memory, ...), without
# -accel, -cpu, -serial, -monitor or -display: vm_boot adds those. The guest's
# serial console (ttyS0) and qemu's own messages go to the console log and are
# printed as they come. Sets VM_BOOT_STATUS (qemu's exit status; 124 when the
# timeout ended it) and VM_BOOT_ACCEL (kvm or tcg, the one that ran last).
#
# A KVM boot is given up for TCG when, within its first seconds:
# - qemu reports `KVM internal error` (nested or partial KVM: qemu pauses the
#   guest and waits instead of exiting);
# - qemu's monitor reports the guest as not running (`info status`, polled);
# - the guest writes nothing to its console within ALIGND_VM_KVM_DEADLINE
#   seconds (default 10; a working KVM guest reaches its init in 1-2 s, so the
#   guest should write a line as its init starts).
#
# ALIGND_VM_ACCEL: unset, KVM if /dev/kvm can be opened, else TCG; `tcg`, TCG
# only; `kvm`, KVM first even without a usable /dev/kvm (the fallback's test).

vm_boot_log() { echo "[vm $(date +%H:%M:%S)] $*"; }

# vm_boot_run <accel> <console> <timeout> <kvm deadline or 0> <qemu args...>
# Sets VM_BOOT_STATUS; 200 means "KVM failed, try TCG".
vm_boot_run() {
  local accel="$1" console="$2" timeout="$3" deadline="$4"; shift 4
  local dir mon qpid tailpid start now status="" reason="" answer
  local -a accel_args
  if [[ "$accel" == kvm ]]; then accel_args=(-accel kvm -cpu host); else accel_args=(-accel tcg -cpu max); fi
  dir="$(mktemp -d "${TMPDIR:-/tmp}/vm_boot.XXXXXX")"
  mon="$dir/monitor"
  mkfifo "$mon.in" "$mon.out"
  : > "$console"
  vm_boot_log "booting under qemu ($accel), timeout ${timeout}s"
  qemu-system-x86_64 "${accel_args[@]}" "$@" -display none -monitor "pipe:$mon" \
    -serial stdio < /dev/null > "$console" 2>&1 &
  qpid=$!
  # Both ends held open here: qemu never blocks opening them, nor on EOF.
  exec {VM_BOOT_MON_IN}<> "$mon.in" {VM_BOOT_MON_OUT}<> "$mon.out"
  tail -n +1 -f --pid="$qpid" "$console" | tr -d '\r' &
  tailpid=$!
  start=$SECONDS
  while kill -0 "$qpid" 2>/dev/null; do
    now=$((SECONDS - start))
    if ((now >= timeout)); then
      reason="timeout"; break
    fi
    if [[ "$accel" == kvm ]]; then
      if grep -aq "KVM internal error" "$console"; then
        reason="qemu reported a KVM internal error"; break
      fi
      # Drain what the monitor said (its banner, earlier answers), then ask.
      while read -r -t 0.05 -u "$VM_BOOT_MON_OUT" answer; do
        answer="${answer//$'\r'/}"
        if [[ "$answer" == *"VM status:"* && "$answer" != *"VM status: running"* ]]; then
          reason="qemu's monitor: ${answer#*VM status: }"
        fi
      done
      [[ -n "$reason" ]] && break
      echo "info status" >&"$VM_BOOT_MON_IN" 2>/dev/null || true
      if ((deadline > 0 && now >= deadline)) && [[ ! -s "$console" ]]; then
        reason="no console output within ${deadline}s"; break
      fi
    fi
    sleep 0.5
  done
  if [[ -n "$reason" ]]; then
    kill "$qpid" 2>/dev/null || true
    sleep 1
    kill -9 "$qpid" 2>/dev/null || true
  fi
  wait "$qpid" 2>/dev/null && status=0 || status=$?
  wait "$tailpid" 2>/dev/null || true
  exec {VM_BOOT_MON_IN}>&- {VM_BOOT_MON_OUT}>&-
  rm -rf "$dir"
  if [[ "$reason" == timeout ]]; then
    VM_BOOT_STATUS=124
  elif [[ -n "$reason" ]]; then
    vm_boot_log "KVM failed after $((SECONDS - start)) s ($reason): booting under TCG instead"
    VM_BOOT_STATUS=200
  else
    VM_BOOT_STATUS=$status
  fi
}

vm_boot() {  # vm_boot <console log> <timeout s> <qemu args...>
  local console="$1" timeout="$2"; shift 2
  local start=$SECONDS left
  VM_BOOT_STATUS=0
  VM_BOOT_ACCEL=tcg
  local want="${ALIGND_VM_ACCEL:-}"
  if [[ "$want" == kvm || ( -z "$want" && -r /dev/kvm && -w /dev/kvm ) ]]; then
    VM_BOOT_ACCEL=kvm
    vm_boot_run kvm "$console" "$timeout" "${ALIGND_VM_KVM_DEADLINE:-10}" "$@"
    [[ $VM_BOOT_STATUS -ne 200 ]] && return 0
    VM_BOOT_ACCEL=tcg
    cp "$console" "$console.kvm"
  fi
  left=$((timeout - (SECONDS - start)))
  ((left < 1)) && left=1
  vm_boot_run tcg "$console" "$left" 0 "$@"
}
