#!/usr/bin/env bash
# Fault injection against a running icid (DESIGN §7): a camera that dies (mid-scan or idle), falls silent, loses packets (at
# the camera, or on a lossy link with and without packet resend) or
# skips frame counters; a stage encoder that stops, freezes or runs backwards; misbehaving PLCs; a full disk
# under output.dir and record.dir; SIGKILL mid-scan. (The DDS subscriber cases are dds_case.sh slow-killed.) Each case asserts what the line sees (Modbus, ici-ctl status, the log) and
# what is kept (results of earlier scans byte for byte), and prints one line for docs/reliability.md:
#   RELIABILITY case=NAME detected=yes|no detected_s=S channels=A,B lost=none|WHAT recovered=yes|no recovered_s=S note=TEXT
# (note last: it runs to the end of the line).
# The times are measurements for the report, never asserted (the machine is noisy).
# Runs inside the test command's private network namespace; the disk cases re-run themselves in a private
# mount namespace too, where they mount small tmpfs file systems (root only).
# (tmpfs of 160 MiB: one result of the small sim scene is ~25-45 MiB.)
# usage: faults_case.sh BIN_DIR SOURCE_DIR WORK_DIR CASE
set -euo pipefail
bin="$1" src="$2" work="$3" case="$4"
here="$(cd "$(dirname "$0")" && pwd)"
case "$case" in
  disk-output|disk-record)
    if [ -z "${ICI_FAULTS_MOUNTNS:-}" ]; then
      if ! unshare --mount --propagation private -- true 2>/dev/null; then
        echo "skipped: a private mount namespace needs root (CAP_SYS_ADMIN)"; exit 77
      fi
      ICI_FAULTS_MOUNTNS=1 exec unshare --mount --propagation private -- "$0" "$@"
    fi ;;
esac
dir="$work/faults-$case"
umount "$dir/out" 2>/dev/null || true
umount "$dir/rec" 2>/dev/null || true
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.3f", b - a }'; }
mb() { mbpoll -m tcp -p "$port" -0 -1 "$@"; }
reg() { mb -t 3 -r "$1" -c 1 127.0.0.1 | sed -n 's/^\[[0-9]*\]:[[:space:]]*\([0-9-]*\).*/\1/p' | head -1; }
report() { echo "RELIABILITY case=$case $*"; }
# A small sim scene; paced variants make scans long enough to act on while they run.
small=(--set 'camera.sim.overrides=["transport.frames=48"]' --set recon.tgv.iterations=60
       --set control.socket="$dir/icid.sock")
paced=(--set 'camera.sim.overrides=["transport.frames=160"]' --set camera.sim.frame_rate_hz=20)
run_icid() { # run_icid LOG ARGS...: starts icid, waits until it serves and its camera is connected
  local log="$1"; shift
  "$bin/icid" ${pre[@]+"${pre[@]}"} "${small[@]}" --set modbus.port="$port" "$@" >>"$log" 2>&1 &
  pids+=($!)
  for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && return 0; sleep 0.2; done
  cat "$log"; echo "icid did not come up"; return 1
}
scan_ok() { # scan_ok PART: one scan start to finish on the control socket; it must end ok
  ctl start --part "$1"
  ctl wait-state idle --timeout 60
  ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -q "('ok', $1)"
}
# The camera cases: arv-fake-gv-camera-0.8 on 127.0.0.1 (its GVCP port is fixed: RESOURCE_LOCK gvcamera),
# the shipped example config (pre: --config first) with a 256x256 region, 48 frames a scan at 25 frames/s.
fake_gv() { # fake_gv [LOSS_PER_THOUSAND]: starts the fake camera, its pid in $fake
  arv-fake-gv-camera-0.8 -i 127.0.0.1 ${1:+-r "$1"} >>fake.log 2>&1 &
  fake=$!; pids+=($fake)
}
# The example's transport (-0.55 mm/s) follows the fake's pattern, so every scan measures heights: with
# +1.1 mm/s some measured none and failed (a reconstruction fault the camera cases are not about).
gv=(--set output.dir="$dir/out" --set scan.max_frames=48 --set camera.aravis.roi.width=256 --set camera.aravis.roi.height=256
    --set scan.frame_timeout_s=2 --set scan.reconnect_interval_s=0.5)
