#!/usr/bin/env bash
# The icid binary with real peers: ici-ctl as the operator, a listening NOTIFY_SOCKET as systemd, mbpoll
# as the PLC (the Aravis fake camera's cases are in faults_case.sh). Runs inside the test command's private
# network namespace.
# usage: daemon_case.sh BIN_DIR SOURCE_DIR WORK_DIR CASE
set -euo pipefail
bin="$1" src="$2" work="$3" case="$4"
dir="$work/daemon-$case"
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"
# A small sim scene so a scan takes seconds.
small=(--set 'camera.sim.overrides=["transport.frames=48"]' --set recon.tgv.iterations=60 --set output.dir="$dir/results"
       --set control.socket="$dir/icid.sock" --set modbus.port=0)

case "$case" in
  check)
    "$bin/icid" --check
    for f in "$src"/config/icid.yaml "$src"/config/examples/*.yaml; do "$bin/icid" --config "$f" --check; done
    printf 'camera:\n  driver: sim\n  drivr: aravis\n' >bad.yaml
    if "$bin/icid" --config bad.yaml --check 2>err; then echo "bad config accepted"; exit 1; fi
    cat err
    grep -q "bad.yaml:3: camera.drivr: unknown key" err
    if "$bin/icid" --check --set pipeline.matchers=0 2>err; then echo "out of range accepted"; exit 1; fi
    cat err
    grep -q "pipeline.matchers" err
    if "$bin/icid" --check --set transport.source=encoder --set transport.encoder.sign=0 2>err; then
      echo "encoder sign 0 accepted"; exit 1; fi
    cat err
    grep -q "transport.encoder.sign" err
    if "$bin/icid" --check --set strobe.mode=select --set 'strobe.lines=[1, 2]' 2>err; then
      echo "2 strobe lines for 4 lights accepted"; exit 1; fi
    cat err
    grep -q "strobe.lines" err
    # GPIO strobes on a machine without the chip: the daemon does not start, and says why.
    if "$bin/icid" --once "${small[@]}" --set strobe.mode=select --set strobe.backend=gpiod \
        --set strobe.chip=gpiochip7 --set 'strobe.lines=[1, 2, 3, 4]' 2>err; then echo "missing GPIO chip accepted"; exit 1; fi
    cat err
    grep -q "/dev/gpiochip7: no such GPIO chip" err
    ;;
  once)
    # The README's main job: one scan on the simulated camera, results written and summarised.
    "$bin/icid" --once --part 77 "${small[@]}" | tee out
    grep -q "scan .* ok: 48 frames (0 dropped)" out
    id=$(ls results)
    grep -q "status: ok" "results/$id/result.yaml"
    json "d['status'], d['part_id'], d['counters']['frames_acquired']" <"results/$id/scan.json" | tee s
    grep -q "('ok', 77, 48)" s
    ;;
  ctl)
    # Paced camera (20 frames/s, 160 frames: 8 s) so commands arrive during the scan, also on a loaded
    # machine (48 frames, 2.4 s, were acquired before the stop once under ctest's load).
    "$bin/icid" "${small[@]}" --set 'camera.sim.overrides=["transport.frames=160"]' --set camera.sim.frame_rate_hz=20 \
      >log 2>&1 &
    pids+=($!)
    ctl wait-state idle --timeout 30
    for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
    ctl status | tee s && json "d['state'], d['camera_connected']" <s | grep -q "('idle', True)"
    if ctl stop 2>err; then echo "stop while idle accepted"; exit 1; fi
    grep -q "not scanning" err
    ctl start --part 12
    if ctl start --part 13 2>err; then echo "second start accepted"; exit 1; fi
    grep -q "not idle" err
    ctl status | tee s && json "d['state'], d['part_id']" <s | grep -q "('scanning', 12)"
    # Stop once the scan has enough frames for a result, not after a fixed time: under asan beside
    # another test only 4 frames (too few for the smallest baseline) arrived in the first second.
    for _ in $(seq $((scan_wait * 5))); do
      ctl status >s && [[ "$(json "d['frames'] >= 24" <s)" == True ]] && break
      sleep 0.2
    done
    json "d['state'], d['frames'] >= 24" <s | grep -q "('scanning', True)"
    ctl stop
    ctl wait-state idle --timeout "$scan_wait"
    ctl status | tee s
    json "d['last_scan']['status'], d['last_scan']['part_id']" <s | grep -q "('ok', 12)"
    ctl health | tee h
    json "[s['name'] for s in d['stages']][:2]" <h | grep -q "acquisition"
    # SIGTERM during a scan: the scan is closed as aborted, its files complete, exit code 0.
    ctl start --part 14
    sleep 1
    kill -TERM "${pids[0]}"
    rc=0; wait "${pids[0]}" || rc=$?
    pids=()
    echo "icid exit code $rc"; test "$rc" -eq 0
    last=$(ls -t results | head -1)
    json "d['status'], d['part_id']" <"results/$last/scan.json" | grep -q "('aborted', 14)"
    grep -q "status: failed" "results/$last/result.yaml"
    test ! -e icid.sock
    ;;
  notify)
    # systemd's side of Type=notify: READY, WATCHDOG at half WatchdogSec, STOPPING on SIGTERM.
    /usr/bin/python3 - "$bin/icid" "${small[@]}" <<'PY'
import os, signal, socket, subprocess, sys, time
path = os.path.abspath("notify.sock")
s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.bind(path)
s.settimeout(0.2)
env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="400000")
p = subprocess.Popen(sys.argv[1:], env=env)
msgs, t0, stop_sent = [], time.time(), None
while time.time() - t0 < 30:
    try:
        m = s.recv(4096).decode()
        msgs.append((time.time(), m))
    except socket.timeout:
        pass
    ready = any("READY=1" in m for _, m in msgs)
    dogs = [t for t, m in msgs if "WATCHDOG=1" in m]
    if ready and len(dogs) >= 5 and stop_sent is None:
        p.send_signal(signal.SIGTERM)
        stop_sent = time.time()
    if stop_sent and p.poll() is not None:
        break
rc = p.wait(timeout=20)
for t, m in msgs: print(f"{t - t0:7.3f} {m!r}")
assert any("READY=1" in m for _, m in msgs), "no READY=1"
dogs = [t for t, m in msgs if "WATCHDOG=1" in m]
gaps = [b - a for a, b in zip(dogs, dogs[1:])]
print("watchdog gaps", [round(g, 3) for g in gaps])
assert len(dogs) >= 5 and max(gaps) < 0.4, "watchdog not pinged within WATCHDOG_USEC"
assert any("STOPPING=1" in m for _, m in msgs), "no STOPPING=1"
assert rc == 0, f"exit code {rc}"
PY
    ;;
  modbus)
    # mbpoll as the PLC against a running icid: part id and start, state, stop, counters; commands in the
    # wrong state and illegal values answered with the right exception, and nothing half-executed.
    port=15502
    mb() { mbpoll -m tcp -p "$port" -0 -1 "$@"; }
    reg() { mb -t 3 -r "$1" -c 1 127.0.0.1 | sed -n 's/^\[[0-9]*\]:[[:space:]]*\([0-9-]*\).*/\1/p' | head -1; }
    # 160 frames at 20 frames/s: the scan runs for 8 s, longer than the checks below take.
    "$bin/icid" "${small[@]}" --set 'camera.sim.overrides=["transport.frames=160"]' --set camera.sim.frame_rate_hz=20 \
      --set modbus.port=$port >log 2>&1 &
    pids+=($!)
    for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
    test "$(reg 15)" = 1                                  # camera connected
    mb -t 4 -r 1 127.0.0.1 0 4321                         # part id
    mb -t 4 -r 0 127.0.0.1 1                              # start
    test "$(reg 0)" = 1                                   # scanning
    if mb -t 4 -r 0 127.0.0.1 1 >err 2>&1; then echo "start while scanning accepted"; exit 1; fi
    cat err; grep -qi "failure" err                       # exception 04
    test "$(reg 20)" = 3                                  # why: wrong state
    if mb -t 4 -r 0 127.0.0.1 9 >err 2>&1; then echo "command 9 accepted"; exit 1; fi
    cat err; grep -qi "illegal data value" err            # exception 03
    if mb -t 3 -r 30 -c 2 127.0.0.1 >err 2>&1; then echo "register 30 read"; exit 1; fi
    cat err; grep -qi "illegal data address" err          # exception 02
    # While the scan runs: a second PLC polls the 14 DESIGN registers at 10 Hz; one client sends garbage,
    # another connects and never speaks (half-open). The poller gets every answer within its 1 s time-out.
    timeout 4 stdbuf -oL -eL mbpoll -m tcp -p "$port" -0 -t 3 -r 0 -c 14 -l 100 127.0.0.1 >poll.log 2>&1 &
    poller=$!
    exec 5<>/dev/tcp/127.0.0.1/$port                    # half-open: connected, silent
    exec 6<>/dev/tcp/127.0.0.1/$port
    head -c 300 /dev/urandom >&6 || true                 # garbage
    wait "$poller" || true
    exec 5>&- 6>&-
    polls=$(grep -c '^\[0\]:' poll.log || true)
    echo "10 Hz poller: $polls answers in 4 s; errors: $(grep -ci 'fail\|error\|timed out' poll.log || true)"
    test "$polls" -ge 10                                   # mbpoll manages ~6 polls/s at -l 100 here
    if grep -qi 'fail\|error\|timed out' poll.log; then cat poll.log; echo "the poller was disturbed"; exit 1; fi
    mb -t 4 -r 0 127.0.0.1 2                              # stop
    for _ in $(seq 300); do [ "$(reg 0)" = 0 ] && break; sleep 0.2; done
    mb -t 3 -r 0 -c 14 127.0.0.1 | tee regs
    test "$(reg 0)" = 0
    test "$(reg 5)" = 4321                                # part id of the last scan
    frames=$(reg 7); echo "frames $frames"; test "$frames" -gt 0
    test "$(reg 3)" = 0                                   # no fault
    test "$(reg 2)" = 2                                   # two accepted commands (start, stop)
    ctl status | tee s; json "d['last_scan']['part_id'], d['last_scan']['status']" <s | grep -q "(4321, 'ok')"
    kill -TERM "${pids[0]}"; wait "${pids[0]}"
    ;;
  recipes)
    # Two recipes: the sim pyramid (0.4 mm high; robust maximum ~0.3 mm in this short scan) passes "good"
    # and fails "low" (no higher than 0.2 mm). mbpoll starts each scan with one FC 16 write of holding 0..3 (command, part, recipe) and
    # reads the verdict (input 14) and recipe (23); a recipe that is not configured is refused (03).
    port=15503
    mb() { mbpoll -m tcp -p "$port" -0 -1 "$@"; }
    reg() { mb -t 3 -r "$1" -c 1 127.0.0.1 | sed -n 's/^\[[0-9]*\]:[[:space:]]*\([0-9-]*\).*/\1/p' | head -1; }
    scans() { reg 22; }
    finish() { # waits for the scan count to pass $1 and the state to be idle
      for _ in $(seq 300); do [ "$(scans)" -gt "$1" ] && [ "$(reg 0)" = 0 ] && break; sleep 0.2; done
      test "$(reg 0)" = 0
    }
    recipes='[{name: good, height_range_mm: [-0.5, 1.0], height_min_mm: -0.3, height_max_mm: 0.6, coverage_min: 0.2, mean_confidence_min: 0.1}, {name: low, height_max_mm: 0.2}]'
    "$bin/icid" "${small[@]}" --set modbus.port=$port --set "recipes=$recipes" >log 2>&1 &
    pids+=($!)
    for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
    test "$(reg 14)" = 0                                  # no scan yet: no verdict
    mb -t 4 -r 0 127.0.0.1 1 0 101 0                      # start part 101, recipe 0 (good)
    finish 0
    test "$(reg 5)" = 101; test "$(reg 23)" = 0
    test "$(reg 14)" = 1                                  # pass
    ctl status | tee s
    id=$(json "d['last_scan']['scan_id']" <s)
    json "d['recipe'], d['verdict']['result'], d['summary']['search_height_range_mm']" <"results/$id/scan.json" | tee v
    grep -q "({'index': 0, 'name': 'good'}, 'pass', \[-0.5, 1\])" v # the recipe's height range was searched (a list)
    grep -q '"verdict": "pass"' "results/$id/result.yaml"
    mb -t 4 -r 0 127.0.0.1 1 0 102 1                      # start part 102, recipe 1 (low)
    # One read is one snapshot: while the scan runs, input 14 is 0, not the previous part's pass.
    mb -t 3 -r 0 -c 24 127.0.0.1 | sed -n 's/^\[\([0-9]*\)\]:[[:space:]]*\([0-9-]*\).*/\1 \2/p' >snap
    cat snap
    if [ "$(awk '$1 == 0 {print $2}' snap)" != 0 ]; then
      test "$(awk '$1 == 14 {print $2}' snap)" = 0; test "$(awk '$1 == 5 {print $2}' snap)" = 102
    fi
    finish 1
    test "$(reg 5)" = 102; test "$(reg 23)" = 1
    test "$(reg 14)" = 2                                  # fail
    ctl status | tee s
    json "d['last_scan']['verdict']['result'], d['last_scan']['recipe']['name']" <s | grep -q "('fail', 'low')"
    id=$(json "d['last_scan']['scan_id']" <s)
    /usr/bin/python3 - "results/$id/scan.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
