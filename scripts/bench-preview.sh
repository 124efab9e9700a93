#!/usr/bin/env bash
# What preview.png costs (issue 24 item 1): bench_preview (render, encode and write a stored tile's and a
# result's preview, and a whole stored tile), and, given REF_BIN (the binaries of a build without previews,
# e.g. main before the merge of the export branch), the daemon's output stage beside the reference's:
# `icid --once` on the embedded default (sim camera, ei-pyramid, 9 tiles), the two alternating, ROUNDS
# rounds, in a private network namespace. Writes docs/performance.md's Previews section (scripts/bench.sh
# keeps it) and prints it.
# Usage: scripts/bench-preview.sh [REF_BIN]        ROUNDS=3 by default; work files in out/bench-preview/
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
ref="${1:-}"
rounds="${ROUNDS:-3}"
work="$root/out/bench-preview"
rm -rf "$work"
mkdir -p "$work"
[[ -x build/bin/bench_preview ]] || { echo "bench-preview.sh: build/bin/bench_preview missing (scripts/build.sh)" >&2; exit 1; }
echo "$(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) at the start" >"$work/machine.txt"
build/bin/bench_preview --benchmark_min_time=0.5 --benchmark_out="$work/bench_preview.json" --benchmark_out_format=json

if [[ -n "$ref" ]]; then
  [[ -x "$ref/icid" ]] || { echo "bench-preview.sh: $ref/icid missing" >&2; exit 1; }
  unshare --net -- bash -c '
    set -euo pipefail
    ip link set lo up
    for i in $(seq "$1"); do
      for arm in ref new; do
        bin="$2"; [[ $arm == new ]] && bin="$3"
        d="$4/$arm-$i"; mkdir -p "$d"; cd "$d"
        "$bin/icid" --once --part 1 --set log.level=warn >icid.log 2>&1
      done
    done' _ "$rounds" "$(cd "$ref" && pwd)" "$root/build/bin" "$work"
fi

/usr/bin/python3 - "$work" "$root/docs/performance.md" "$ref" "$rounds" <<'PY'
import glob, json, os, statistics, sys
work, doc, ref, rounds = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
b = {x["name"]: x for x in json.load(open(os.path.join(work, "bench_preview.json")))["benchmarks"]}
def row(what, name):
    x = b[name]
    extra = f"{x['png_kib']:.0f} KiB" if "png_kib" in x else ""
    return f"| {what} | {x['cpu_time']:.2f} | {x['real_time']:.2f} | {extra} |"
lines = [
    "<!-- bench-preview:begin (written by scripts/bench-preview.sh; scripts/bench.sh keeps it) -->",
    "## Previews: what preview.png costs the output stage (`bench_preview`)",
    "",
    "Written by `scripts/bench-preview.sh" + (" REF_BIN" if ref else "") + "`; do not edit by hand. Synthetic maps with a noise",
    "texture (the costliest for PNG); CPU time is the process's, wall time includes the disk. A stored tile's",
    "preview has panels of at most `kTilePreviewSide` (128) pixels a side, a result's of at most 1024.",
    "preview.png is not fsynced; the rasters beside it are. Machine: " + open(os.path.join(work, "machine.txt")).read().strip() + ".",
    "",
    "| what | CPU ms | wall ms | PNG |",
    "| --- | --- | --- | --- |",
    row("tile 256 × 256: render", "BM_Render/256/256/128"),
    row("tile 256 × 256: encode", "BM_Encode/256/256/128"),
    row("tile 256 × 256: render + encode + write", "BM_WritePreview/256/256/128"),
    row("tile 256 × 256: the whole stored tile (writeTileDir, 4 lights, preview included)", "BM_WriteTileDir/256/256/128"),
    row("result 595 × 635 (the demo's): render + encode + write", "BM_WritePreview/595/635/1024"),
    row("result 4096 × 2048 (decimated by 4): render + encode + write", "BM_WritePreview/4096/2048/1024"),
    "",
]
if ref:
    def arm(a):
        out = []
        for f in sorted(glob.glob(os.path.join(work, f"{a}-*", "results", "*", "scan.json"))):
            d = json.load(open(f))
            o = [s for s in d["stages"] if s["name"] == "output"][0]
            out.append((o["latency_p50_ms"], o["latency_p99_ms"], d["duration_s"], d["tile_latency"]["p50_ms"]))
        return out
    r, n = arm("ref"), arm("new")
    med = lambda xs, k: statistics.median(x[k] for x in xs)
    lines += [
        f"The daemon, `icid --once` on the embedded default, {rounds} rounds alternating with `{ref}` (no",
        "previews); medians (the stage latencies are histogram buckets, steps of √2). On a shared, loaded machine",
        "the arms differ by more than the preview costs (a few ms of CPU per tile): read the table above first.",
        "",
        "| arm | output stage p50 / p99 ms | tile latency p50 ms | scan duration s |",
        "| --- | --- | --- | --- |",
        f"| reference | {med(r, 0):.1f} / {med(r, 1):.1f} | {med(r, 3):.0f} | {med(r, 2):.2f} |",
        f"| this build | {med(n, 0):.1f} / {med(n, 1):.1f} | {med(n, 3):.0f} | {med(n, 2):.2f} |",
        "",
    ]
lines.append("<!-- bench-preview:end -->")
section = "\n".join(lines)
text = open(doc).read()
begin, end = text.find("<!-- bench-preview:begin"), text.find("<!-- bench-preview:end -->")
if begin >= 0 and end > begin:
    text = text[:begin] + section + text[end + len("<!-- bench-preview:end -->"):]
else:
    text = text.rstrip("\n") + "\n\n" + section + "\n"
open(doc, "w").write(text)
print(section)
PY