midscan() { # waits until the running scan has 8 frames
  local n
  for _ in $(seq 200); do
    n=$(ctl status | grep -o '"frames":[0-9]*' | head -1 | cut -d: -f2)
    [ "${n:-0}" -ge 8 ] && return 0
    sleep 0.02
  done
  echo "the scan did not get 8 frames"; return 1
}
connected() { # connected TIMEOUT_S: waits until the daemon's camera is connected
  for _ in $(seq $(( $1 * 5 ))); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && return 0; sleep 0.2; done
  ctl status; echo "the camera did not connect"; return 1
}
# DDS as the line sees it: ici-sub --events on this case's own domain prints every ScanEvent and each
# change of Health (state, and the fault code and message while one is latched).
dds_sub() { # dds_sub DOMAIN: sets $dds (the daemon's keys) and starts the subscriber
  dds=(--set dds.domain="$1" --set dds.source=line1)
  "$bin/ici-sub" --domain "$1" --source line1 --out "$dir/sub" --events --timeout 300 >sub.out 2>sub.err &
  pids+=($!)
}
wait_readers() { # the daemon's tile writer has matched the subscriber
  for _ in $(seq 100); do [ "$(ctl health | json "d['dds']['tile_readers']")" -ge 1 ] && return 0; sleep 0.1; done
  echo "ici-sub was not discovered"; return 1
}
dds_saw_fault() { # dds_saw_fault SCAN_ID CODE: a failed ScanEvent for the scan, Health in fault with the code
  for _ in $(seq 50); do grep -q "health line1: state fault, .*, fault $2: " sub.out && break; sleep 0.1; done
  cat sub.out
  grep -q "event line1 failed: scan $1 part [0-9]* failed" sub.out
  grep -q "health line1: state fault, .*, fault $2: " sub.out
}
sums() { (cd "$1" && find . -type f ! -name '.*' -print0 | sort -z | xargs -0 sha256sum); }
# Nothing in DIR looks complete without being so: every result.yaml has a scan.json beside it that says
# how the scan ended, and a result.yaml that says ok has its rasters.
no_false_complete() {
  /usr/bin/python3 - "$1" <<'PY'
import json, os, sys
root = sys.argv[1]
for d in sorted(os.listdir(root)):
    p = os.path.join(root, d)
    if not os.path.isdir(p):
        continue
    files = sorted(os.listdir(p))
    print(d, files)
    if "result.yaml" in files:
        text = open(os.path.join(p, "result.yaml")).read()
        assert "scan.json" in files, f"{d}: result.yaml without scan.json"
        if "status: ok" in text:
            assert "height.tiff" in files and "confidence.tiff" in files, f"{d}: ok result without its rasters"
    if "scan.json" in files:
        s = json.load(open(os.path.join(p, "scan.json")))
        assert s["status"] in ("ok", "failed", "aborted"), s["status"]
        if s["status"] == "ok":
            assert "result.yaml" in files and "height.tiff" in files, f"{d}: scan.json ok without its result"
PY
}

case "$case" in
  plc-flood)
    # 50 clients connect at once while a PLC polls and a scan runs: modbus.max_clients (16) are served,
    # the rest accepted and closed at once and counted; the poller and the scan are undisturbed.
    port=15701
    run_icid log "${paced[@]}"
    ctl start --part 1
    t0=$(now)
    /usr/bin/python3 "$here/faults_plc.py" "$port" flood 50 | tee r
    json "d['answered'], d['closed'], d['other'], d['poller']['errors']" <r | grep -qx "(15, 35, \[\], \[\])"
    json "d['poller']['answers'] >= 5 and d['recovered_s'] is not None" <r | grep -qx True
    ctl health >h; json "d['modbus']['clients_refused'] >= 35" <h | grep -qx True # (+ any refused retry of the recovery probe)
    grep -q "modbus: refusing .*clients already connected" log
    ctl stop; ctl wait-state idle --timeout 60
    ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('ok', 1)"
    report "detected=yes detected_s=0 channels=health,log lost=none recovered=yes" \
           "recovered_s=$(json "d['recovered_s']" <r) note=35 of 50 closed at accept and counted; poller's slowest answer $(json "d['poller']['worst_s']" <r) s; the scan ended ok"
    ;;
  plc-misbehave)
    # Garbage, a silent client, half a request and commands in the wrong state, against a running icid:
    # each bad client closed and counted, each bad command answered with its exception and not executed,
    # the poller undisturbed.
    port=15702
    run_icid log --set modbus.client_timeout_s=3 --set modbus.request_timeout_ms=300 # 3 s: 30 polls of margin on a loaded machine
    /usr/bin/python3 "$here/faults_plc.py" "$port" misbehave | tee r
    /usr/bin/python3 - r <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
