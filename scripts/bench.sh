#!/usr/bin/env bash
# Performance report: the Google Benchmark targets (bench_tgv, bench_matcher, bench_ring) and whole-scan ici-recon
# throughput on the full-resolution EI preset, then the cost growth (scripts/cost_growth.py: frames/s against
# frame size and number of lights, icid's peak RSS after 1 000 and 10 000 frames). Prints a summary table and
# regenerates docs/performance.md, except the sections that scripts/bench-oversampling.sh (issue 8: the daemon
# against its OpenCV peer, the oversampling sweep) and scripts/bench-modbus.sh write, which this script keeps. Work files go to out/bench/ (git-ignored). About 20 minutes on 2 cores (64 frames): rendering,
# the two ici-recon runs (default config, then without TGV), the daemon's runs and 10 000 frames of scans.
# 64 frames (16 per light) let every baseline of the full-size scan ([1, 2, 4, 8] same-light frames) match
# most of its frames, so frames/s is near the steady state of a long scan; a short scan flatters it, because
# its larger baselines find few pairs (24 frames made 3.7 matches a frame instead of the long scan's 8).
#
#   scripts/bench.sh
#   BENCH_FULL_FRAMES=24 scripts/bench.sh      frames of the full-size scan and the cost-growth scans (default 64)
#   BENCH_MIN_TIME=0.5 scripts/bench.sh        --benchmark_min_time in seconds (default 0.3)
#   BENCH_RSS_FRAMES=2000 scripts/bench.sh     frames of the RSS run (default 10000)
#   BENCH_NO_BUILD=1 scripts/bench.sh          use build/bin as it is
set -euo pipefail
cd "$(dirname "$0")/.."

frames="${BENCH_FULL_FRAMES:-64}"
minTime="${BENCH_MIN_TIME:-0.3}"
rssFrames="${BENCH_RSS_FRAMES:-10000}"
preset="ei-pyramid-full"
work="out/bench"
doc="docs/performance.md"
bin="build/bin"

if [[ -z "${BENCH_NO_BUILD:-}" ]]; then
  # Only the binaries this report runs: the rest of the tree may be mid-edit.
  [[ -f build/build.ninja ]] || cmake --preset release >/dev/null
  cmake --build --preset release -j"$(nproc)" --target bench_tgv bench_matcher bench_ring ici-sim ici-recon icid \
    ici-ctl
fi
mkdir -p "$work/bin"
# Run private copies, so a rebuild of build/ during the run cannot hand the later steps another binary.
for b in bench_tgv bench_matcher bench_ring ici-sim ici-recon icid ici-ctl; do
  [[ -x "$bin/$b" ]] || { echo "bench.sh: $bin/$b missing (Google Benchmark or OpenCV photo/calib3d not found?)" >&2; exit 1; }
  cp "$bin/$b" "$work/bin/$b"
