#!/usr/bin/env bash
# Modbus benchmark: what a PLC polling at 100 Hz costs a running scan, and the round trip it sees.
# Starts icid (embedded config: sim camera) on a fixed Modbus port, results in a temp dir, and runs
# scans started over Modbus, alternating without a poller (A) and with bench_modbus reading 14 input
# registers at BENCH_MODBUS_HZ (B), ABAB..., after one warm-up scan that is not counted. Throughput of
# a scan = frames_acquired / duration_s from its scan.json. Then a back-to-back run (--hz 0) against
# the idle daemon: the server's own latency floor. Prints the inputs and a table, and rewrites its own
# section of docs/performance.md (between the bench-modbus markers; scripts/bench.sh keeps it).
# Runs inside its own network namespace with only loopback up (the network rule in README.md).
# About 5 minutes with the defaults (each scan of ei-pyramid takes ~35 s on 2 busy cores).
#
#   scripts/bench-modbus.sh
#   BENCH_MODBUS_SCANS=5 scripts/bench-modbus.sh     scans per arm (default 3, at least 3)
#   BENCH_MODBUS_HZ=100 scripts/bench-modbus.sh      poll rate of arm B (default 100)
#   BENCH_MODBUS_FLOOR_S=5 scripts/bench-modbus.sh   seconds of the back-to-back run (default 5)
#   BENCH_MODBUS_SCENE=ei-steps scripts/bench-modbus.sh   camera.sim.scene (default: the embedded config's)
#   BENCH_MODBUS_FRAMES=64 scripts/bench-modbus.sh    frames per scan (default: the scene's own, 160 for ei-pyramid)
#   BENCH_MODBUS_PORT=15020 scripts/bench-modbus.sh  Modbus port inside the namespace (default 15020)
#   BENCH_NO_BUILD=1 scripts/bench-modbus.sh         use build/bin as it is
#   BENCH_NO_DOC=1 scripts/bench-modbus.sh           print only; leave docs/performance.md alone
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -z "${ICI_BENCH_MODBUS_NETNS:-}" ]]; then
  exec unshare --net -- env ICI_BENCH_MODBUS_NETNS=1 bash -c 'ip link set lo up && exec "$0" "$@"' "$0" "$@"
fi

scans="${BENCH_MODBUS_SCANS:-3}"
hz="${BENCH_MODBUS_HZ:-100}"
floorS="${BENCH_MODBUS_FLOOR_S:-5}"
scene="${BENCH_MODBUS_SCENE:-}"
frames="${BENCH_MODBUS_FRAMES:-}"
port="${BENCH_MODBUS_PORT:-15020}"
registers=14
waitHz=5 # the scan driver's own state poll (both arms alike)
doc="docs/performance.md"
bin="build/bin"
((scans >= 3)) || { echo "bench-modbus.sh: BENCH_MODBUS_SCANS must be at least 3" >&2; exit 2; }

if [[ -z "${BENCH_NO_BUILD:-}" ]]; then
  [[ -f build/build.ninja ]] || cmake --preset release >/dev/null
  cmake --build --preset release -j"$(nproc)" --target icid bench_modbus ici-sim
fi
work="$(mktemp -d /tmp/ici-bench-modbus.XXXXXX)"
icidPid=""
pollPid=""
cleanup() {
  [[ -n "$pollPid" ]] && kill "$pollPid" 2>/dev/null && wait "$pollPid" 2>/dev/null
  [[ -n "$icidPid" ]] && kill "$icidPid" 2>/dev/null && wait "$icidPid" 2>/dev/null
  rm -rf "$work"
}
trap cleanup EXIT
# Private copies, so a rebuild of build/ during the run cannot hand the later steps another binary.
mkdir -p "$work/bin" "$work/scans"
for b in icid bench_modbus ici-sim; do
  [[ -x "$bin/$b" ]] || { echo "bench-modbus.sh: $bin/$b missing" >&2; exit 1; }
  cp "$bin/$b" "$work/bin/$b"
done
bin="$work/bin"
mb=("$bin/bench_modbus" --port "$port")