w = d["writes"]
assert d["garbage_closed_s"] is not None, "garbage client left open"
assert d["silent_closed_s"] is not None, "silent client never closed"
assert d["half_request_closed_s"] is not None, "half request left open"
assert w["stop_idle"] == ["exception", 4] and w["abort_idle"] == ["exception", 4] and w["reset_idle"] == ["exception", 4], w
assert w["command_9"] == ["exception", 3] and w["holding_7"] == ["exception", 2], w
assert w["fc_1"] == [0x81, 1], w
assert d["state_before"] == d["state_after"] == 0, "state changed"
assert d["accepted_after"] == d["accepted_before"], "a refused command was counted as accepted"
assert (d["refused_writes"][0] << 16 | d["refused_writes"][1]) == 4, d["refused_writes"]  # 3 x 04 + 1 x 03
assert d["poller"]["errors"] == [] and d["poller"]["answers"] >= 5, d["poller"]
PY
    ctl health >h; json "d['modbus']['clients_bad_frames'] >= 1, d['modbus']['clients_timed_out'] >= 2" <h | tee c
    grep -qx "(True, True)" c
    scan_ok 2
    det=$(json "max(d['garbage_closed_s'], d['silent_closed_s'], d['half_request_closed_s'])" <r)
    report "detected=yes detected_s=$det channels=modbus_exception,health,log lost=none recovered=yes recovered_s=0" \
           "note=garbage closed in $(json "d['garbage_closed_s']" <r) s, a silent client in $(json "d['silent_closed_s']" <r) s (modbus.client_timeout_s 3), half a request in $(json "d['half_request_closed_s']" <r) s (request_timeout_ms 300); 5 wrong commands answered 04/03/02/01, none executed"
    ;;
  plc-start-storm)
    # 100 start writes a second for 2 s during one scan: exactly one accepted, the other 199 refused with
    # exception 04 and counted in input 18-19; the scan runs normally.
    port=15703
    run_icid log "${paced[@]}"
    /usr/bin/python3 "$here/faults_plc.py" "$port" storm 100 2 | tee r
    json "d['results'], d['accepted'], d['refused_writes'], d['state'], d['last_write_result']" <r | tee c
    grep -qx "({'ok': 1, 'exception_04': 199}, 1, 199, 1, 3)" c
    test "$(grep -c "scan .* started" log)" = 1
    ctl stop; ctl wait-state idle --timeout 60
    ctl status >s; json "d['last_scan']['status'], d['scans']" <s | grep -qx "('ok', 1)"
    report "detected=yes detected_s=$(json "d['worst_answer_s']" <r) channels=modbus_exception,modbus_input_18_20,log" \
           "lost=none recovered=yes recovered_s=0 note=1 start accepted, 199 refused with 04 in $(json "d['elapsed_s']" <r) s (slowest answer in 'in'); one scan, ended ok"
    ;;
  disk-output|disk-record)
    # output.dir or record.dir on a full file system: the scan fails with fault output (6) / record (7),
    # the message names the path and ENOSPC, nothing looks complete that is not, earlier results are
    # kept; once space returns, reset and the next scan is ok.
    port=$([ "$case" = disk-output ] && echo 15704 || echo 15705)
    mkdir -p out rec
    mount -t tmpfs -o size=160m tmpfs out
    args=(--set output.dir="$dir/out")
    if [ "$case" = disk-record ]; then
      mount -t tmpfs -o size=160m tmpfs rec; args+=(--set record.dir="$dir/rec")
      name=record code=7 full=rec
    else
      name=output code=6 full=out
    fi
    run_icid log "${args[@]}"
    scan_ok 1
    sums out >before
    dd if=/dev/zero of="$full/.fill" bs=64k 2>/dev/null || true # until ENOSPC
    df -h "$full"
    t0=$(now)
    ctl start --part 2
    ctl wait-state fault --timeout 60
    det=$(since "$t0")
    test "$(reg 0)" = 3; test "$(reg 3)" = "$code"                # Modbus: state fault, fault code
    ctl status | tee s
    json "d['fault']['name'], d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('$name', 'failed', 2)"
    json "d['fault']['message']" <s | tee msg
    grep -q "$dir/$full/" msg; grep -q "No space left on device" msg
    grep -q "scan .* failed: .*No space left on device" log
    find "$full" -maxdepth 2 | sort
    no_false_complete out
    # On the full disk only temporary names (removed) or nothing: no tile or result file of scan 2.
    id2=$(json "d['last_scan']['scan_id']" <s)
    if [ "$case" = disk-output ]; then
      test -z "$(find "out/$id2" -type f ! -name scan.running.json 2>/dev/null)"
    else
      test ! -e "rec/$id2/frames.csv"                              # a recording without frames.csv is not a scan
      json "d['status'], d['fault']['name']" <"out/$id2/scan.json" | grep -qx "('failed', 'record')"
    fi
    rm -f "$full/.fill"                                            # space returns
    t1=$(now)
    ctl reset
    ctl start --part 3
    rec=$(since "$t1")                                              # the line can run again
    ctl wait-state idle --timeout 60
    ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -q "('ok', 3)"
    if [ "$case" = disk-output ]; then # scan 2, whose failed result could not be written then, is closed now
      json "d['status'], d['part_id'], d['fault']['name'], 'No space left on device' in d['fault']['message']" \
        <"out/$id2/scan.json" | grep -qx "('failed', 2, 'output', True)"
      grep -q "status: failed" "out/$id2/result.yaml"
      grep -q "scan $id2: its failed result is written now" log
    fi
    sums out | grep -F -f <(awk '{print $2}' before) >after       # scan 1's files, byte for byte
    diff before after
    test "$(reg 0)" = 0; test "$(reg 3)" = 0
    if [ "$case" = disk-record ]; then test -s "rec/$(json "d['last_scan']['scan_id']" <s)/frames.csv"; fi
    kill -TERM "${pids[0]}"; wait "${pids[0]}"; pids=()
    umount "$dir/out"; if [ "$case" = disk-record ]; then umount "$dir/rec"; fi
    chan=modbus_input_0_3,status,log; [ "$case" = disk-record ] && chan+=,scan.json # (a full output.dir takes scan.json too)
    report "detected=yes detected_s=$det channels=$chan lost=none recovered=yes recovered_s=$rec" \
           "note=fault $code '$name' naming the path and ENOSPC; after the space returns: reset, start accepted, scan ok$([ "$case" = disk-output ] && echo "; the failed scan.json of the hit scan written then")"
    ;;
  sigkill)
    # SIGKILL mid-scan, then restart on the same output.dir: earlier results byte for byte intact, the
    # interrupted scan closed as failed (fault interrupted), the daemon idle and able to scan.
    port=15706
    # The scans before and after run unpaced (48 frames, --once and the restarted daemon); only the one
    # that is killed is paced (80 frames at 20 frames/s: 4 s of acquisition to kill it in).
    "$bin/icid" --once --part 1 "${small[@]}" --set modbus.port=0 --set output.dir="$dir/out" >log0 2>&1
    sums out >before
    run_icid log --set output.dir="$dir/out" "${paced[@]}" --set 'camera.sim.overrides=["transport.frames=80"]'
    ctl start --part 33
    sleep 1.5
    ctl status | tee s; json "d['state']" <s | grep -Eqx "scanning|processing"
    id=$(json "d['scan_id']" <s)
    test -e "out/$id/scan.running.json"
    kill -9 "${pids[0]}"; wait "${pids[0]}" 2>/dev/null || true; pids=()
    t0=$(now)
    test ! -e "out/$id/scan.json"
    run_icid log2 --set output.dir="$dir/out" 
    up=$(since "$t0")
    grep -q "scan $id (part 33) was interrupted" log2
    ctl status | tee s; json "d['state'], d['fault']" <s | grep -qx "('idle', None)"
    test "$(reg 0)" = 0
    json "d['status'], d['part_id'], d['fault']['name'], d['fault']['message'], d['verdict']['result']" \
      <"out/$id/scan.json" | tee j
    grep -qx "('failed', 33, 'interrupted', 'interrupted: the daemon stopped during the scan', 'fail')" j
    grep -q "status: failed" "out/$id/result.yaml"
    test ! -e "out/$id/scan.running.json"
    test -z "$(find out -name '.*.tmp.*')"
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    no_false_complete out
    scan_ok 34
    kill -TERM "${pids[0]}"; wait "${pids[0]}"; pids=()
    report "detected=yes detected_s=$up channels=scan.json,result.yaml,log lost=none recovered=yes recovered_s=$up" \
           "note=found at the restart, before the daemon serves: both times are kill to restarted daemon idle with its camera; the next scan ended ok"
    ;;
  camera-restart)
    # The camera dies mid-scan (SIGKILL of the fake camera) and comes back: the scan fails with
    # camera_lost or camera_timeout on every channel, earlier results are kept, the daemon reconnects by
    # itself and after a reset the next scan is ok.
    port=15710
    pre=(--config "$src/config/examples/fake-gv.yaml")
    dds_sub 40
    fake_gv
    run_icid log "${gv[@]}" "${dds[@]}"
    wait_readers
    scan_ok 1
    sums out >before
    ctl start --part 2
    midscan
    kill -9 "$fake"; wait "$fake" 2>/dev/null || true
    t0=$(now)
    ctl wait-state fault --timeout 30
    det=$(since "$t0")
    test "$(reg 0)" = 3; code=$(reg 3); echo "fault code $code"; [ "$code" = 1 ] || [ "$code" = 2 ]
    ctl status | tee s
    json "d['fault']['name'], d['last_scan']['status'], d['last_scan']['part_id']" <s |
      grep -Eqx "\('camera_(lost|timeout)', 'failed', 2\)"
    id2=$(json "d['last_scan']['scan_id']" <s)
    json "d['status'], d['fault']['name']" <"out/$id2/scan.json" | grep -Eqx "\('failed', 'camera_(lost|timeout)'\)"
    grep -q "status: failed" "out/$id2/result.yaml"
    grep -Eq "scan $id2 .*failed" log
    dds_saw_fault "$id2" "$code"
    no_false_complete out
    fake_gv
    t1=$(now)
    connected 30
    ctl reset
    ctl start --part 3
    rec=$(since "$t1")
    ctl wait-state idle --timeout 60
    ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('ok', 3)"
    ctl health | tee h; json "d['camera']['reconnects'] >= 1" <h | grep -qx True
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    kill -TERM "${pids[-2]}"; wait "${pids[-2]}"
    name=$(json "d['fault']['name'] if d['fault'] else '-'" <s)
    report "detected=yes detected_s=$det channels=modbus_input_0_3,status,log,scan.json,dds_event,dds_health" \
           "lost=none recovered=yes recovered_s=$rec note=fault $code ($([ "$code" = 1 ] && echo camera_lost || echo camera_timeout), scan.frame_timeout_s 2); recovered = camera restarted to reconnected (scan.reconnect_interval_s 0.5), reset and start accepted; next scan ok"
    ;;
  camera-lost-idle)
    # The camera dies while the daemon is idle (no scan, so no grab to time out): Aravis' heartbeat on the
    # control channel notices, the daemon reports the camera not connected on every channel and refuses
    # start as unavailable; when the camera is back it reconnects by itself and the next scan is ok.
    port=15712
    pre=(--config "$src/config/examples/fake-gv.yaml")
    fake_gv
    run_icid log "${gv[@]}"
    scan_ok 1
    sums out >before
    test "$(reg 15)" = 1                                            # camera connected
    kill -9 "$fake"; wait "$fake" 2>/dev/null || true
    t0=$(now)
    for _ in $(seq 150); do ctl status | grep -q '"camera_connected":false' && break; sleep 0.2; done
    det=$(since "$t0")
    ctl status | tee s; json "d['state'], d['camera_connected']" <s | grep -qx "('idle', False)"
    test "$(reg 15)" = 0
    if mb -t 4 -r 0 127.0.0.1 1 >err 2>&1; then echo "start without a camera accepted"; exit 1; fi
    test "$(reg 20)" = 4                                            # unavailable
    grep -q "camera lost while idle" log
    fake_gv
    t1=$(now)
    connected 30
    rec=$(since "$t1")
    scan_ok 2
    ctl health | tee h; json "d['camera']['reconnects'] >= 1" <h | grep -qx True
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    report "detected=yes detected_s=$det channels=modbus_input_15_20,status,health,log" \
           "lost=none recovered=yes recovered_s=$rec note=no scan running: the control channel's heartbeat (Aravis control-lost) marks the camera not connected and start is refused as unavailable; recovered = camera restarted to reconnected (scan.reconnect_interval_s 0.5); next scan ok"
    ;;
  camera-silent)
    # A camera that never answers (the fake camera SIGSTOPped: its sockets open, nothing comes back).
    # Before a scan: never connected, start refused as unavailable. Mid-scan: no frame within
    # scan.frame_timeout_s fails the scan. SIGCONT: it reconnects, reset, next scan ok.
    port=15711
    fake_gv
    sleep 0.5
    kill -STOP "$fake"
    "$bin/icid" --config "$src/config/examples/fake-gv.yaml" "${small[@]}" --set modbus.port="$port" "${gv[@]}" >>log 2>&1 &
    pids+=($!)
    for _ in $(seq 100); do ctl status >s 2>/dev/null && break; sleep 0.2; done
    sleep 2                                                         # a few connect attempts
    ctl status | tee s; json "d['state'], d['camera_connected']" <s | grep -qx "('idle', False)"
    test "$(reg 15)" = 0
    if mb -t 4 -r 0 127.0.0.1 1 >err 2>&1; then echo "start without a camera accepted"; exit 1; fi
    test "$(reg 20)" = 4                                            # unavailable
    if ctl start --part 1 2>err; then echo "start without a camera accepted"; exit 1; fi
    cat err; grep -q "camera" err
    kill -CONT "$fake"
    connected 30
    scan_ok 1
    sums out >before
    ctl start --part 2
    midscan
    kill -STOP "$fake"
    t0=$(now)
    ctl wait-state fault --timeout 30
    det=$(since "$t0")
    test "$(reg 0)" = 3; code=$(reg 3); echo "fault code $code"; [ "$code" = 1 ] || [ "$code" = 2 ]
    ctl status | tee s
    json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('failed', 2)"
    json "d['fault']['message']" <s | tee msg
    id2=$(json "d['last_scan']['scan_id']" <s)
    json "d['status']" <"out/$id2/scan.json" | grep -qx failed
    no_false_complete out
    kill -CONT "$fake"
    t1=$(now)
    connected 30
    ctl reset
    ctl start --part 3
    rec=$(since "$t1")
    ctl wait-state idle --timeout 60
    ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('ok', 3)"
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    kill -TERM "${pids[-1]}"; wait "${pids[-1]}"
    report "detected=yes detected_s=$det channels=modbus_input_0_3,modbus_input_15_20,status,log,scan.json" \
           "lost=none recovered=yes recovered_s=$rec note=silent before a scan: not connected, start refused (04, input 20 = 4); silent mid-scan: fault $code '$(cat msg)'; SIGCONT to reset and start accepted"
    ;;
  camera-loss-1|camera-loss-5|camera-loss-20)
    # Packet loss on the link (-r: lost packets per thousand; the fake camera does not answer resend
    # requests): lost packets are counted, frames that cannot be completed are dropped and counted, and
    # the light of every frame that arrives still follows its frame counter (the recording: light ==
    # sequence[index mod 4], gaps where frames died). A scan that gets frames is ok with them (1 %: about
    # 60 % of the 256x256 frames complete), one that gets none fails with a fault on every channel (20 %:
    # the camera is declared lost when no frame completes for 3 s); 5 % may end either way. Never ok with a
    # wrong frame. Two scans of 2 s on the same lossy link: the second ends the same way (after a reset
    # where the first failed), and the first one's files are unchanged by it.
    pct=${case#camera-loss-} permille=$(( ${case#camera-loss-} * 10 ))
    port=$(( 15711 + pct ))
    pre=(--config "$src/config/examples/fake-gv.yaml")
    fake_gv "$permille"
    # At 1 % about 40 % of the frames die, near the default share (scan.max_dropped_fraction 0.5) that
    # fails a scan as frames_lost: that case allows 0.9, since it is about counting what the link loses.
    # 5 % and 20 % run with the default: a scan left with a few frames fails, never ok.
    share=(); [ "$pct" = 1 ] && share=(--set scan.max_dropped_fraction=0.9)
    run_icid log "${gv[@]}" --set record.dir="$dir/rec" --set scan.max_frames=0 --set scan.frame_timeout_s=5 \
      "${share[@]}"
    for part in 5 6; do
      t0=$(now)
      ctl start --part $part
      sleep 2                                                         # 2 s of acquisition (50 frame periods)
      ctl stop || true                                                # refused if the scan has failed already
      for _ in $(seq 300); do ctl status | json "d['state']" | grep -Eqx "idle|fault" && break; sleep 0.1; done
      det=$(since "$t0")
      ctl status | tee s
      ctl health | tee h
      id=$(json "d['last_scan']['scan_id']" <s)
      st=$(json "d['last_scan']['status']" <s)
      lost=$(json "d['camera']['missing_packets']" <h) incomplete=$(json "d['camera']['frames_incomplete']" <h)
      test "$lost" -gt 0; test "$incomplete" -gt 0
      case "$pct:$st" in 1:ok|5:ok|5:failed|20:failed) ;; *) echo "loss $pct %: scan $st"; exit 1 ;; esac
      if [ "$st" = ok ]; then
        /usr/bin/python3 - "rec/$id/frames.csv" "out/$id/scan.json" <<'PY' | tee what
