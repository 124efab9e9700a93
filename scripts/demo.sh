#!/usr/bin/env bash
# The main job on the embedded default (config/icid.yaml): the daemon on its simulated camera runs one
# scan end to end (frames rendered on the fly → matching → integration → TGV tiles → result + scan.json)
# and summarises it; then ici-eval scores that result against the scene's ground truth beside the
# two-view SGBM baseline.
# Usage: scripts/demo.sh [WORKDIR]      (default: ./out/demo)
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
work="${1:-out/demo}"
rm -rf "$work"
mkdir -p "$work"
cd "$work"
echo "== icid --once (embedded config: sim camera, scene ei-pyramid)"
"$root/build/bin/icid" --once --part 1 --set log.level=warn
id="$(ls results)"
/usr/bin/python3 - "results/$id/scan.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
c, s, g = d["counters"], d["summary"], d["grid"]
print(f"scan {d['scan_id']} part {d['part_id']}: {d['status']}, {c['frames_acquired']} frames "
      f"({c['frames_dropped']} dropped), {c['tiles']} tiles, {d['duration_s']:.1f} s "
      f"({c['frames_acquired'] / d['duration_s']:.1f} frames/s)")
print(f"grid {g['width']}x{g['height']} @ {g['pitch_mm']} mm; coverage {100 * s['coverage']:.1f}%, "
      f"mean confidence {s['mean_confidence']:.3f}, height {s['height_min_mm']:.4f} .. {s['height_max_mm']:.4f} mm; "
      f"tile latency p50 {d['tile_latency']['p50_ms']:.0f} ms")
PY
echo "== accuracy against the ground truth (ici-sim renders the same scene with its truth)"
"$root/build/bin/ici-sim" ei-pyramid truth --quiet
"$root/build/bin/ici-eval" truth "results/$id"