done
bin="$work/bin"
rm -f "$work"/recon_* "$work"/*.json "$work"/growth.md
cmd="scripts/bench.sh (BENCH_FULL_FRAMES=$frames BENCH_MIN_TIME=$minTime BENCH_RSS_FRAMES=$rssFrames)"
started="$(date -u '+%Y-%m-%d %H:%M UTC')"
cores="$(nproc)"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
commit="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
dirty="$(git status --porcelain --untracked-files=no 2>/dev/null | head -1)"
[[ -n "$dirty" ]] && commit="$commit + uncommitted changes"

echo "== bench_tgv"
"$bin/bench_tgv" --benchmark_min_time="$minTime" --benchmark_out="$work/bench_tgv.json" --benchmark_out_format=json
echo "== bench_matcher"
"$bin/bench_matcher" --benchmark_min_time="$minTime" --benchmark_out="$work/bench_matcher.json" \
  --benchmark_out_format=json
echo "== bench_ring"
# The ring comparison only: its fixed iteration count times all three queues in one loop.
"$bin/bench_ring" --benchmark_filter=ringCompare --benchmark_out="$work/bench_ring.json" --benchmark_out_format=json

echo "== ici-sim $preset, $frames frames"
rm -rf "$work/scan" "$work/result"
t0=$(date +%s.%N)
"$bin/ici-sim" "$preset" "$work/scan" --frames "$frames" --quiet
renderSeconds=$(python3 -c "print($(date +%s.%N) - $t0)")

# Twice: the default config, then without TGV, so the table shows what the final regularisation costs
# (it runs once per scan in finish(), so its share shrinks as scans get longer).
# /usr/bin/time -v gives peak RSS; without it the run is timed by date alone.
runRecon() { # name, extra ici-recon arguments...
  local name="$1"
  shift
  echo "== ici-recon ($name)"
  rm -rf "$work/result"
  local recon=("$bin/ici-recon" "$work/scan" "$work/result" --quiet "$@")
  local t0
  cut -d' ' -f1 /proc/loadavg >"$work/recon_$name.load"
  t0=$(date +%s.%N)
  if [[ -x /usr/bin/time ]]; then
    /usr/bin/time -v -o "$work/recon_$name.time" "${recon[@]}" | tee "$work/recon_$name.stdout"
  else
    "${recon[@]}" | tee "$work/recon_$name.stdout"
    rm -f "$work/recon_$name.time"
  fi
  python3 -c "print($(date +%s.%N) - $t0)" >"$work/recon_$name.wall"
  cut -d' ' -f1 /proc/loadavg >>"$work/recon_$name.load"
}
runRecon default
runRecon no_tgv --set tgv.enabled=false

# The daemon on the same scan, replayed as fast as the pipeline takes it (camera.replay.realtime false:
# the acquisition waits for buffers, so nothing may be dropped), with the default pipeline.
echo "== icid --once (replay of the same scan)"
rm -rf "$work/icid"
cut -d' ' -f1 /proc/loadavg >"$work/icid.load"
daemon=("$bin/icid" --once --set camera.driver=replay --set camera.replay.path="$work/scan"
        --set camera.replay.realtime=false --set output.dir="$work/icid" --set control.socket="$work/icid.sock"
        --set log.level=warn)
if [[ -x /usr/bin/time ]]; then
  /usr/bin/time -v -o "$work/icid.time" "${daemon[@]}" | tee "$work/icid.stdout"
else
  "${daemon[@]}" | tee "$work/icid.stdout"
  rm -f "$work/icid.time"
fi
cut -d' ' -f1 /proc/loadavg >>"$work/icid.load"
cp "$(ls -d "$work"/icid/*/ | head -1)scan.json" "$work/icid_scan.json"

# Frames/s against frame size and lights (the full-size row is the run above), and RSS over 10 000 frames.
python3 scripts/cost_growth.py "$bin" "$work" --frames "$frames" --full-scan-json "$work/icid_scan.json" \
  --rss-frames "$rssFrames"

# The table, from the benchmark JSON and ici-recon's own report; also written to docs/performance.md.
python3 - "$work" "$doc" "$cmd" "$started" "$cores" "$cpu" "$commit" "$preset" "$frames" "$renderSeconds" \
  <<'EOF'
import json, os, re, sys
work, doc, cmd, started, cores, cpu, commit, preset, frames, renderS = sys.argv[1:]

def load(name):
    with open(f"{work}/{name}.json") as f:
        return [b for b in json.load(f)["benchmarks"] if b.get("run_type", "iteration") == "iteration"]

benchRuns = load  # `load` is reused as a variable below

def mega(x):
    return f"{x / 1e6:.1f}"

lines = []
out = lines.append
out("# Performance")
out("")
out("Regenerated by `scripts/bench.sh`; do not edit by hand. Ratios are measured inside one benchmark run")
out("(both sides timed alternately in the same loop), so they hold up on a shared machine better than the")
out("absolute numbers do.")
out("")
out(f"- command: `{cmd}`")
out(f"- date: {started}; commit {commit}")
out(f"- machine: {cores} cores (nproc), {cpu}; shared with other work while it ran")
out("- Google Benchmark is Debian's libbenchmark 1.7, which warns that it was built as DEBUG: that concerns")
out("  the harness's own bookkeeping, not the code it times (built with the release preset).")
out("- where the time goes and why: docs/profiling.md (written by hand)")
out("")
targetsAt = len(lines)  # the issue 6 targets table goes here, once every number below is known

