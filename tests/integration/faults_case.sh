#!/usr/bin/env bash
# Fault injection against a running icid (DESIGN §7): misbehaving PLCs, a full disk under output.dir and
# record.dir, SIGKILL mid-scan. Each case asserts what the line sees (Modbus, ici-ctl status, the log) and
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
  "$bin/icid" "${small[@]}" --set modbus.port="$port" "$@" >>"$log" 2>&1 &
  pids+=($!)
  for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && return 0; sleep 0.2; done
  cat "$log"; echo "icid did not come up"; return 1
}
scan_ok() { # scan_ok PART: one scan start to finish on the control socket; it must end ok
  ctl start --part "$1"
  ctl wait-state idle --timeout 60
  ctl status >s; json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -q "('ok', $1)"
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
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
