#!/usr/bin/env bash
# ici-web's numbers (docs/web.md, Numbers), outside ctest, inside a private network namespace:
#  1. the page's weight and its update latency, a tile's publication by the daemon to its pixels on the
#     page (p50, p99): the browser test itself (tests/integration/web_case.sh browser, headless Chromium);
#  2. the daemon's frames/s at full rate (sim camera, frame_rate_hz 0: as fast as the pipeline takes
#     them) without ici-web, with ici-web alone (subscribed, assembling, no browser) and with ici-web
#     serving one headless browser on its live page, alternating on one daemon in one run; ici-web's
#     CPU share (CPU time over the scan's wall time, % of one core) and the browser's while they run.
# usage: scripts/bench-web.sh [FRAMES] [ROUNDS]     (default 96 frames a scan, 3 rounds)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${ICID_BENCH_NETNS:-}" ]; then
  exec env ICID_BENCH_NETNS=1 unshare --net -- bash -c 'ip link set lo up && exec "$0" "$@"' "$PWD/scripts/bench-web.sh" "$@"
fi
root="$PWD"
frames="${1:-96}" rounds="${2:-3}"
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
icid=$!
pids+=($icid)
for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
# CPU seconds of every process whose command line holds $1 (Chromium is a tree of processes).
tree_cpu_s() {
  python3 - "$1" <<'PY'
import os, sys
tick, total = os.sysconf("SC_CLK_TCK"), 0
for pid in filter(str.isdigit, os.listdir("/proc")):
    try:
        if sys.argv[1].encode() in open(f"/proc/{pid}/cmdline", "rb").read():
            f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
            total += int(f[11]) + int(f[12])
    except OSError:
        pass
print(total / tick)
PY
}
scan() { # scan LABEL [WEB_PID [BROWSER_TAG]]: one scan, then its line
  local before=0 after=0 cbefore=0 cafter=0 dbefore dafter
  dbefore=$(cpu_s "$icid")
  [ -n "${2:-}" ] && before=$(cpu_s "$2")
  [ -n "${3:-}" ] && cbefore=$(tree_cpu_s "$3")
  ctl start --part 1 >/dev/null && ctl wait-state idle --timeout 600 >/dev/null
  [ -n "${2:-}" ] && after=$(cpu_s "$2")
  [ -n "${3:-}" ] && cafter=$(tree_cpu_s "$3")
  dafter=$(cpu_s "$icid")
  local id
  id=$(ctl status | python3 -c "import json,sys; print(json.load(sys.stdin)['last_scan']['scan_id'])")
  python3 - "$1" "results/$id/scan.json" "$before" "$after" "$cbefore" "$cafter" "$dbefore" "$dafter" <<'PY' | tee -a scans.txt
import json, sys
label, path = sys.argv[1], sys.argv[2]
before, after, cbefore, cafter, dbefore, dafter = map(float, sys.argv[3:9])
d = json.load(open(path))
c = d["counters"]
share = f", ici-web CPU {after - before:.2f} s = {100 * (after - before) / d['duration_s']:.1f} % of one core" if after else ""
if cafter:
    share += f", browser CPU {cafter - cbefore:.2f} s = {100 * (cafter - cbefore) / d['duration_s']:.1f} %"
print(f"{label}: {c['frames_acquired']} frames ({c['frames_dropped']} dropped), {c['tiles']} tiles, acquisition "
      f"{d['acquisition_s']:.2f} s = {c['frames_acquired'] / d['acquisition_s']:.2f} frames/s, scan {d['duration_s']:.2f} s, "
      f"icid CPU {dafter - dbefore:.2f} s{share}")
PY
}
start_web() {
  "$bin/ici-web" --set port=$port --set dds.domain=$domain --set data_dir="$work/web" >>web.log 2>&1 &
  web=$!
  pids+=($web)
  for _ in $(seq 100); do curl -sf "http://127.0.0.1:$port/api/status" >/dev/null && break; sleep 0.1; done
  for _ in $(seq 100); do
    [ "$(ctl health | python3 -c "import json,sys; print(json.load(sys.stdin)['dds']['tile_readers'])")" -ge 1 ] && break
    sleep 0.1
  done
}
stop_web() { kill "$web" 2>/dev/null || true; wait "$web" 2>/dev/null || true; sleep 1; }
for r in $(seq "$rounds"); do
  scan "round $r without ici-web      "
  start_web
  scan "round $r with ici-web alone   " "$web"
  tag="$work/chromium-$r"
  chromium --headless --no-sandbox --disable-gpu --user-data-dir="$tag" --remote-debugging-port=$((port + 1)) \
    "http://127.0.0.1:$port/" >>chromium.log 2>&1 &
  chrome=$!
  pids+=($chrome)
  for _ in $(seq 200); do
    [ "$(curl -sf "http://127.0.0.1:$port/api/status" | python3 -c "import json,sys; print(json.load(sys.stdin)['streams'])")" = 1 ] && break
    sleep 0.1
  done
  scan "round $r with ici-web + browser" "$web" "$tag"
  kill "$chrome" 2>/dev/null || true
  wait "$chrome" 2>/dev/null || true
  stop_web
done
python3 - scans.txt <<'PY'
import re, sys
rows = open(sys.argv[1]).read().splitlines()
def rates(tag):
    return [float(re.search(r"= ([0-9.]+) frames/s", r).group(1)) for r in rows if tag in r]
def shares(tag):
    return [float(re.search(r"= ([0-9.]+) % of one core", r).group(1)) for r in rows if tag in r]
mean = lambda xs: sum(xs) / len(xs)
def cpu(tag):
    return [float(re.search(r"icid CPU ([0-9.]+) s", r).group(1)) for r in rows if tag in r]
wo, alone, browser = rates("without"), rates("alone"), rates("+ browser")
s = shares("with ici-web")
print(f"summary: frames/s without ici-web {mean(wo):.2f}, with ici-web alone {mean(alone):.2f} "
      f"({mean(alone) / mean(wo):.3f}), with ici-web + browser {mean(browser):.2f} ({mean(browser) / mean(wo):.3f}); "
      f"ici-web CPU share {min(s):.1f}-{max(s):.1f} % of one core")
print(f"summary: icid CPU per scan without ici-web {mean(cpu('without')):.2f} s, with ici-web alone "
      f"{mean(cpu('alone')):.2f} s, with ici-web + browser {mean(cpu('+ browser')):.2f} s")
print("(frames/s swing with whatever else runs on the machine: compare within a round, and the daemon's CPU time)")
PY