out("## Matcher against OpenCV StereoBM (`bench_matcher`)")
out("")
out("One 640x480 pair: band-limited random texture (Gaussian-blurred white noise, σ = 1.5 px) and the same")
out("moved by 5.3 px along v. Ours: `ici::PairMatcher` on CV_32F, offsets −8..7 around a known shift of")
out("8 px (16 disparities), no prediction. `searchVsStereoBm` times `PairMatcher::search`, the integer")
out("search alone (fixed-point window SAD of every offset, shiftable windows, best offset, parabola,")
out("distinctiveness): what StereoBM computes. `matcherVsStereoBm` times the whole `PairMatcher::match`,")
out("which adds `refineIterations` Lucas–Kanade sub-pixel iterations and the confidence and σ model;")
out("that cost is per pixel, not per disparity, and StereoBM has none of it. StereoBM: `numDisparities`")
out("16, `blockSize` 9, other settings default, on the same frames as CV_8U, transposed so that our v is its")
out("x. Throughput = 640·480·16 pixel·disparities per call ÷ time. `ratio` = ours / StereoBM throughput")
out("(> 1: ours faster). `threads` is `cv::setNumThreads` for both sides; at this size")
out("StereoBM runs its block matching as a single stripe (OpenCV sizes stripes to ~8 M pixel·disparities),")
out("so only its prefilter uses a second thread. Ours runs its integer search in `threads` row bands side")
out("by side (`PairMatcher::setSearchBands`; the rest of `match` uses the second thread only inside OpenCV")
out("primitives). The daemon leaves its matchers at one band: its matcher threads already use both cores.")
out("Median |error| over the interior is a sanity check that both solved the pair.")
out("")
out("| variant | ours Mpx·disp/s | StereoBM Mpx·disp/s | ratio | ours ms | StereoBM ms | ours err px | StereoBM err px |")
out("|---|---:|---:|---:|---:|---:|---:|---:|")
for b in load("bench_matcher"):
    name = b["name"]
    label = b.get("label", "")
    out(f"| {name} ({label}) | {mega(b['ours_pxdisp_per_s'])} | {mega(b['bm_pxdisp_per_s'])} | {b['ratio']:.3f} | "
        f"{b['ours_ms']:.1f} | {b['bm_ms']:.1f} | {b['ours_err_px']:.3f} | {b['bm_err_px']:.3f} |")
out("")

out("## TGV² against OpenCV TV-L1 (`bench_tgv`)")
out("")
out("1024x1024 noisy piecewise-affine map with holes, 50 iterations per call; cost in ms per iteration and")
out("megapixel, set-up included (`tgvSetup`: the set-up alone, ms per solve). `tgvGapCheck`: 128 iterations")
out("that compute the primal–dual gap after iterations 64 and 128 (the `tgv.gap_tolerance` rule), CPU time, and")
out("what one gap evaluation costs in iterations (against the same solve without it). `tgvBlock/N`: N iterations")
out("fused per pass over memory (0 = automatic, the default), CPU time. `tgvVsTvl1` times both in one loop:")
out("`ratio` = TGV² / TV-L1 cost (> 1: TGV² slower) from wall time, `cpu ratio` from process CPU time (on a")
out("shared machine the wall time mostly measures the wait for a core), `ref` = TGV² with one whole-row")
out("sweep per iteration (`setSweepBlock(1)`), `marginal` = CPU cost of iterations 11–50 alone, which leaves")
out("out both methods' set-up.")
out("")
out("| benchmark | ms / iteration / Mpx | ratio | cpu ratio (ref) | marginal cpu ms TGV² / TV-L1 (ratio) |")
out("|---|---:|---:|---:|---:|")
for b in load("bench_tgv"):
    if "ratio" in b:
        out(f"| {b['name']} | TGV² {b['tgv_ms_per_iter_mpx']:.2f}, ref {b['ref_ms_per_iter_mpx']:.2f}, "
            f"TV-L1 {b['tvl1_ms_per_iter_mpx']:.2f} | {b['ratio']:.3f} | {b['cpu_ratio']:.3f} ({b['cpu_ratio_ref']:.3f}) | "
            f"{b['cpu_tgv_marginal_ms_per_iter_mpx']:.2f} / {b['cpu_tvl1_marginal_ms_per_iter_mpx']:.2f} "
            f"({b['cpu_ratio_marginal']:.3f}) |")
    elif "ms_per_solve_mpx" in b:
        out(f"| {b['name']} | {b['ms_per_solve_mpx']:.1f} ms per solve | | | |")
    elif "check_in_iterations" in b:
        out(f"| {b['name']} | {b['ms_per_iter_mpx']:.2f}; one gap check costs "
            f"{b['check_in_iterations']:.2f} iterations | | | |")
    else:
        out(f"| {b['name']} | {b['ms_per_iter_mpx']:.2f} | | | |")
