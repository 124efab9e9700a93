#!/usr/bin/env bash
# DDS numbers (docs/dds.md, Numbers), outside ctest, inside a private network namespace (loopback only):
#  1. tile latency publish → receipt (p50/p99) with the daemon at full rate (sim camera, frame_rate_hz 0,
#     256x256 tiles), received by ici-sub in another process;
#  2. sustained tiles/s and MB/s of daemon-sized tiles (256x256, 4 lights, normals) from bench_dds_publish
#     to one and to three ici-sub processes, and ddsperf pub/sub with the same sample size in the same run.
# usage: scripts/bench_dds.sh [SECONDS]        (default 10 per throughput run)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${ICID_BENCH_NETNS:-}" ]; then
  exec env ICID_BENCH_NETNS=1 unshare --net -- bash -c 'ip link set lo up && exec "$0" "$@"' "$PWD/scripts/bench_dds.sh" "$@"
fi
root="$PWD"
secs="${1:-10}"
bin="$PWD/build/bin"
work="$PWD/out/bench-dds"
rm -rf "$work" && mkdir -p "$work" && cd "$work"
export CYCLONEDDS_URI="file://$root/config/cyclonedds-loopback.xml" # ddsperf reads it; icid and ici-sub use the same file built in
pids=()
trap 'for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done' EXIT

echo "== 1. daemon at full rate: tile latency publish -> receipt (ici-sub, another process)"
"$bin/ici-sub" --domain 50 --no-write --count 1 --timeout 600 --stats >lat.out 2>&1 &
sp=$!; pids+=($sp)
sleep 1
"$bin/icid" --once --part 1 --set log.level=warn --set dds.domain=50 --set output.dir="$work/results" \
  --set control.socket="$work/icid.sock" --set modbus.enabled=false \
  --set 'camera.sim.overrides=["transport.frames=160"]' | tail -3
wait "$sp" || true
grep "ici-sub:" lat.out | tail -1
python3 - results/*/scan.json <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
c = d["counters"]
print(f"daemon: {c['frames_acquired']} frames, {c['tiles']} tiles in {d['duration_s']:.1f} s "
      f"({c['tiles'] / d['duration_s']:.2f} tiles/s), tile latency (final -> written) p50 {d['tile_latency']['p50_ms']:.0f} ms")
PY

size=$("$bin/bench_dds_publish" 51 0.1 --readers 0 | sed -n 's/.*sample \([0-9]*\) bytes.*/\1/p')
for n in 1 3; do
  echo "== 2. sustained, $n subscriber(s), ${secs} s, sample $size bytes"
  subs=()
  for i in $(seq "$n"); do
    "$bin/ici-sub" --domain 52 --no-write --stats --timeout $((secs + 6)) --depth 8 >"sub$n-$i.out" 2>&1 &
    subs+=($!); pids+=($!)
  done
  "$bin/bench_dds_publish" 52 "$secs" --readers "$n"
  for p in "${subs[@]}"; do wait "$p" || true; done
  for i in $(seq "$n"); do grep "ici-sub:" "sub$n-$i.out" | tail -1; done
  echo "-- ddsperf, same sample size, $n subscriber(s)"
  dsubs=()
  for i in $(seq "$n"); do
    ddsperf -i 53 -D $((secs + 2)) -k 8 sub >"ddsperf$n-$i.out" 2>&1 &
    dsubs+=($!); pids+=($!)
  done
  sleep 1
  # Reliable keep-last 8, as icid/v1/Tile: the writer never waits, a subscriber takes what it can.
  ddsperf -i 53 -D "$secs" -k 8 -Qminmatch:"$n" -Qinitwait:5 pub size "$size" >"ddsperf-pub$n.out" 2>&1 || true
  for p in "${dsubs[@]}"; do wait "$p" || true; done
  for i in $(seq "$n"); do
    python3 - "ddsperf$n-$i.out" "$size" <<'PY'
import re, sys
# "rate X kS/s Y Mb/s": Y is the payload bit rate of the last interval.
rates = [float(m.group(1)) for m in re.finditer(r"rate [0-9.]+ kS/s ([0-9.]+) Mb/s", open(sys.argv[1]).read())]
rates = rates[1:-1] or rates  # drop the partial first and last seconds
size = int(sys.argv[2])
if rates:
    mb = sum(rates) / len(rates) / 8
    print(f"ddsperf sub: {mb * 1e6 / size:.1f} samples/s, {mb:.1f} MB/s (mean of {len(rates)} one-second reports)")
else:
    print("ddsperf sub: no data")
PY
  done
done
