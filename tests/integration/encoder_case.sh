#!/usr/bin/env bash
# icid with transport.source encoder against a pymodbus stage controller (tests/support/stage_server.py,
# Debian's /usr/bin/python3): the simulated camera rides the same stage (camera.sim.stage encoder), so
# the object moves with the stage's real motion and icid places every frame by its own encoder client.
# Runs inside the test command's private network namespace.
# usage: encoder_case.sh BIN_DIR SOURCE_DIR WORK_DIR CASE
#   constant  stage at a constant speed: recorded transport_mm against the stage's true motion; accuracy
#   varying   speed ±30 % (smooth): the same, and the result meets the jitter case's accuracy targets
#   lost      the stage server is stopped mid-scan: encoder fault on Modbus (state 3, fault 10) and status
set -euo pipefail
bin="$1" src="$2" work="$3" case="$4"
dir="$work/encoder-$case"
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"

stage_port=15620
cpm=100000 # counts per mm: 10 nm counts
# The scene (ei-pyramid, 160 frames 0.0507 mm apart) at 4 frames/s: the stage's nominal speed is one
# frame step per frame period.
fps=4
speed=0.2028
stage() { # PROFILE
  /usr/bin/python3 "$src/tests/support/stage_server.py" --port $stage_port --counts-per-mm $cpm \
    --start-mm 1234.5 --profile "$1" --trace "$dir/trace.txt" >stage.log 2>&1 &
  pids+=($!)
  stage_pid=$!
  for _ in $(seq 100); do
    mbpoll -m tcp -p $stage_port -0 -1 -t 4 -r 0 -c 2 127.0.0.1 >/dev/null 2>&1 && return 0
    sleep 0.1
  done
  echo "stage server did not come up"; cat stage.log; exit 1
}
# Both encoder clients: the daemon's (1 kHz default is too much for a Python server on a loaded
# machine; 500 Hz is the floor) and the simulated camera's.
enc=(--set transport.source=encoder --set transport.encoder.port=$stage_port --set transport.encoder.counts_per_mm=$cpm
     --set transport.encoder.poll_hz=500 --set transport.encoder.stale_ms=1000
     --set transport.encoder.max_round_trip_us=20000
     --set camera.sim.stage=encoder --set camera.sim.frame_rate_hz=$fps
     --set camera.sim.stage_encoder.port=$stage_port --set camera.sim.stage_encoder.counts_per_mm=$cpm
     --set output.dir="$dir/results" --set record.dir="$dir/rec" --set control.socket="$dir/icid.sock")

# Recorded frames against the stage's true motion: transport_mm − first = truth(t) − truth(t_first)
# at each frame's exposure time stamp (the sim camera's clock is the host's CLOCK_MONOTONIC).
check_transport() { # MAX_ERROR_UM
  /usr/bin/python3 - "$1" rec/*/frames.csv trace.txt <<'PY'
import csv, sys
import numpy as np
limit = float(sys.argv[1])
rows = list(csv.DictReader(open(sys.argv[2])))
ts = np.array([int(r["timestamp_ns"]) for r in rows], dtype=np.int64)
tr = np.array([float(r["transport_mm"]) for r in rows])
trace = np.loadtxt(sys.argv[3])
truth = np.interp(ts.astype(np.float64), trace[:, 0], trace[:, 1])
err_um = ((tr - tr[0]) - (truth - truth[0])) * 1000.0
steps = np.diff(tr)
print(f"{len(rows)} frames, steps {steps.min():.4f}..{steps.max():.4f} mm (mean {steps.mean():.4f}); "
      f"transport error vs the stage: mean {np.abs(err_um).mean():.3f} um, rms {np.sqrt((err_um**2).mean()):.3f} um, "
      f"max {np.abs(err_um).max():.3f} um (limit {limit} um)")
assert len(rows) >= 100, "too few frames recorded"
assert np.abs(err_um).max() <= limit, "transport does not follow the stage"
PY
}

accuracy() { # the result against the scene's truth and the SGBM baseline (the jitter case's targets)
  id=$(ls results)
  "$bin/ici-sim" ei-pyramid truth --quiet
  "$bin/ici-eval" truth "results/$id" --json eval.json
  /usr/bin/python3 "$src/tests/integration/check_eval.py" eval.json \
    "ours.rmse_mm <= sgbm.rmse_mm / 3" "ours.completeness_pct >= 95"
}

case "$case" in
  constant | varying)
    if [ "$case" = constant ]; then stage "const:$speed"; else stage "vary:$speed:0.3:0.05"; fi
    "$bin/icid" --once --part 5 "${enc[@]}" --set modbus.port=0 --set log.level=warn | tee out
    grep -q "scan .* ok:" out
    id=$(ls results)
    # The stage started at 1234.5 mm and moved on at ~0.2 mm/s until the first frame.
    json "d['status'], d['counters']['encoder_fallback_frames'], 1234.5 < d['counters']['encoder_origin_mm'] < 1240" \
      <"results/$id/scan.json" | tee s
    grep -q "('ok', 0, True)" s
    check_transport 10
    accuracy
    ;;
  lost)
    port=15621
    mb() { mbpoll -m tcp -p "$port" -0 -1 "$@"; }
    reg() { mb -t 3 -r "$1" -c 1 127.0.0.1 | sed -n 's/^\[[0-9]*\]:[[:space:]]*\([0-9-]*\).*/\1/p' | head -1; }
    stage "const:$speed"
    "$bin/icid" "${enc[@]}" --set modbus.port=$port --set transport.encoder.stale_ms=200 >log 2>&1 &
    pids+=($!)
    for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
    ctl health | json "d['encoder']['connected'], d['encoder']['stale']" | grep -q "(True, False)"
    mb -t 4 -r 0 127.0.0.1 1                              # start
    for _ in $(seq 100); do [ "$(ctl status | json "d['frames']")" -ge 4 ] && break; sleep 0.2; done
    kill -TERM "$stage_pid"                               # the stage controller goes away mid-scan
    for _ in $(seq 150); do [ "$(reg 0)" = 3 ] && break; sleep 0.2; done
    mb -t 3 -r 0 -c 4 127.0.0.1 | tee regs
    test "$(reg 0)" = 3                                   # fault
    test "$(reg 3)" = 10                                  # encoder lost
    ctl status | tee s
    json "d['fault']['name'], d['last_scan']['status']" <s | grep -q "('encoder_lost', 'failed')"
    json "d['fault']['message']" <s | grep -q "encoder lost"
    ctl health | json "d['encoder']['stale']" | grep -q True
    # A new scan is refused while the encoder is gone, with the reason.
    mb -t 4 -r 0 127.0.0.1 4                              # reset
    if mb -t 4 -r 0 127.0.0.1 1 >err 2>&1; then echo "start without an encoder accepted"; exit 1; fi
    test "$(reg 20)" = 4                                  # unavailable
    kill -TERM "${pids[-1]}"; wait "${pids[-1]}"
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