out("")

out("## SPSC ring against moodycamel and Boost (`bench_ring`)")
out("")
out("One producer and one consumer thread (pinned to CPUs 0 and 1 where allowed, both busy-spinning when")
out("full or empty) move 2^20 uint32 handles through `ici::SpscRing`, `moodycamel::ReaderWriterQueue`")
out("(try_enqueue, never allocates) and `boost::lockfree::spsc_queue` of the same capacity. `ringCompare`")
out("runs the three back to back in each iteration, in rotating order; `ratio` = ours / theirs throughput")
out("(> 1: ours faster). Capacity 16 is a pipeline ring of frame handles (often full or empty), 1024 a")
out("deep one. On a shared 2-core machine the spread between runs is large: read the ratios, not the")
out("absolute numbers.")
out("")
out("| capacity | ours Mitems/s | moodycamel Mitems/s | Boost Mitems/s | ratio vs moodycamel | ratio vs Boost | threads |")
out("|---:|---:|---:|---:|---:|---:|---|")
for b in load("bench_ring"):
    if not b["name"].startswith("ringCompare/"):
        continue
    capacity = b["name"].split("/")[1]
    out(f"| {capacity} | {b['ours_Mitems_s']:.1f} | {b['moodycamel_Mitems_s']:.1f} | {b['boost_Mitems_s']:.1f} | "
        f"{b['ratio_moodycamel']:.2f} | {b['ratio_boost']:.2f} | {b.get('label', '')} |")
out("")

out("## Whole reconstruction (`ici-recon`)")
out("")
out(f"Scan: `ici-sim {preset} {work}/scan --frames {frames} --quiet` (2320x1728), rendered in "
    f"{float(renderS):.1f} s. Reconstruction: `ici-recon {work}/scan {work}/result --quiet [--set ...]`.")
out("ici-recon's own time covers feeding all frames and finish() (fusion, photometric stereo, TGV), not")
out("opening the scan or writing the result; frames/s = frames ÷ that time. Process wall, CPU (user + sys),")
out("peak RSS and minor page faults of the whole process from `/usr/bin/time -v`; the 1-minute load average")
out("before → after each run shows how busy the 2 cores were. The two runs are sequential, not interleaved:")
out("compare them only when the load averages match.")
out("")
out("| config | frames | ici-recon s | frames/s | wall s | CPU s (user + sys) | peak RSS MiB | minor faults | load avg |")
out("|---|---:|---:|---:|---:|---:|---:|---:|---|")
said = []
for name, config in (("default", "default"), ("no_tgv", "default, `--set tgv.enabled=false`")):
    stdout = open(f"{work}/recon_{name}.stdout").read().strip()
    wall = float(open(f"{work}/recon_{name}.wall").read())
    load = " → ".join(open(f"{work}/recon_{name}.load").read().split())
    rss = cpu = faults = "n/a"
    if os.path.exists(f"{work}/recon_{name}.time"):
        t = open(f"{work}/recon_{name}.time").read()
        def field(key):  # a number from /usr/bin/time -v's "key: value" lines, None if absent
            m = re.search(re.escape(key) + r": *([\d.]+)", t)
            return float(m.group(1)) if m else None
        kb, user, sys_, minor = (field(k) for k in ("Maximum resident set size (kbytes)", "User time (seconds)",
                                                     "System time (seconds)", "Minor (reclaiming a frame) page faults"))
        if kb is not None:
            rss = f"{kb / 1024:.0f}"
        if user is not None and sys_ is not None:
            cpu = f"{user:.1f} + {sys_:.1f}"
        if minor is not None:
            faults = f"{minor:.0f}"
    m = re.search(r"ici-recon: (\d+) frames in ([\d.]+) s", stdout)
    if m:
        n, secs = int(m.group(1)), float(m.group(2))
        out(f"| {config} | {n} | {secs:.2f} | {n / secs:.3f} | {wall:.1f} | {cpu} | {rss} | {faults} | {load} |")
    else:
        out(f"| {config} | {frames} | ? | ? (no frames/s line) | {wall:.1f} | {cpu} | {rss} | {faults} | {load} |")
    said.append(f"- {config}: `{stdout}`")