import csv, json, sys
rows = list(csv.DictReader(open(sys.argv[1])))
scan = json.load(open(sys.argv[2]))
idx = [int(r["index"]) for r in rows]
gaps = sum(b - a - 1 for a, b in zip(idx, idx[1:]))
wrong = [r for r in rows if int(r["light"]) != int(r["index"]) % 4]
print(f"scan ok with {len(rows)} frames, {gaps} gaps in the counter, {scan['counters']['frames_dropped']} counted as dropped")
assert not wrong, f"{len(wrong)} frames with the wrong light, first {wrong[0]}"
assert gaps > 0 and scan["counters"]["frames_dropped"] >= gaps, "gaps in the counter not counted as dropped"
assert scan["status"] == "ok", scan["status"]
PY
        test "$(reg 0)" = 0; test "$(reg 3)" = 0; test "$(reg 9)" -gt 0  # frames dropped (low word)
        chan=health,modbus_input_8_9,status,scan.json
        det=0                                                         # each frame counted as it is found missing
      else
        test "$(reg 0)" = 3; code=$(reg 3); test "$code" != 0
        json "d['status']" <"out/$id/scan.json" | grep -qx failed
        grep -q "status: failed" "out/$id/result.yaml"
        echo "scan failed: fault $code $(json "d['fault']['name'] + ': ' + d['fault']['message']" <s)" | tee what
        chan=health,modbus_input_0_3,status,log,scan.json
      fi
      no_false_complete out
      if [ $part = 5 ]; then sums out >before; firstwhat=$(tr -d '\n' <what); fi
      [ "$st" = ok ] || ctl reset
    done
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    kill -TERM "${pids[-1]}"; wait "${pids[-1]}"
    if [ "$st" = ok ]; then rec=0; recovered=yes; else rec=; recovered=no; fi
    report "detected=yes detected_s=$det channels=$chan lost=none recovered=$recovered recovered_s=$rec" \
           "note=-r $permille: $lost packets lost, $incomplete frames incomplete in two 2 s scans; first: $firstwhat; second: $(tr -d '\n' <what)$([ "$recovered" = yes ] || echo "; recovered: no, the link stays lossy and the next scan failed too, clearly")"
    ;;
  camera-lossy-link)
    # A GigE link that loses 5 % of the stream packets between the camera and the host (gige_lossy_link.py:
    # a relay process, since this kernel has no sch_netem for `tc qdisc add dev lo root netem loss 5%`;
    # it also answers resend requests from the packets the camera sent, which arv-fake-gv-camera-0.8
    # itself ignores). With packet resend (the default, camera.aravis.packet_resend) the daemon asks for
    # the lost packets, the scans complete and the resends are counted in the camera's health; the same
    # link with packet_resend false loses most 256x256 frames (about 50 packets each: 0.95^50 = 8 % come
    # through whole) and the scan fails, on every channel. Each scan: 48 frames or 3 s, whichever comes first.
    port=15731
    pre=(--config "$src/config/examples/fake-gv.yaml")
    fake_gv
    /usr/bin/python3 "$here/gige_lossy_link.py" 127.0.0.1 127.0.0.2 0.05 7 "$dir/link.json" >link.log 2>&1 &
    pids+=($!)
    link() { /usr/bin/python3 -c "import json,sys; d=json.load(open('$dir/link.json')); print(eval(sys.argv[1]))" "$1"; }
    lossy_scan() { # lossy_scan PART: one scan of at most 3 s; sets $st, leaves status in s and health in h
      ctl start --part "$1"
      for _ in $(seq 30); do ctl status | json "d['state']" | grep -Eqx "idle|fault" && break; sleep 0.1; done
      ctl stop 2>/dev/null || true                                  # refused once it has ended
      for _ in $(seq 300); do ctl status | json "d['state']" | grep -Eqx "idle|fault" && break; sleep 0.1; done
      ctl status | tee s
      ctl health | tee h
      st=$(json "d['last_scan']['status']" <s)
    }
    gvl=("${gv[@]}" --set camera.aravis.address=127.0.0.2)
    # 1. Resend on (the default): two scans, both ok.
    run_icid log "${gvl[@]}"
    t0=$(now)
    for part in 11 12; do
      lossy_scan $part
      test "$st" = ok
      test "$(reg 0)" = 0; test "$(reg 3)" = 0
    done
    det=$(since "$t0")
    resent=$(json "d['camera']['resent_packets']" <h) incomplete_on=$(json "d['camera']['frames_incomplete']" <h)
    frames_on=$(json "d['camera']['frames_completed']" <h)
    test "$resent" -gt 0                                             # the resends are counted
    sleep 0.6                                                        # the link's counts are written twice a second
    dropped_on=$(link "d['dropped']") packets_on=$(link "d['stream_packets']")
    link "d" | tee link_on
    # The link did lose its share: 3-7 % of the packets the camera sent (seeded, 5 % expected).
    /usr/bin/python3 -c "import sys; d, n = $dropped_on, $packets_on; assert 0.03 < d / n < 0.07, (d, n); print(f'{d} of {n} packets dropped ({100 * d / n:.1f} %)')"
    test "$(link "d['resend_requests']")" -gt 0
    no_false_complete out
    sums out >before
    kill -TERM "${pids[-1]}"; wait "${pids[-1]}"
    # 2. The same link without resends: the scan fails, as a link without them does.
    sleep 0.6
    packets_before=$(link "d['stream_packets']") requests_before=$(link "d['resend_requests']")
    run_icid log "${gvl[@]}" --set camera.aravis.packet_resend=false
    lossy_scan 13
    test "$st" = failed
    # Few frames complete: the scan fails as frames_lost (13), or as camera_timeout (2) when none completes
    # within scan.frame_timeout_s; both are on Modbus and in the status.
    test "$(reg 0)" = 3; code=$(reg 3); [ "$code" = 13 ] || [ "$code" = 2 ]
    json "d['fault']['name']" <s | grep -Eqx "frames_lost|camera_timeout"
    json "d['fault']['message']" <s | tee msg
    test "$(json "d['camera']['resent_packets']" <h)" = 0
    test "$(json "d['camera']['frames_incomplete']" <h)" -gt 0
    id=$(json "d['last_scan']['scan_id']" <s)
    json "d['status']" <"out/$id/scan.json" | grep -qx failed
    sleep 0.6
    test "$(link "d['resend_requests']")" = "$requests_before"       # nobody asked
    test "$(link "d['stream_packets']")" -gt "$packets_before"
    no_false_complete out
    sums out | grep -F -f <(awk '{print $2}' before) >after           # the ok scans' files, byte for byte
    diff before after
    kill -TERM "${pids[-1]}"; wait "${pids[-1]}"
    report "detected=yes detected_s=$det channels=health,status lost=none recovered=yes recovered_s=0" \
           "note=5 % of the stream packets dropped by a relay ($dropped_on of $packets_on); packet_resend true (default): 2 scans ok, $frames_on frames complete, $incomplete_on incomplete, $resent packets resent; packet_resend false: scan failed, fault $code '$(cut -c1-100 msg)'"
    ;;
  camera-counter-jump)
    # The camera's frame counter jumps (the sim camera skips frame ids 20-29: transport.drop_list): the ten
    # missing frames are counted as dropped, every frame keeps the light of its own counter, and the scan
    # is ok (the frames around the gap still cover the part; positions follow the counter). Nothing is
    # latched, so there is nothing to recover from: the line goes on.
    port=15730
    "$bin/icid" --once --part 1 "${small[@]}" --set modbus.port=0 --set output.dir="$dir/out" >log0 2>&1
    sums out >before
    jump='camera.sim.overrides=["transport.frames=48", "transport.drop_list=[20,21,22,23,24,25,26,27,28,29]"]'
    run_icid log --set output.dir="$dir/out" --set record.dir="$dir/rec" --set "$jump"
    ctl start --part 2
    ctl wait-state idle --timeout 60
    ctl status | tee s
    id2=$(json "d['last_scan']['scan_id']" <s)
    json "d['last_scan']['status'], d['last_scan']['frames'], d['last_scan']['dropped']" <s | grep -qx "('ok', 38, 10)"
    test "$(reg 8)" = 0; test "$(reg 9)" = 10                      # frames dropped, high word first
    test "$(reg 0)" = 0; test "$(reg 3)" = 0
    /usr/bin/python3 - "rec/$id2/frames.csv" "out/$id2/scan.json" <<'PY'
