#!/usr/bin/env bash
# The main job on the embedded default (config/icid.yaml): the daemon on its simulated camera runs one
# scan end to end (frames rendered on the fly → matching → integration → TGV tiles → result + scan.json)
# and summarises it, while ici-sub, a separate process, receives the tiles over DDS (loopback only) and
# writes the same result directory; then ici-eval scores that result against the scene's ground truth
# beside the two-view SGBM baseline.
# Usage: scripts/demo.sh [WORKDIR]      (default: ./out/demo)
set -euo pipefail
cd "$(dirname "$0")/.."
# DDS stays on loopback by configuration (config/cyclonedds-loopback.xml); where permitted, the demo also
# runs in a private network namespace with only lo up, as the tests do.
if [ -z "${ICID_DEMO_NETNS:-}" ] && unshare --net true 2>/dev/null; then
  exec env ICID_DEMO_NETNS=1 unshare --net -- bash -c 'ip link set lo up && exec "$0" "$@"' "$PWD/scripts/demo.sh" "$@"
fi
root="$PWD"
work="${1:-out/demo}"
rm -rf "$work"
mkdir -p "$work"
cd "$work"
echo "== ici-sub: subscribing over DDS (loopback), writing to subscriber/"
"$root/build/bin/ici-sub" --out subscriber --count 1 --timeout 900 >sub.log 2>&1 &
sub=$!
trap 'kill "$sub" 2>/dev/null || true' EXIT
for _ in $(seq 100); do grep -q "^ici-sub: domain" sub.log 2>/dev/null && break; sleep 0.1; done
echo "== icid --once (embedded config: sim camera, scene ei-pyramid, DDS on loopback)"
"$root/build/bin/icid" --once --part 1 --set log.level=warn
id="$(ls results)"
rc=0; wait "$sub" || rc=$?
trap - EXIT
sed 's/^/   /' sub.log
[ "$rc" -eq 0 ] || { echo "ici-sub did not receive the whole scan (exit $rc)"; exit 1; }
/usr/bin/python3 "$root/tests/integration/compare_results.py" "results/$id" "subscriber/$id" |
  sed 's/^identical:/ici-sub wrote the same result as the daemon:/'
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
echo "preview: $work/results/$id/preview.png (height in mm, confidence, texture); a point cloud: build/bin/ici-export $work/results/$id OUT.ply"
echo "live view: run build/bin/ici-web beside icid and open http://127.0.0.1:8080/ (docs/web.md)"
echo "== accuracy against the ground truth (ici-sim renders the same scene with its truth)"
"$root/build/bin/ici-sim" ei-pyramid truth --quiet
"$root/build/bin/ici-eval" truth "results/$id"
