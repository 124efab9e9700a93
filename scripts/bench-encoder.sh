#!/usr/bin/env bash
# Encoder-to-frame position error: icid (transport.source encoder) against the pymodbus stage
# controller (tests/support/stage_server.py) moving at constant speeds, the sim camera riding the same
# stage. Each recorded frame's transport_mm is compared with the stage's true motion (the server's own
# 2 kHz trace of its profile) at the frame's exposure time stamp. Runs itself in a private network
# namespace (loopback only).
# usage: scripts/bench-encoder.sh [SPEED_MM_S...]      (default: 10 100)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${ICI_IN_NETNS:-}" ]; then
  exec unshare --net -- env ICI_IN_NETNS=1 bash -c 'ip link set lo up && exec "$0" "$@"' "$0" "$@"
fi
root="$PWD"
speeds=("$@")
[ ${#speeds[@]} -gt 0 ] || speeds=(10 100)
fps=20 frames=40 cpm=1000 port=15720
work="$(mktemp -d /tmp/ici-bench-encoder.XXXXXX)"
trap 'rm -rf "$work"' EXIT
echo "inputs: scene ei-flat 320x240, camera ${fps} frames/s, stage counts_per_mm ${cpm}, daemon encoder poll 1000 Hz" \
     "(stale 200 ms), sim camera's stage client 100 Hz; load $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores"
printf '| speed mm/s | frames | frame step mm | mean error µm | rms µm | max µm |\n| ---: | ---: | ---: | ---: | ---: | ---: |\n'
for v in "${speeds[@]}"; do
  d="$work/v$v"; mkdir -p "$d"; cd "$d"
  /usr/bin/python3 "$root/tests/support/stage_server.py" --port $port --counts-per-mm $cpm --profile "const:$v" \
    --trace trace.txt >stage.log 2>&1 &
  sp=$!
  for _ in $(seq 100); do mbpoll -m tcp -p $port -0 -1 -t 4 -r 0 -c 2 127.0.0.1 >/dev/null 2>&1 && break; sleep 0.1; done
  step=$(/usr/bin/python3 -c "print($v / $fps)")
  "$root/build/bin/icid" --once --set log.level=warn --set modbus.port=0 --set output.dir=results --set record.dir=rec \
    --set control.socket="$d/icid.sock" --set camera.sim.scene=ei-flat \
    --set "camera.sim.overrides=[\"transport.frames=$frames\", \"transport.fps=$fps\", \"transport.speed_mm_s=$v\"]" \
    --set camera.sim.stage=encoder --set camera.sim.frame_rate_hz=$fps --set camera.sim.stage_encoder.port=$port \
    --set camera.sim.stage_encoder.counts_per_mm=$cpm \
    --set transport.source=encoder --set transport.encoder.port=$port --set transport.encoder.counts_per_mm=$cpm \
    --set transport.encoder.stale_ms=200 --set transport.speed_mm_s=$v >icid.log 2>&1 || true
  kill -TERM $sp; wait $sp 2>/dev/null || true
  /usr/bin/python3 - "$v" "$step" rec/*/frames.csv trace.txt <<'PY'
import csv, sys
import numpy as np
v, step = sys.argv[1], float(sys.argv[2])
rows = list(csv.DictReader(open(sys.argv[3])))
ts = np.array([int(r["timestamp_ns"]) for r in rows], dtype=np.float64)
tr = np.array([float(r["transport_mm"]) for r in rows])
trace = np.loadtxt(sys.argv[4])
truth = np.interp(ts, trace[:, 0], trace[:, 1])
e = ((tr - tr[0]) - (truth - truth[0])) * 1000.0
print(f"| {v} | {len(rows)} | {step:.3f} | {np.abs(e).mean():.2f} | {np.sqrt((e**2).mean()):.2f} | {np.abs(e).max():.2f} |")
PY
  cd "$root"
done