v = d["verdict"]
print(json.dumps(v))
assert d["status"] == "ok" and d["recipe"] == {"index": 1, "name": "low"}, d["recipe"]
assert v["result"] == "fail" and any("height_max_mm" in r for r in v["reasons"]), v
(c,) = [c for c in v["checks"] if c["name"] == "height_max_mm"]
assert not c["ok"] and c["limit"] == 0.2 and c["value"] > 0.2, c
PY
    grep -q "recipe 1 'low': verdict fail (height_max_mm" log
    # Recipe 2 is not configured: exception 03, counted, and nothing changes (no scan, holding 1-3 kept).
    if mb -t 4 -r 0 127.0.0.1 1 0 103 2 >err 2>&1; then echo "recipe 2 accepted"; exit 1; fi
    cat err; grep -qi "illegal data value" err
    test "$(reg 20)" = 2                                  # unknown recipe
    test "$(reg 19)" = 1                                  # one refused write
    if mb -t 4 -r 3 127.0.0.1 2 >err 2>&1; then echo "holding 3 = 2 accepted"; exit 1; fi
    grep -qi "illegal data value" err
    test "$(reg 19)" = 2
    test "$(reg 0)" = 0; test "$(reg 5)" = 102; test "$(reg 23)" = 1; test "$(reg 14)" = 2
    mb -t 4 -r 1 -c 3 127.0.0.1 | tee h; grep -q "^\[2\]:[[:space:]]*102" h; grep -q "^\[3\]:[[:space:]]*1" h
    # The control socket selects recipes too (the daemon's reason: its recipes, not the handler's default).
    if ctl start --part 104 --recipe 2 2>err; then echo "ici-ctl recipe 2 accepted"; exit 1; fi
    cat err; grep -q "start: no recipe 2 (the config has recipes 0..1)" err
    kill -TERM "${pids[0]}"; wait "${pids[0]}"
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