import csv, json, sys
rows = list(csv.DictReader(open(sys.argv[1])))
scan = json.load(open(sys.argv[2]))
idx = [int(r["index"]) for r in rows]
assert 19 in idx and 30 in idx and not set(range(20, 30)) & set(idx), idx
assert all(int(r["light"]) == int(r["index"]) % 4 for r in rows), "a frame with the wrong light"
c = scan["counters"]
print(f"{len(rows)} frames, dropped {c['frames_dropped']}, status {scan['status']}")
assert c["frames_dropped"] == 10 and c["frames_acquired"] == 38, c
assert scan["status"] == "ok", scan["status"]
PY
    grep -q "scan $id2 ok: 38 frames (10 dropped)" log
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    no_false_complete out
    kill -TERM "${pids[0]}"; wait "${pids[0]}"; pids=()
    report "detected=yes detected_s=0 channels=modbus_input_8_9,status,log,scan.json lost=none recovered=yes recovered_s=0" \
           "note=counter 19 -> 30: 10 frames counted as dropped as they are found missing, lights kept by counter; scan ok with 38 frames, coverage $(json "d['last_scan']['coverage']" <s); nothing latched"
    ;;
  encoder-stopped|encoder-frozen|encoder-backwards)
    # The stage controller (tests/support/stage_server.py, the sim camera riding the same stage) mid-scan:
    # stopped (SIGTERM: no answer), frozen (SIGUSR1: the same counts), backwards (SIGHUP: the stage runs back).
    # 64 frames at 20 frames/s, the stage at one frame step (0.0507 mm) per frame period. Each fails the scan
    # with fault 10 encoder_lost and its reason (no position; transport.encoder.stall_frames frames without
    # motion; a frame half a step behind the furthest), on every channel; after the stage is back (restarted,
    # unfrozen, forwards again) the next scan is ok and the earlier results are unchanged.
    case_no=$(( $(echo "stopped frozen backwards" | tr ' ' '\n' | grep -n "^${case#encoder-}$" | cut -d: -f1) ))
    port=$(( 15740 + case_no )) stage_port=$(( 15745 + case_no )) cpm=100000
    stage_up() {
      /usr/bin/python3 "$src/tests/support/stage_server.py" --port $stage_port --counts-per-mm $cpm \
        --start-mm 1234.5 --profile const:1.014 --trace "$dir/trace.txt" >>stage.log 2>&1 &
      stage=$!; pids+=($stage)
      for _ in $(seq 100); do
        mbpoll -m tcp -p $stage_port -0 -1 -t 4 -r 0 -c 2 127.0.0.1 >/dev/null 2>&1 && return 0
        sleep 0.1
      done
      echo "stage server did not come up"; cat stage.log; exit 1
    }
    enc=(--set transport.source=encoder --set transport.encoder.port=$stage_port
         --set transport.encoder.counts_per_mm=$cpm --set transport.encoder.poll_hz=500
         --set transport.encoder.stale_ms=200 --set transport.encoder.max_round_trip_us=20000
         --set camera.sim.stage=encoder --set camera.sim.frame_rate_hz=20
         --set camera.sim.stage_encoder.port=$stage_port --set camera.sim.stage_encoder.counts_per_mm=$cpm
         --set scan.max_dropped_fraction=1 # the sim skips exposures it cannot render in time under load
         --set output.dir="$dir/out" --set record.dir="$dir/rec")
    dds_sub $(( 40 + case_no ))
    stage_up
    run_icid log "${enc[@]}" "${dds[@]}" --set 'camera.sim.overrides=["transport.frames=64"]' # 3.2 s to act in
    wait_readers
    scan_ok 1
    sums out >before
    ctl start --part 2
    midscan
    case "$case" in
      encoder-stopped) kill -TERM "$stage"; wait "$stage" || true ;;
      encoder-frozen) kill -USR1 "$stage" ;;
      encoder-backwards) kill -HUP "$stage" ;;
    esac
    t0=$(now)
    for _ in $(seq 300); do ctl status | json "d['state']" | grep -Eqx "idle|fault" && break; sleep 0.1; done
    det=$(since "$t0")
    ctl status | tee s
    ctl health | tee h
    id2=$(json "d['last_scan']['scan_id']" <s)
    test "$(reg 0)" = 3; test "$(reg 3)" = 10                      # fault, encoder_lost
    json "d['fault']['name'], d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('encoder_lost', 'failed', 2)"
    json "d['fault']['message']" <s | tee msg
    case "$case" in
      encoder-stopped) grep -q "encoder lost: no position for frame" msg
                       json "d['encoder']['stale']" <h | grep -qx True ;;
      encoder-frozen) grep -q "encoder frozen or stage stopped: frames .* (transport.encoder.stall_frames 16" msg ;;
      encoder-backwards) grep -q "encoder ran backwards: frame " msg ;;
    esac
    json "d['status'], d['fault']['code']" <"out/$id2/scan.json" | grep -qx "('failed', 10)"
    grep -q "status: failed" "out/$id2/result.yaml"
    grep -q "scan $id2 failed: .*(encoder_lost)" log
    dds_saw_fault "$id2" 10
    no_false_complete out
    t1=$(now)
    case "$case" in
      encoder-stopped)                                              # no start while the encoder is gone
        ctl reset
        if mb -t 4 -r 0 127.0.0.1 1 >err 2>&1; then echo "start without an encoder accepted"; exit 1; fi
        test "$(reg 20)" = 4                                        # unavailable
        stage_up ;;
      encoder-frozen) kill -USR2 "$stage" ;;
      encoder-backwards) kill -TERM "$stage"; wait "$stage" || true; stage_up ;; # a stage that runs forward again
    esac
    for _ in $(seq 100); do ctl health | json "d['encoder']['stale']" | grep -qx False && break; sleep 0.1; done
    [ "$(reg 0)" = 0 ] || ctl reset
    ctl start --part 3
    rec=$(since "$t1")
    ctl wait-state idle --timeout 60
    ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -qx "('ok', 3)"
    sums out | grep -F -f <(awk '{print $2}' before) >after
    diff before after
    kill -TERM "${pids[-1]}"; wait "${pids[-1]}"
    report "detected=yes detected_s=$det channels=modbus_input_0_3,status,log,scan.json,dds_event,dds_health lost=none" \
           "recovered=yes recovered_s=$rec note=fault 10 '$(cut -c1-150 msg)...'; recovered = stage $(case "$case" in encoder-stopped) echo "restarted (a start refused with 04, input 20 = 4, until then)";; encoder-frozen) echo "unfrozen";; *) echo "restarted forwards";; esac) to start accepted; next scan ok"
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