started="$(date -u '+%Y-%m-%d %H:%M UTC')"
cores="$(nproc)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
commit="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
[[ -n "$(git status --porcelain --untracked-files=no 2>/dev/null | head -1)" ]] && commit="$commit + uncommitted changes"
cmd="scripts/bench-modbus.sh (BENCH_MODBUS_SCANS=$scans BENCH_MODBUS_HZ=$hz BENCH_MODBUS_FLOOR_S=$floorS${scene:+ BENCH_MODBUS_SCENE=$scene}${frames:+ BENCH_MODBUS_FRAMES=$frames})"

daemon=("$bin/icid" --set modbus.port="$port" --set output.dir="$work/results" --set control.socket="$work/icid.sock"
        --set log.level=warn)
[[ -n "$scene" ]] && daemon+=(--set camera.sim.scene="$scene")
[[ -n "$frames" ]] && daemon+=(--set "camera.sim.overrides=[transport.frames=$frames]")
[[ -z "$scene" ]] && scene="$("$bin/icid" --print-default-config 2>/dev/null | sed -n 's/^ *scene: *\([^ #]*\).*/\1/p' | head -1)"
[[ -z "$scene" ]] && scene="ei-pyramid"
sceneLine="$("$bin/ici-sim" --list | awk -v s="$scene" '$1 == s { $1 = ""; sub(/^ +/, ""); print; exit }')"
echo "== icid ${daemon[*]:1}"
(cd "$work" && exec "${daemon[@]}") >"$work/icid.log" 2>&1 &
icidPid=$!

# One scan: start it over Modbus (holding 0 = 1) and poll input 0 at $waitHz until idle. The first start
# may come before the sim camera is up (refused with exception 04): retry that one for up to 30 s.
runScan() { # name; prints nothing, leaves $work/scans/<name>/{scan.json,wait.json,load}
  local name="$1" tries=0
  mkdir -p "$work/scans/$name"
  cut -d' ' -f1 /proc/loadavg >"$work/scans/$name/load"
  until "${mb[@]}" --hz "$waitHz" --command 1 --until-idle >"$work/scans/$name/wait.json" 2>>"$work/driver.log"; do
    local rc=$?
    ((rc == 3)) && { echo "bench-modbus.sh: scan $name ended in fault; icid log:" >&2; tail -20 "$work/icid.log" >&2; exit 1; }
    ((++tries < 150)) || { echo "bench-modbus.sh: icid does not accept a start; icid log:" >&2; tail -20 "$work/icid.log" >&2; exit 1; }
    kill -0 "$icidPid" 2>/dev/null || { echo "bench-modbus.sh: icid exited; its log:" >&2; cat "$work/icid.log" >&2; exit 1; }
    sleep 0.2
  done
  cut -d' ' -f1 /proc/loadavg >>"$work/scans/$name/load"
  # The daemon is idle: its only result directory is this scan's; move it out of the way.
  local dir
  dir="$(ls -d "$work"/results/*/ | head -1)"
  cp "$dir/scan.json" "$work/scans/$name/scan.json"
  rm -rf "$work/results"
}

echo "== warm-up scan (not counted)"
runScan warmup
for ((i = 1; i <= scans; ++i)); do
  echo "== scan A$i: no poller"
  runScan "A$i"
  echo "== scan B$i: bench_modbus --hz $hz polling"
  "${mb[@]}" --hz "$hz" --registers "$registers" --samples "$work/scans/B$i.samples" >"$work/scans/B$i.poll.json" \
    2>>"$work/driver.log" &
  pollPid=$!
  sleep 0.2 # connected and on its schedule before the scan starts
  runScan "B$i"
  kill -TERM "$pollPid"
  wait "$pollPid" || { echo "bench-modbus.sh: the poller failed; see below" >&2; cat "$work/driver.log" >&2; exit 1; }
  pollPid=""
done
echo "== back to back against the idle daemon, $floorS s"
"${mb[@]}" --hz 0 --registers "$registers" --duration "$floorS" --samples "$work/floor.samples" >"$work/floor.json" \
  2>>"$work/driver.log"