out("")
out("ici-recon said:")
out("")
lines.extend(said)
out("")

out("## Whole pipeline: the daemon beside ici-recon (`icid --once`, replay)")
out("")
out(f"The same scan replayed by `icid --once --set camera.driver=replay --set camera.replay.path={work}/scan "
    "--set camera.replay.realtime=false`: the replay waits for free buffers, so the pipeline sets the pace and "
    "must drop nothing. frames/s = frames ÷ scan duration (start → result written, from scan.json); tile "
    "latency = newest frame integrated when a tile's last row closed → that tile written. ici-recon's row is "
    "the default run above (same scan, same config, same result bit for bit: tests/unit/test_daemon.cpp).")
out("")
sj = json.load(open(f"{work}/icid_scan.json"))
c = sj["counters"]
fullRow = next((r for r in json.load(open(f"{work}/growth.json"))["rows"]
                if (r["width"], r["height"]) == (2320, 1728) and r["lights"] == 4), None)
if fullRow:
    out(f"Baselines {fullRow['baselines']} same-light frames, {fullRow['matches_per_frame']:.2f} pair matches a "
        f"frame in this {c['frames_acquired']}-frame scan (a long scan tends to 8: four baselines, both "
        "directions; the cost-growth section below says how it is counted).")
    out("")
t = open(f"{work}/icid.time").read() if os.path.exists(f"{work}/icid.time") else ""
m = re.search(r"Maximum resident set size \(kbytes\): *(\d+)", t)
rssD = f"{int(m.group(1)) / 1024:.0f}" if m else "n/a"
loadD = " → ".join(open(f"{work}/icid.load").read().split())
rec = re.search(r"ici-recon: (\d+) frames in ([\d.]+) s", open(f"{work}/recon_default.stdout").read())
recFps = int(rec.group(1)) / float(rec.group(2)) if rec else float("nan")
dFps = c["frames_acquired"] / sj["duration_s"]
out("| run | frames | dropped | s | frames/s | ratio to ici-recon | tile latency p50 / p99 ms | peak RSS MiB | load avg |")
out("|---|---:|---:|---:|---:|---:|---|---:|---|")
if rec:
    out(f"| ici-recon (default) | {rec.group(1)} | 0 | {float(rec.group(2)):.2f} | {recFps:.3f} | 1.00 | — | see above | see above |")
out(f"| icid (default pipeline, {sj['status']}) | {c['frames_acquired']} | {c['frames_dropped']} | {sj['duration_s']:.2f} | "
    f"{dFps:.3f} | {dFps / recFps:.2f} | {sj['tile_latency']['p50_ms']:.0f} / {sj['tile_latency']['p99_ms']:.0f} | "
    f"{rssD} | {loadD} |")
out("")
out("Per stage (scan.json `stages`): items in/out, ring high-water mark, time per item p50/p99 (ms).")
out("")
out("| stage | in | out | drops | ring high water | p50 ms | p99 ms |")
out("|---|---:|---:|---:|---:|---:|---:|")
for st in sj["stages"]:
    out(f"| {st['name']} | {st['in']} | {st['out']} | {st['drops']} | {st['ring_high_water']} | "
        f"{st['latency_p50_ms']:.2f} | {st['latency_p99_ms']:.2f} |")
out("")
lines.extend(open(f"{work}/growth.md").read().rstrip("\n").split("\n"))
growth = json.load(open(f"{work}/growth.json"))

# Issue 6's numbers to reach, each from a ratio measured above, in one table at the top.
def bench(name, prefix):
    return next((b for b in benchRuns(name) if b["name"].startswith(prefix)), None)
# The default match.refine_iterations: bench_matcher runs the default windows only at it.
defRefine = next((b["name"].split("/refine:")[1].split("/")[0] for b in benchRuns("bench_matcher")
                  if b["name"].startswith("matcherVsStereoBm/windows:3/")), "2")
t = []
t.append("## Targets (issue 6)")
t.append("")
t.append("Each line is computed from the sections below. `met` compares the measured ratio with the target.")
t.append("")
t.append("| target | measured | met |")
t.append("|---|---|---|")
for threads in (1, 2):
    b = bench("bench_matcher", f"searchVsStereoBm/windows:1/threads:{threads}")
    if b:
        t.append(f"| matcher's integer search (what StereoBM computes) ≥ 2× StereoBM pixel·disparities/s, 9×9, "
                 f"16 disparities, {threads} thread(s) | {b['ratio']:.3f}× (default 3 windows: "
                 f"{bench('bench_matcher', f'searchVsStereoBm/windows:3/threads:{threads}')['ratio']:.3f}×) | "
                 f"{'yes' if b['ratio'] >= 2 else 'no'} |")
