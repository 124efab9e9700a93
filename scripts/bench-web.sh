#!/usr/bin/env bash
# ici-web's numbers (docs/web.md, Numbers), outside ctest, inside a private network namespace:
#  1. the page's weight and its update latency, a tile's publication by the daemon to its pixels on the
#     page (p50, p99): the browser test itself (tests/integration/web_case.sh browser, headless Chromium);
#  2. the daemon's frames/s at full rate (sim camera, frame_rate_hz 0: as fast as the pipeline takes
#     them) without and with ici-web serving one headless browser on its live page, alternating on one
#     daemon in one run, and ici-web's CPU share (CPU time over the scan's wall time, % of one core)
#     while the scans with it run.
# usage: scripts/bench-web.sh [FRAMES] [ROUNDS]     (default 96 frames a scan, 2 rounds)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${ICID_BENCH_NETNS:-}" ]; then
  exec env ICID_BENCH_NETNS=1 unshare --net -- bash -c 'ip link set lo up && exec "$0" "$@"' "$PWD/scripts/bench-web.sh" "$@"
fi
root="$PWD"
frames="${1:-96}" rounds="${2:-2}"
bin="$root/build/bin"
work="$root/out/bench-web"
rm -rf "$work" && mkdir -p "$work" && cd "$work"
pids=()
trap 'for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done' EXIT
domain=27 port=18720
ctl() { "$bin/ici-ctl" --socket "$work/icid.sock" "$@"; }
cpu_s() { awk '{ print ($14 + $15) / '"$(getconf CLK_TCK)"' }' "/proc/$1/stat"; } # utime + stime

echo "== 1. page weight and update latency (the browser test)"
"$root/tests/integration/web_case.sh" "$bin" "$root" "$work/browser" browser 28 18740 >browser.out 2>&1 ||
  { cat browser.out; exit 1; }
grep -E "^(page:|WEB |preview)" browser.out

echo "== 2. daemon at full rate, $frames frames a scan: without and with ici-web (+ one browser), $rounds rounds"
"$bin/icid" --set log.level=warn --set "camera.sim.overrides=[\"transport.frames=$frames\"]" \
  --set output.dir="$work/results" --set control.socket="$work/icid.sock" --set modbus.enabled=false \
  --set dds.domain=$domain --set dds.source=line1 >icid.log 2>&1 &
pids+=($!)
for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
scan() { # scan LABEL [WEB_PID]: one scan, then its line
  local before=0 after=0
  [ -n "${2:-}" ] && before=$(cpu_s "$2")
  ctl start --part 1 >/dev/null && ctl wait-state idle --timeout 600 >/dev/null
  [ -n "${2:-}" ] && after=$(cpu_s "$2")
  local id
  id=$(ctl status | python3 -c "import json,sys; print(json.load(sys.stdin)['last_scan']['scan_id'])")
  python3 - "$1" "results/$id/scan.json" "$before" "$after" <<'PY' | tee -a scans.txt
import json, sys
label, path, before, after = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
d = json.load(open(path))
c = d["counters"]
share = f", ici-web CPU {after - before:.2f} s = {100 * (after - before) / d['duration_s']:.1f} % of one core" if after else ""
print(f"{label}: {c['frames_acquired']} frames ({c['frames_dropped']} dropped), {c['tiles']} tiles, acquisition "
      f"{d['acquisition_s']:.2f} s = {c['frames_acquired'] / d['acquisition_s']:.2f} frames/s, scan {d['duration_s']:.2f} s{share}")
PY
}
for r in $(seq "$rounds"); do
  scan "round $r without ici-web"
  "$bin/ici-web" --set port=$port --set dds.domain=$domain --set data_dir="$work/web" >>web.log 2>&1 &
  web=$!
  pids+=($web)
  for _ in $(seq 100); do curl -sf "http://127.0.0.1:$port/api/status" >/dev/null && break; sleep 0.1; done
  chromium --headless --no-sandbox --disable-gpu --user-data-dir="$work/chromium-$r" --remote-debugging-port=$((port + 1)) \
    "http://127.0.0.1:$port/" >>chromium.log 2>&1 &
  chrome=$!
  pids+=($chrome)
  for _ in $(seq 200); do
    [ "$(curl -sf "http://127.0.0.1:$port/api/status" | python3 -c "import json,sys; print(json.load(sys.stdin)['streams'])")" = 1 ] && break
    sleep 0.1
  done
  for _ in $(seq 100); do
    [ "$(ctl health | python3 -c "import json,sys; print(json.load(sys.stdin)['dds']['tile_readers'])")" -ge 1 ] && break
    sleep 0.1
  done
  scan "round $r with ici-web   " "$web"
  kill "$chrome" "$web" 2>/dev/null || true
  wait "$chrome" "$web" 2>/dev/null || true
done
python3 - scans.txt <<'PY'
import re, sys
rows = open(sys.argv[1]).read().splitlines()
def rates(tag):
    return [float(re.search(r"= ([0-9.]+) frames/s", r).group(1)) for r in rows if tag in r]
def shares(tag):
    return [float(re.search(r"= ([0-9.]+) % of one core", r).group(1)) for r in rows if tag in r]
wo, w, s = rates("without"), rates("with ici-web"), shares("with ici-web")
print(f"summary: frames/s without ici-web {sum(wo) / len(wo):.2f}, with {sum(w) / len(w):.2f} "
      f"(with/without {sum(w) / len(w) / (sum(wo) / len(wo)):.3f}); ici-web CPU share {min(s):.1f}-{max(s):.1f} % of one core")
PY