# The direct cost: CPU time of the daemon's Modbus server thread (ici-modbus) over 20 s of polling at
# the poll rate against the idle daemon, from /proc (utime + stime, clock ticks).
modbusTid="$(ps -L -o tid=,comm= -p "$icidPid" | awk '$2 == "ici-modbus" {print $1}')"
ticks() { awk '{print $14 + $15}' "/proc/$icidPid/task/$modbusTid/stat"; }
cpuS=20
echo "== server thread CPU at $hz Hz against the idle daemon, $cpuS s"
t0="$(ticks)"
"${mb[@]}" --hz "$hz" --registers "$registers" --duration "$cpuS" >"$work/cpu.json" 2>>"$work/driver.log"
t1="$(ticks)"
echo "$t0 $t1 $(getconf CLK_TCK) $cpuS" >"$work/cpu.txt"
kill -TERM "$icidPid"
wait "$icidPid" || true
icidPid=""

/usr/bin/python3 - "$work" "$doc" "$cmd" "$started" "$cores" "$cpu" "$commit" "$scene" "$sceneLine" "$scans" "$hz" \
  "$registers" "$waitHz" "$floorS" "${BENCH_NO_DOC:-}" <<'EOF'
import json, math, statistics, sys
(work, doc, cmd, started, cores, cpu, commit, scene, sceneLine, scans, hz, registers, waitHz, floorS,
 noDoc) = sys.argv[1:]
scans = int(scans)

def scan(name):
    d = json.load(open(f"{work}/scans/{name}/scan.json"))
    c = d["counters"]
    load = open(f"{work}/scans/{name}/load").read().split()
    return {"name": name, "frames": c["frames_acquired"], "dropped": c["frames_dropped"], "s": d["duration_s"],
            "fps": c["frames_acquired"] / d["duration_s"], "status": d["status"], "load": " → ".join(load)}

def samples(path):
    return sorted(float(x) for x in open(path).read().split())

def pct(sorted_us, q):  # nearest rank, as bench_modbus does
    return sorted_us[max(1, math.ceil(q * len(sorted_us))) - 1] if sorted_us else float("nan")

a = [scan(f"A{i}") for i in range(1, scans + 1)]
b = [scan(f"B{i}") for i in range(1, scans + 1)]
polls = [json.load(open(f"{work}/scans/B{i}.poll.json")) for i in range(1, scans + 1)]
polled = sorted(x for i in range(1, scans + 1) for x in samples(f"{work}/scans/B{i}.samples"))
floor = json.load(open(f"{work}/floor.json"))
floorUs = samples(f"{work}/floor.samples")
medA = statistics.median(s["fps"] for s in a)
medB = statistics.median(s["fps"] for s in b)
cost = 100 * (medA - medB) / medA
# Each B beside the A just before it: drift slower than one pair cancels.
pairCost = [100 * (x["fps"] - y["fps"]) / x["fps"] for x, y in zip(a, b)]
spreadA = 100 * (max(s["fps"] for s in a) - min(s["fps"] for s in a)) / medA
errors = sum(p["errors"] for p in polls)
late = sum(p["late"] for p in polls)
frames = sorted({s["frames"] for s in a + b})

lines = []
out = lines.append
out("<!-- bench-modbus:begin (written by scripts/bench-modbus.sh; scripts/bench.sh keeps it) -->")
out("## Modbus: round trip and what polling costs a scan (`bench_modbus`)")
out("")
out("Written by `scripts/bench-modbus.sh`; do not edit by hand (scripts/bench.sh keeps this section as it is).")
out("icid runs its embedded config (sim camera, frames rendered on the fly as fast as the pipeline takes")
out("them, default pipeline with TGV) with Modbus on loopback, inside a private network namespace. Each scan")
out(f"is started over Modbus (holding 0 = 1) by `bench_modbus --command 1 --until-idle --hz {waitHz}`, which")
out(f"also polls input 0 at {waitHz} Hz until the daemon is idle again, in both arms alike. Arm A: nothing else.")
out(f"Arm B: `bench_modbus --hz {hz}` reads input 0..{int(registers) - 1} ({registers} registers, FC 4) over one")
out("connection for the whole scan, timing each round trip on CLOCK_MONOTONIC. The arms alternate")
out("A B A B … after one warm-up scan that is not counted. Throughput = frames_acquired ÷ duration_s")
out("(start → result written) from each scan's scan.json; cost = (median A − median B) ÷ median A.")
out("Pair cost: each B against the A just before it. The latency floor is the same read back to back")
out("(`--hz 0`) against the idle daemon: one client, the server's own cost plus loopback TCP.")
out("")
out(f"- command: `{cmd}`")
out(f"- date: {started}; commit {commit}")
out(f"- machine: {cores} cores (nproc), {cpu}; shared with other engineers' builds and tests while it ran,")
out("  so the spread between scans of one arm is the yardstick for the cost: a cost inside it is noise")
loads = [float(v) for s in a + b for v in s["load"].split(" → ")]
if max(loads) > int(cores):
    out(f"- **the 1-minute load average reached {max(loads):.1f} on {cores} cores**: the machine was oversubscribed, so")
    out("  the pipeline and the poller competed with other work for time slices; rerun on a quiet machine")
    out("  before reading the cost as icid's own")