for threads in (1, 2):
    b = bench("bench_matcher", f"matcherVsStereoBm/windows:1/threads:{threads}/refine:{defRefine}")
    if b:
        t.append(f"| whole matcher (search, refinement, confidence) ≥ 2× StereoBM pixel·disparities/s, 9×9, "
                 f"16 disparities, {threads} thread(s) | "
                 f"{b['ratio']:.3f}× (default 3 windows: "
                 f"{bench('bench_matcher', f'matcherVsStereoBm/windows:3/threads:{threads}/refine:{defRefine}')['ratio']:.3f}×) | "
                 f"{'yes' if b['ratio'] >= 2 else 'no'} |")
b = bench("bench_tgv", "tgvVsTvl1")
if b:
    t.append(f"| TGV² time per iteration and Mpx ≤ ½ of cv::denoise_TVL1's | {b['cpu_ratio']:.3f}× with set-up, "
             f"{b['cpu_ratio_marginal']:.3f}× per iteration alone | {'yes' if b['cpu_ratio'] <= 0.5 else 'no'} |")
bm = bench("bench_matcher", f"matcherVsStereoBm/windows:1/threads:2/refine:{defRefine}")
if bm:
    # Two StereoBM calls per frame of the full-resolution preset, scaled from the 640x480 pair's throughput
    # (StereoBM's cost is linear in pixels): the OpenCV equivalent of the pipeline's matching alone.
    bmFps = bm["bm_pxdisp_per_s"] / (2 * 2320 * 1728 * 16)
    t.append(f"| whole pipeline (icid, {preset}, 2320x1728, default config) ≥ 2× the frames/s of two StereoBM "
             f"calls per frame (16 disparities, 9×9, 2 threads; {bmFps:.2f} frames/s, scaled from the 640x480 pair) | "
             f"{dFps:.3f} frames/s = {dFps / bmFps:.4f}× | {'yes' if dFps >= 2 * bmFps else 'no'} |")
sizeRel = [r["rel"] for r in growth["rows"] if r["lights"] == 4]
lightRel = ", ".join(f"{r['lights']} light(s) {r['rel']:.2f}" for r in growth["rows"] if r["lights"] != 4)
t.append(f"| cost growth: frames/s linear in pixels, 0.5–4 Mpixel (pixel rate ÷ median, 1 = linear) | "
         f"{min(sizeRel):.2f} – {max(sizeRel):.2f} | {'yes' if growth['sizes_ok'] else 'no'} |")
t.append(f"| cost growth: frames/s independent of the number of lights (÷ 4 lights, 1 Mpixel) | {lightRel} | "
         f"{'yes' if growth['lights_ok'] else 'no'} |")
e, l = growth["rss_early"], growth["rss_late"]
t.append(f"| cost growth: peak RSS after 10 000 frames = after 1 000 (icid, back-to-back scans) | "
         f"{l['hwm_kb'] / 1024:.1f} MiB after {l['frames']}, {e['hwm_kb'] / 1024:.1f} MiB after {e['frames']} "
         f"({growth['rss_growth_mib']:+.1f} MiB) | {'yes' if growth['rss_ok'] else 'no'} |")
t.append("")
lines[targetsAt:targetsAt] = t

text = "\n".join(lines) + "\n"
# Sections other scripts own (scripts/bench-oversampling.sh, scripts/bench-modbus.sh, scripts/bench-preview.sh) are kept as they are,
# after ours.
if os.path.exists(doc):
    old = open(doc).read()
    for owner in ("bench-oversampling", "bench-modbus", "bench-preview"):
        begin, end = old.find(f"<!-- {owner}:begin"), old.find(f"<!-- {owner}:end -->")
        if begin >= 0 and end > begin:
            text += "\n" + old[begin:end + len(f"<!-- {owner}:end -->")] + "\n"
with open(doc, "w") as f:
    f.write(text)
print()
print(text)
EOF
echo "bench.sh: wrote $doc"
