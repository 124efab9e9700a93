#!/usr/bin/env bash
# icid with transport.source encoder against a pymodbus stage controller (tests/support/stage_server.py,
# Debian's /usr/bin/python3): the simulated camera rides the same stage (camera.sim.stage encoder), so
# the object moves with the stage's real motion and icid places every frame by its own encoder client.
# Runs inside the test command's private network namespace.
# usage: encoder_case.sh BIN_DIR SOURCE_DIR WORK_DIR CASE
#   constant  stage at a constant speed: recorded transport_mm against the stage's true motion; accuracy
#   varying   speed ±30 % (smooth): the same, and the result meets the jitter case's accuracy targets
#   wrong-scale / reversed  the daemon's counts_per_mm a third of the stage's, or its sign reversed: the scan fails
# (The stage stopped, frozen or running backwards mid-scan: faults_case.sh encoder-*.)
set -euo pipefail
bin="$1" src="$2" work="$3" case="$4"
dir="$work/encoder-$case"
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"

stage_port=15620
cpm=100000 # counts per mm: 10 nm counts
# The scene (ei-pyramid, 160 frames 0.0507 mm apart) at 2 frames/s: the stage's nominal speed is one
# frame step per frame period. (At 4 frames/s the daemon's pipeline, sharing the 2 cores with ctest's
# other jobs, sustained about 2.4 frames/s of this scene and the camera lost 40 % of its exposures.)
fps=2
speed=0.1014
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
     --set scan.max_dropped_fraction=1 # the sim skips exposures it cannot render in time on a loaded machine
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
  wrong-scale | reversed)
    # The daemon told a wrong encoder.counts_per_mm (a third: the transport reads 3× the motion) or the
    # wrong sign, while the camera rides the real stage: the transport check (docs/reconstruction.md)
    # refuses the scan with both numbers, on every channel, instead of an "ok" scan without heights.
    stage "const:$speed"
    bad=(--set transport.encoder.counts_per_mm=$((cpm / 3)))
    [ "$case" = reversed ] && bad=(--set transport.encoder.sign=-1)
    "$bin/icid" --once --part 5 "${enc[@]}" "${bad[@]}" --set modbus.port=0 --set log.level=warn 2>&1 | tee out || true
    id=$(ls results)
    json "d['status'], d['fault']['name'], d['fault']['message']" <"results/$id/scan.json" | tee s
    grep -q "'failed'" s
    if [ "$case" = wrong-scale ]; then
      grep -q "the transport disagrees with the images" s
      grep -q "the transport disagrees with the images" out
      grep -q "failure: .*the transport disagrees" "results/$id/result.yaml"
    fi
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