out(f"- scene: `{scene}`, {sceneLine}; frames per scan: {', '.join(map(str, frames))}; scans per arm: {scans}; "
    f"poll rate: {hz} Hz; registers per read: {registers}")
out("")
out("| arm | scan | frames | dropped | s | frames/s | load avg before → after |")
out("|---|---|---:|---:|---:|---:|---|")
for x, y in zip(a, b):
    for arm, s in (("A: no poller", x), (f"B: {hz} Hz poller", y)):
        out(f"| {arm} | {s['name']} | {s['frames']} | {s['dropped']} | {s['s']:.2f} | {s['fps']:.3f} | {s['load']} |")
out("")
out("| result | value |")
out("|---|---|")
out(f"| median frames/s, A (no poller) | {medA:.3f} (spread max − min {spreadA:.1f}% of the median) |")
out(f"| median frames/s, B ({hz} Hz poller) | {medB:.3f} |")
out(f"| polling cost (median A vs median B) | {cost:+.2f}% |")
out(f"| pair costs (B{{i}} vs A{{i}}) | {', '.join(f'{c:+.2f}%' for c in pairCost)} (median {statistics.median(pairCost):+.2f}%) |")
out(f"| round trip during B scans, p50 / p90 / p99 / max | {pct(polled, .5):.0f} / {pct(polled, .9):.0f} / "
    f"{pct(polled, .99):.0f} / {polled[-1]:.0f} µs ({len(polled)} reads, {errors} errors, {late} late ticks) |")
out(f"| round trip back to back, idle daemon, p50 / p90 / p99 / max | {pct(floorUs, .5):.0f} / {pct(floorUs, .9):.0f} / "
    f"{pct(floorUs, .99):.0f} / {floorUs[-1]:.0f} µs ({floor['count']} reads in {floor['elapsed_s']:.1f} s, "
    f"{floor['count'] / floor['elapsed_s']:.0f} reads/s, {floor['errors']} errors) |")
t0, t1, tck, cpuS = (float(x) for x in open(f"{work}/cpu.txt").read().split())
cpuJ = json.load(open(f"{work}/cpu.json"))
serverS = (t1 - t0) / tck
out(f"| CPU of the Modbus server thread at {hz} Hz (idle daemon, {cpuS:.0f} s, {cpuJ['count']} reads) | "
    f"{serverS * 1000:.0f} ms = {100 * serverS / cpuS:.2f}% of one core, {100 * serverS / cpuS / int(cores):.2f}% of the "
    f"machine; {1e6 * serverS / max(1, cpuJ['count']):.0f} µs per read |")
out("")
out("Per polled scan (bench_modbus's own summary): " +
    "; ".join(f"B{i + 1} p50 {p['p50_us']:.0f} µs, p99 {p['p99_us']:.0f} µs, {p['count']} reads" for i, p in enumerate(polls)) + ".")
out("<!-- bench-modbus:end -->")
section = "\n".join(lines) + "\n"
print()
print(section)
if noDoc:
    sys.exit(0)
text = open(doc).read()
begin, end = text.find("<!-- bench-modbus:begin"), text.find("<!-- bench-modbus:end -->")
if begin >= 0 and end > begin:
    text = text[:begin] + section + text[end + len("<!-- bench-modbus:end -->\n"):]
else:
    text = text.rstrip("\n") + "\n\n" + section
open(doc, "w").write(text)
print(f"bench-modbus.sh: wrote its section of {doc}")
EOF
