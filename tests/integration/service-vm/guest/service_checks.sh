#!/bin/bash
# The checks of alignd.service, run as root in the VM under systemd
# (alignd-vmtest.service); the VM powers off when this ends. Every check
# prints "ALIGND_SVM_CHECK: PASS <name>" or "ALIGND_SVM_CHECK: FAIL <name>: why"
# on the console; the last line is "ALIGND_SVM_RESULT: PASS|FAIL". The names
# are those of checks.txt (the host fails the test when one of them did not
# pass). Every wait is bounded by the unit's own settings (read from systemd)
# plus a margin.
set -u
export SYSTEMD_PAGER="" SYSTEMD_COLORS=0 LC_ALL=C.UTF-8
# However this ends, the VM powers off at once (sysrq: no orderly shutdown,
# which waited here for minutes; the root is qemu's snapshot, the second
# disk is made anew by every run).
power_off() { sync; echo 1 > /proc/sys/kernel/sysrq; echo o > /proc/sysrq-trigger; }
trap power_off EXIT
FAILED=0
CAMS_YAML=/etc/alignd/alignd.yaml
EXAMPLES=/usr/share/doc/alignd/examples
SSD=/mnt/payload-ssd

say() { echo "[guest +$(cut -d' ' -f1 /proc/uptime)s] $*"; }
pass() { echo "ALIGND_SVM_CHECK: PASS $1"; }
fail() {
  echo "ALIGND_SVM_CHECK: FAIL $1: $2"
  FAILED=1
  echo "---- systemctl status alignd"
  systemctl status alignd --no-pager -l 2>&1 | head -n 20
  echo "---- journal of alignd.service (last 40 lines)"
  journalctl -u alignd --no-pager -n 40 -o short-monotonic 2>&1
  echo "----"
}
now() { echo "${EPOCHREALTIME/./}"; }                 # microseconds
secs() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", (b - a) / 1e6 }'; }
le() { awk -v a="$1" -v b="$2" 'BEGIN { exit !(a <= b) }'; }
prop() { systemctl show -p "$1" --value alignd; }
# A systemd time span as systemctl shows it ("10s", "1min 30s", "500ms") in seconds.
span() {
  local total=0 tok
  for tok in $1; do
    case "$tok" in
      *ms) total=$(awk -v t="$total" -v v="${tok%ms}" 'BEGIN { print t + v / 1000 }') ;;
      *min) total=$(awk -v t="$total" -v v="${tok%min}" 'BEGIN { print t + v * 60 }') ;;
      *s) total=$(awk -v t="$total" -v v="${tok%s}" 'BEGIN { print t + v }') ;;
      *) total=-1 ;;
    esac
  done
  echo "$total"
}
# wait_until SECONDS COMMAND...: polls every 0.1 s; the command's status at the end.
wait_until() {
  local limit=$(( $(now) + ${1%.*} * 1000000 )); shift
  until "$@"; do
    (( $(now) >= limit )) && { "$@"; return; }
    sleep 0.1
  done
}
health() { timeout 30 alignctl --json status 2>/dev/null; }
hjq() { health | jq -r "$@" 2>/dev/null; }
is_active() { [[ "$(prop ActiveState)" == active ]]; }
sets_written() { local n; n=$(hjq .storage.sets_written); [[ "$n" =~ ^[0-9]+$ ]] && echo "$n" || echo 0; }
sets_beyond() { (( $(sets_written) >= $1 )); }
main_pid() { prop MainPID; }
new_main_pid() { local p; p=$(main_pid); [[ "$p" != 0 && "$p" != "$1" ]]; }
index_rows() {  # index_rows SESSION_DIR: frame sets in its index (header not counted)
  [[ -f "$1/index.csv" ]] || { echo 0; return; }
  echo $(( $(wc -l < "$1/index.csv") - 1 ))
}
session_now() { hjq .storage.session; }
pgm_complete() {  # pgm_complete FILE: an 8-bit binary PGM ("P5\nW H\n255\n") with all its bytes
  local magic w h max size
  { read -r magic; read -r w h; read -r max; } < <(head -c 64 "$1" 2>/dev/null)
  size=$(stat -c %s "$1" 2>/dev/null) || return 1
  [[ "$magic" == P5 && "$max" == 255 ]] && ((size == ${#magic} + ${#w} + ${#h} + ${#max} + 4 + w * h))
}
rows_at_least() { (( $(index_rows "$1") >= $2 )); }
# fake_camera start|kill N: arv-fake-gv-camera-0.8 on 127.0.0.(N+1), serial ALIGND<N>,
# as a transient service.
fake_camera() {
  local unit="svm-fakecam$2" address="127.0.0.$(( $2 + 1 ))"
  if [[ "$1" == kill ]]; then
    systemctl kill --signal=SIGKILL "$unit"
    wait_until 5 bash -c "! systemctl is-active -q $unit"
    return
  fi
  systemctl reset-failed "$unit" 2>/dev/null
  systemd-run --quiet --collect --unit="$unit" /usr/bin/arv-fake-gv-camera-0.8 -i "$address" -s "ALIGND$2"
  # Listening on GVCP (UDP 3956) of its address.
  local key; key=$(printf '%02X%02X%02X%02X:0F74' $(( $2 + 1 )) 0 0 127)
  wait_until 10 grep -q "$key" /proc/net/udp
}
# start_and_wait_ready: `systemctl start`, which returns once READY=1 came (Type=notify).
start_blocking() { timeout "$(( ${START_TIMEOUT%.*} + 10 ))" systemctl start alignd; }

# ---- the unit's settings, as systemd has them (WatchdogUSec once it ran) ----
RESTART=$(span "$(prop RestartUSec)")
STOP_TIMEOUT=$(span "$(prop TimeoutStopUSec)")
START_TIMEOUT=$(span "$(prop TimeoutStartUSec)")
BURST=$(prop StartLimitBurst)
say "alignd.service as systemd shows it: $(systemctl show -p WatchdogUSec -p RestartUSec -p TimeoutStopUSec \
  -p TimeoutStartUSec -p StartLimitBurst -p StartLimitIntervalUSec alignd | paste -sd' ')"
say "alignd.service: RestartSec=$RESTART TimeoutStopSec=$STOP_TIMEOUT" \
    "TimeoutStartSec=$START_TIMEOUT StartLimitBurst=$BURST RestartPreventExitStatus=$(prop RestartPreventExitStatus)"
say "$(alignd --version | head -n1); $(nproc) CPUs; $(uname -r)"

# ---- the rig: loopback holds both camera addresses, two fake cameras, users, the second disk ----
ip link set lo up
ip addr add 127.0.0.2/8 dev lo
fake_camera start 0 && fake_camera start 1 || { echo "ALIGND_SVM_RESULT: FAIL the fake cameras do not start"; exit 1; }
useradd --no-create-home --groups alignd svm-operator
useradd --no-create-home svm-visitor
mount /dev/vdb "$SSD" || { echo "ALIGND_SVM_RESULT: FAIL cannot mount the second disk"; exit 1; }
install -d -o alignd -g alignd -m 0750 "$SSD/alignd"

# The shipped example for the fake cameras, as an operator would use it: copied
# next to the unit's config path, recording to the unit's recording root, the
# health socket where the unit has it, the align thread real-time and memory locked.
cp "$EXAMPLES/fake-gige.yaml" "$EXAMPLES/fake-gige-calibration.yml" /etc/alignd/
# Triggered at 2 Hz instead of 5: an emulated (TCG) guest on a loaded 2-core
# host pairs 5 Hz too slowly to keep a set within the stall limit.
sed -e 's#^\( *root:\).*#\1 /var/lib/alignd#' -e '/^health:/,/^ *socket:/d' \
  -e 's#trigger: {mode: software, rate: 5}#trigger: {mode: software, rate: 2}#' \
  /etc/alignd/fake-gige.yaml > "$CAMS_YAML"
grep -q "rate: 2}" "$CAMS_YAML" || { echo "ALIGND_SVM_RESULT: FAIL fake-gige.yaml has no 'trigger: {mode: software, rate: 5}'"; exit 1; }
# The stall limit (no frame set written for this long: no WATCHDOG=1) at 15 s
# instead of half of WatchdogSec, for the same reason (under a load average of
# 5-12 the fake cameras' frames went unmatched for 8 s and more).
STALL=15
cat >> "$CAMS_YAML" <<YAML
health:
  stall_limit_s: $STALL
realtime:
  align: {priority: 20}
  mlockall: true
YAML
cp "$CAMS_YAML" /etc/alignd/cameras.yaml
use_config() { cp "$1" "$CAMS_YAML"; }

# ---- ready-before-active: active (running) only once READY=1 came, with a set aligned ----
check_ready() {
  systemctl reset-failed alignd 2>/dev/null
  systemctl start --no-block alignd
  local t0 saw_activating=0 state pid
  t0=$(now)
  while :; do
    local -A u=()
    while IFS='=' read -r k v; do u[$k]=$v; done < <(systemctl show -p ActiveState -p SubState -p MainPID alignd)
    state="${u[ActiveState]}/${u[SubState]}"
    pid=${u[MainPID]}
    [[ "$state" == activating/start && "$pid" != 0 ]] && saw_activating=1
    [[ "$state" == active/running ]] && break
    if [[ "$state" == failed/* ]]; then fail ready-before-active "the start failed ($state)"; return; fi
    if ! le "$(secs "$t0" "$(now)")" "$(( ${START_TIMEOUT%.*} + 5 ))"; then
      fail ready-before-active "not active within TimeoutStartSec (state $state)"; return
    fi
    sleep 0.05
  done
  local aligned hstate
  aligned=$(hjq .pairs.aligned)
  hstate=$(hjq .state)
  say "active after $(secs "$t0" "$(now)") s; at that moment health: state $hstate, $aligned set(s) aligned"
  if ((saw_activating == 0)); then
    fail ready-before-active "never seen activating (start) with the process running: not waiting for READY=1"
  elif ! [[ "$aligned" =~ ^[0-9]+$ ]] || ((aligned < 1)); then
    fail ready-before-active "active, but health says '$aligned' sets aligned (READY=1 comes after the first set)"
  elif [[ "$hstate" != running && "$hstate" != degraded ]]; then
    fail ready-before-active "active in state '$hstate'"
  else
    pass ready-before-active
  fi
}

# ---- status-line: systemctl status shows alignd's STATUS= ----
check_status_line() {
  local st line
  st=$(systemctl status alignd --no-pager -l 2>&1)
  line=$(grep -m1 '^ *Status: "' <<<"$st")
  say "systemctl status: $line"
  # alignd's summary: "<state>[: <first reason>] | <n> sets written ... | d <px> px (<source>) ..."
  if ! [[ "$line" =~ Status:\ \"(running|degraded).*\|\ [0-9]+\ sets\ written.*\|\ d\ [0-9.-]+\ px ]]; then
    fail status-line "systemctl status shows no Status: line with alignd's summary: $st"
  else
    pass status-line
  fi
}

# ---- alignctl-group: the health socket serves the alignd group, refuses others ----
check_alignctl_group() {
  local out rc out2 rc2
  out=$(timeout 20 runuser -u svm-operator -- alignctl status 2>&1); rc=$?
  out2=$(timeout 20 runuser -u svm-visitor -- alignctl status 2>&1); rc2=$?
  say "svm-operator ($(id -Gn svm-operator)): exit $rc: $(head -n1 <<<"$out")"
  say "svm-visitor ($(id -Gn svm-visitor)): exit $rc2: $(head -n1 <<<"$out2")"
  if ((rc != 0)) || ! grep -Eq "^alignd: (running|degraded) " <<<"$out"; then
    fail alignctl-group "a member of group alignd: exit $rc: $out"
  elif ((rc2 != 3)) || ! grep -qi "permission denied" <<<"$out2"; then
    fail alignctl-group "another user: exit $rc2 (want 3, permission denied): $out2"
  else
    pass alignctl-group
  fi
}

# ---- output-default: frame sets land in the unit's recording root ----
check_output_default() {
  local s
  s=$(session_now)
  if [[ "$s" != /var/lib/alignd/* ]]; then
    fail output-default "the session is '$s', not under /var/lib/alignd"; return
  fi
  if ! wait_until 30 rows_at_least "$s" 3; then
    fail output-default "$(index_rows "$s") rows in $s/index.csv after 30 s"; return
  fi
  local last f missing=""
  last=$(tail -n1 "$s/index.csv")
  for f in $(tr ',' '\n' <<<"$last" | grep 'cam[0-9]/'); do [[ -s "$s/$f" ]] || missing+=" $f"; done
  if [[ -n "$missing" ]]; then
    fail output-default "files of the last row missing:$missing"
  else
    say "$(index_rows "$s") sets in $s"
    pass output-default
  fi
}

# ---- realtime-align: SCHED_FIFO at the configured priority, memory locked ----
check_realtime() {
  local pid tid="" t comm policy prio vmlck vmrss
  pid=$(main_pid)
  for t in /proc/"$pid"/task/*; do
    comm=$(cat "$t/comm" 2>/dev/null)
    [[ "$comm" == alignd-align ]] && tid=${t##*/}
  done
  if [[ -z "$tid" ]]; then fail realtime-align "no thread alignd-align in process $pid"; return; fi
  # /proc/<pid>/task/<tid>/stat: field 40 rt_priority, 41 policy (1 = SCHED_FIFO).
  read -r prio policy < <(awk '{ print $40, $41 }' "/proc/$pid/task/$tid/stat")
  vmlck=$(awk '/^VmLck:/ { print $2 }' "/proc/$pid/status")
  vmrss=$(awk '/^VmRSS:/ { print $2 }' "/proc/$pid/status")
  say "align thread $tid: policy $policy, rt_priority $prio ($(chrt -p "$tid" 2>&1 | tr '\n' ' '));" \
      "VmLck $vmlck kB, VmRSS $vmrss kB; health: $(hjq -c .realtime)"
  if [[ "$policy" != 1 || "$prio" != 20 ]]; then
    fail realtime-align "align thread: policy $policy priority $prio, configured SCHED_FIFO (1) 20"
  elif ((vmlck == 0 || vmlck < vmrss / 2)); then
    fail realtime-align "mlockall configured, but VmLck is $vmlck kB of VmRSS $vmrss kB"
  elif [[ "$(hjq .realtime.mlockall.applied)" != true ]]; then
    fail realtime-align "health says mlockall not applied: $(hjq -c .realtime.mlockall)"
  else
    pass realtime-align
  fi
}

# ---- second-disk, part 1: without a drop-in the other disk is read-only for alignd ----
# (ProtectSystem=strict: looked at in alignd's own mount namespace.)
SSD_READONLY=""
check_ssd_readonly() {
  local pid out
  pid=$(main_pid)
  out=$(nsenter -t "$pid" -m -- touch "$SSD/alignd/probe" 2>&1)
  say "without a drop-in, in alignd's mount namespace: touch $SSD/alignd/probe: ${out:-created}"
  grep -qi "read-only file system" <<<"$out" && SSD_READONLY=yes
  rm -f "$SSD/alignd/probe"
}

# ---- camera-unplugged: a lost camera is no reason for the watchdog; health says why ----
check_camera_unplugged() {
  local pid restarts t0 reason="" hold
  pid=$(main_pid)
  restarts=$(prop NRestarts)
  t0=$(now)
  fake_camera kill 1
  camera1_lost() { hjq '.reasons[]' | grep -q "camera 1.*not connected"; }
  if wait_until 15 camera1_lost; then
    reason=$(hjq '.reasons[]' | grep "camera 1" | head -n1)
  fi
  say "camera 1 killed; health after $(secs "$t0" "$(now)") s: $(hjq .state): $reason"
  # Away for longer than the stall limit plus WatchdogSec plus RestartSec: a
  # watchdog that took the lost camera for a hang has restarted alignd by then.
  hold=$(awk -v s="$STALL" -v w="$WATCHDOG" -v r="$RESTART" 'BEGIN { print int(s + w + r + 2) }')
  local end=$(( t0 + hold * 1000000 )) bad="" cur
  while (( $(now) < end )); do
    cur=$(systemctl show -p MainPID -p ActiveState alignd | sort | paste -sd' ')
    [[ "$cur" != "ActiveState=active MainPID=$pid" ]] && { bad="restarted ($cur)"; break; }
    sleep 0.5
  done
  local watchdog_msgs
  watchdog_msgs=$(journalctl -u alignd --no-pager -o cat --since "@$(( t0 / 1000000 ))" | grep -ci "watchdog timeout")
  local reconnect_log
  reconnect_log=$(journalctl -u alignd --no-pager -o short-monotonic --since "@$(( t0 / 1000000 ))" | grep -a "127.0.0.2" | tail -n 3)
  fake_camera start 1
  local back=0 written
  written=$(sets_written)
  camera1_back() { [[ "$(hjq '.cameras[1].connected')" == true ]] && sets_beyond $(( written + 3 )); }
  wait_until 60 camera1_back && back=1
  say "camera 1 away ${hold} s: main pid $(main_pid) (was $pid), NRestarts $(prop NRestarts) (was $restarts)," \
      "watchdog timeouts $watchdog_msgs; back: connected $(hjq '.cameras[1].connected'), sets $(sets_written) (were $written)" \
      "after $(secs "$t0" "$(now)") s"
  echo "$reconnect_log"
  if [[ -z "$reason" ]]; then
    fail camera-unplugged "health never named camera 1 as not connected: $(hjq -c .reasons)"
  elif [[ -n "$bad" || "$watchdog_msgs" != 0 || "$(prop NRestarts)" != "$restarts" ]]; then
    fail camera-unplugged "restarted while the camera was away (${hold} s; $bad; watchdog timeouts in the journal: $watchdog_msgs)"
  elif ((back == 0)); then
    fail camera-unplugged "no sets from camera 1 60 s after it came back: $(hjq -c .reasons)"
  else
    pass camera-unplugged
  fi
}

# ---- stop-drains: systemctl stop drains, closes the session, within TimeoutStopSec ----
check_stop_drains() {
  local s inv t0 elapsed rc
  s=$(session_now)
  wait_until 20 sets_beyond $(( $(sets_written) + 2 ))
  inv=$(prop InvocationID)
  t0=$(now)
  timeout "$(( ${STOP_TIMEOUT%.*} + 15 ))" systemctl stop alignd; rc=$?
  elapsed=$(secs "$t0" "$(now)")
  local result summary written rows last f bad="" unitlog
  result=$(prop Result)
  # systemd logs "Main process exited, code=..., status=..." only for an
  # unclean end, "Deactivated successfully." for an exit 0.
  unitlog=$(journalctl -u alignd --no-pager -o cat --since "@$(( t0 / 1000000 ))" | grep -E "Main process exited|Deactivated successfully|timed out|Killing")
  summary=$(journalctl _SYSTEMD_INVOCATION_ID="$inv" --no-pager -o cat | grep -m1 "^sets: ")
  written=$(sed -nE 's/.* ([0-9]+) written.*/\1/p' <<<"$summary")
  rows=$(index_rows "$s")
  last=$(tail -n1 "$s/index.csv")
  # The last row's files: complete 8-bit PGMs (the header's size plus width x height bytes).
  for f in $(tr ',' '\n' <<<"$last" | grep 'cam[0-9]/'); do
    pgm_complete "$s/$f" || bad+=" $f ($(stat -c %s "$s/$f" 2>&1))"
  done
  local tmp; tmp=$(find "$s" -name '*.tmp' | head -n3)
  say "stop took $elapsed s (TimeoutStopSec $STOP_TIMEOUT); Result=$result; systemd: '$unitlog';" \
      "alignd: '$summary'; $rows index rows; last row: $last"
  if ((rc != 0)) || ! le "$elapsed" "$STOP_TIMEOUT"; then
    fail stop-drains "systemctl stop: exit $rc after $elapsed s (TimeoutStopSec $STOP_TIMEOUT s)"
  elif [[ "$result" != success || "$unitlog" != *"Deactivated successfully."* || "$unitlog" == *"Main process exited"* ]]; then
    fail stop-drains "not a clean exit: Result=$result, systemd: '$unitlog'"
  elif [[ -z "$written" || "$written" != "$rows" ]]; then
    fail stop-drains "the summary says '$summary' but the index has $rows rows"
  elif [[ -n "$bad" || -n "$tmp" ]] || ((rows < 3)); then
    fail stop-drains "last row names incomplete files:$bad; temporary files left: $tmp"
  else
    pass stop-drains
  fi
}

# ---- config-error: exit 2, no restart, the journal names file, field and reason at priority err ----
check_config_error() {
  local inv t0 rc states=""
  sed 's/overflow: drop_newest/overflow: sideways/' /etc/alignd/cameras.yaml > "$CAMS_YAML"
  grep -q "overflow: sideways" "$CAMS_YAML" || { fail config-error "could not make the bad config"; return; }
  systemctl reset-failed alignd 2>/dev/null
  t0=$(now)
  start_blocking; rc=$?
  inv=$(prop InvocationID)
  # Longer than RestartSec: a restart would show as activating/auto-restart.
  local end=$(( $(now) + (${RESTART%.*} + 3) * 1000000 ))
  while (( $(now) < end )); do
    states+=" $(prop ActiveState)/$(prop SubState)"
    sleep 0.3
  done
  local status err restarts_scheduled
  status=$(prop ExecMainStatus)
  err=$(journalctl _SYSTEMD_INVOCATION_ID="$inv" -p err --no-pager -o cat)
  restarts_scheduled=$(journalctl -u alignd --no-pager -o cat --since "@$(( t0 / 1000000 ))" | grep -ci "scheduled restart")
  say "bad config: systemctl start exit $rc, ExecMainStatus=$status, states:$(tr ' ' '\n' <<<"$states" | uniq | paste -sd' ')"
  say "journal at priority err: $err"
  use_config /etc/alignd/cameras.yaml
  if ((rc == 0)) || [[ "$status" != 2 ]]; then
    fail config-error "systemctl start exit $rc, alignd exit status $status (want 2)"
  elif grep -qv "failed/failed" <<<"$(tr ' ' '\n' <<<"$states" | grep .)" || ((restarts_scheduled != 0)); then
    fail config-error "restarted after exit 2: states$states"
  elif ! grep -q "$CAMS_YAML" <<<"$err" || ! grep -q "pipeline.overflow" <<<"$err" || ! grep -q "sideways" <<<"$err"; then
    fail config-error "the journal at priority err does not name file, field and reason: '$err'"
  else
    pass config-error
  fi
  systemctl reset-failed alignd 2>/dev/null
}

# ---- second-disk, part 2: the replay config recording to the other disk with the drop-in ----
check_second_disk() {
  cat > /etc/alignd/replay.yaml <<YAML
calibration: /var/lib/alignd-vmtest/flight/calibration.yml
cameras:
  - {name: left, source: replay, replay: {path: /var/lib/alignd-vmtest/flight/cam0}}
  - {name: right, source: replay, replay: {path: /var/lib/alignd-vmtest/flight/cam1}}
disparity: {mode: fixed, px: 4}
storage: {root: $SSD/alignd, format: pgm, min_free_mb: 16}
YAML
  use_config /etc/alignd/replay.yaml
  # The drop-in the service documentation gives.
  mkdir -p /etc/systemd/system/alignd.service.d
  printf '[Service]\nReadWritePaths=%s/alignd\n' "$SSD" > /etc/systemd/system/alignd.service.d/output.conf
  systemctl daemon-reload
  systemctl reset-failed alignd 2>/dev/null
  local rc s rows=0
  start_blocking; rc=$?
  s=$(session_now)
  [[ -n "$s" ]] && wait_until 30 rows_at_least "$s" 3
  [[ -n "$s" ]] && rows=$(index_rows "$s")
  local src; src=$(findmnt -n -o SOURCE -T "$s" 2>/dev/null)
  say "with the drop-in: start exit $rc; session $s on $src with $rows sets, owner $(stat -c %U "$s" 2>&1)"
  if [[ -z "$SSD_READONLY" ]]; then
    fail second-disk "without ReadWritePaths= the other disk was writable for alignd (ProtectSystem=strict?)"
  elif ((rc != 0)) || [[ "$s" != "$SSD"/alignd/* || "$src" != /dev/vdb ]] || ((rows < 3)); then
    fail second-disk "with ReadWritePaths=: start exit $rc, session '$s' on '$src', $rows sets"
  else
    pass second-disk
  fi
}

# ---- watchdog-stop: a stopped (hung) daemon is restarted within WatchdogSec + RestartSec ----
# On the camera config: the restarted alignd must get frames from the fake
# cameras, which kept streaming towards the killed process (its control
# privilege held until the camera's heartbeat timeout, its acquisition left
# running): watchdog-restart-frames.
check_watchdog_stop() {
  local pid t0 t1 bound elapsed msg
  systemctl stop alignd
  use_config /etc/alignd/cameras.yaml
  systemctl reset-failed alignd 2>/dev/null
  start_blocking || { fail watchdog-stop "the camera config did not start"; return; }
  wait_until 30 sets_beyond 3
  say "before SIGSTOP: $(sets_written) sets written by $(main_pid) on the cameras"
  systemctl reset-failed alignd 2>/dev/null
  pid=$(main_pid)
  t0=$(now)
  kill -STOP "$pid"
  # + 2 s: systemd's kill and reaping and this loop's polling, on a loaded TCG guest.
  bound=$(awk -v w="$WATCHDOG" -v r="$RESTART" 'BEGIN { print w + r + 2 }')
  wait_until "$(( ${bound%.*} + 20 ))" new_main_pid "$pid"
  t1=$(now)
  elapsed=$(secs "$t0" "$t1")
  WATCHDOG_PID=$(main_pid)
  msg=$(journalctl -u alignd --no-pager -o cat --since "@$(( t0 / 1000000 ))" | grep -i "watchdog timeout" | head -n1)
  say "SIGSTOP to $pid: new main process $WATCHDOG_PID after $elapsed s (bound $bound s); '$msg'; NRestarts $(prop NRestarts)"
  if ! new_main_pid "$pid"; then
    fail watchdog-stop "no restart within $(( ${bound%.*} + 20 )) s of SIGSTOP"
  elif ! le "$elapsed" "$bound"; then
    fail watchdog-stop "restarted after $elapsed s, more than WatchdogSec + RestartSec (+2 s) = $bound s"
  elif [[ -z "$msg" || "$(prop NRestarts)" != 1 ]]; then
    fail watchdog-stop "restart not by the watchdog ('$msg', NRestarts $(prop NRestarts))"
  else
    pass watchdog-stop
  fi
  kill -CONT "$pid" 2>/dev/null
  # The new process: three sets written within TimeoutStartSec (here 10-30 s
  # to READY in the emulated guest; the cameras' control is free 3 s after the
  # last heartbeat of the stopped process, long before the restart).
  local got=""
  if new_main_pid "$pid"; then
    wait_until "${START_TIMEOUT%.*}" sets_beyond 3 && got=yes
  fi
  say "after the watchdog restart: $(sets_written) sets written by $(main_pid)" \
      "$(secs "$t1" "$(now)") s after it started; cameras connected: $(hjq -c '[.cameras[].connected]');" \
      "reasons: $(hjq -c .reasons)"
  if [[ -n "$got" ]]; then
    pass watchdog-restart-frames
  else
    fail watchdog-restart-frames "the restarted alignd wrote $(sets_written) sets in TimeoutStartSec ($START_TIMEOUT s): $(hjq -c .reasons)"
  fi
}

# ---- sigsegv-restart, start-limit: a crash is restarted; crashes in a row stop at StartLimitBurst ----
# The start counter is reset here (reset-failed): the watchdog restart above
# may be more than StartLimitIntervalSec ago by now. On the camera config a
# crash cycle took about 13 s in the emulated guest (the core dump of the
# locked memory), hence 20 s per start on top of RestartSec.
check_crashes() {
  systemctl reset-failed alignd 2>/dev/null
  local starts=0 last pid t0 limit segv_ok=""
  last=$(main_pid)
  t0=$(now)
  limit=$(awk -v b="$BURST" -v r="$RESTART" 'BEGIN { print int(b * (r + 20) + 10) }')
  while le "$(secs "$t0" "$(now)")" "$limit"; do
    [[ "$(prop ActiveState)" == failed ]] && break
    pid=$(main_pid)
    if [[ "$pid" != 0 && "$pid" != "$last" ]]; then
      starts=$((starts + 1)); last=$pid
    fi
    if [[ "$pid" != 0 && -d /proc/$pid && "$(cat /proc/$pid/comm 2>/dev/null)" == alignd ]]; then
      kill -SEGV "$pid" 2>/dev/null
      # The first crash: its restart.
      if [[ -z "$segv_ok" ]]; then
        if wait_until "$(( ${RESTART%.*} + 15 ))" new_main_pid "$pid"; then
          local msg; msg=$(journalctl -u alignd --no-pager -o cat --since "@$(( t0 / 1000000 ))" | grep -m1 "status=11/SEGV")
          say "SIGSEGV to $pid: restarted as $(main_pid) after $(secs "$t0" "$(now)") s; '$msg'"
          [[ -n "$msg" ]] && segv_ok=yes || segv_ok=no
        else
          segv_ok=no
        fi
      fi
    fi
    sleep 0.05
  done
  sleep "$(( ${RESTART%.*} + 2 ))"
  say "crashes: $starts starts since the counter was reset, in $(secs "$t0" "$(now)") s;" \
      "$(prop ActiveState)/$(prop Result), NRestarts $(prop NRestarts), main pid $(main_pid)"
  if [[ "$segv_ok" == yes ]]; then pass sigsegv-restart; else fail sigsegv-restart "SIGSEGV: no restart or no status=11/SEGV in the journal"; fi
  # systemd 252 refuses the start after the burst with "Start request repeated
  # too quickly" (the unit's Result stays that of the last crash, signal).
  local refused
  refused=$(journalctl -u alignd --no-pager -o cat --since "@$(( t0 / 1000000 ))" | grep -c "Start request repeated too quickly")
  if [[ "$(prop ActiveState)" != failed || "$refused" != 1 ]]; then
    fail start-limit "after $starts starts: $(prop ActiveState)/$(prop Result), 'Start request repeated too quickly' $refused times"
  elif ((starts != BURST)) || [[ "$(main_pid)" != 0 ]]; then
    fail start-limit "$starts starts (StartLimitBurst $BURST), main pid now $(main_pid)"
  else
    pass start-limit
  fi
  systemctl reset-failed alignd 2>/dev/null
}

check_ready
WATCHDOG=$(span "$(prop WatchdogUSec)")
say "WatchdogSec=$WATCHDOG (as the running unit has it)"
check_status_line
check_alignctl_group
check_output_default
check_realtime
check_ssd_readonly
check_camera_unplugged
check_stop_drains
check_config_error
check_second_disk
check_watchdog_stop
check_crashes

if ((FAILED == 0)); then echo "ALIGND_SVM_RESULT: PASS"; else echo "ALIGND_SVM_RESULT: FAIL"; fi
