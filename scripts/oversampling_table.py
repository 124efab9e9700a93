#!/usr/bin/python3
"""Issue 8's section of docs/performance.md and docs/oversampling.png, from scripts/bench-oversampling.sh's
work directory. Usage: oversampling_table.py WORK LIST PRESETS STARTED COMMIT FRAMES DOC PNG"""
import json
import os
import re
import subprocess
import sys

work, olist, presets, started, commit, frames, doc, png = sys.argv[1:]
olist = olist.split()
presets = presets.split()
# The scenes scanned twice (temporal noise); scripts/bench-oversampling.sh passes them.
repeats = os.environ.get("REPEATS", "ei-flat").split()
CAMERA_ROWS_PER_S = 3318  # the EI paper's line: 200 frames/s, 16.6 grid rows per frame
ROWS_PER_FRAME = {}  # grid rows of object transport per frame, by run name (set below)
BEGIN, END = "<!-- bench-oversampling:begin", "<!-- bench-oversampling:end -->"


def load(name):
    with open(os.path.join(work, name)) as f:
        return json.load(f)


def rss_mib(name):
    try:
        with open(os.path.join(work, name + ".time")) as f:
            m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", f.read())
        return int(m.group(1)) / 1024 if m else float("nan")
    except OSError:
        return float("nan")


def run(name):
    j = load(name + ".scan.json")
    c = j["counters"]
    d = j["duration_s"]
    g = j["grid"]
    stages = {s["name"]: s for s in j["stages"]}
    return {
        "status": j["status"], "frames": c["frames_acquired"], "dropped": c["frames_dropped"], "s": d,
        # Object rows per second: what the frames bring past the band (16.6 px of transport a frame at the
        # preset's step), the unit of the camera's 3318 rows/s; Mpoints/s: those rows times the grid's width.
        "fps": c["frames_acquired"] / d, "rows": g["height"], "rows_s": c["frames_acquired"] / d * ROWS_PER_FRAME[name],
        "mpts_s": c["frames_acquired"] / d * ROWS_PER_FRAME[name] * g["width"] / 1e6, "rss": rss_mib(name),
        "stages": stages,
        "matcher_ms": max(stages.get(f"matcher{k}", {}).get("latency_p50_ms", 0) for k in range(4)),
        "grid": g,
    }


peers = [load("peer1.json"), load("peer2.json")]
peer_fps = sum(p["frames_per_s"] for p in peers) / len(peers)
for o in olist:
    ROWS_PER_FRAME[f"icid-{o}"] = 16.6
ROWS_PER_FRAME.update({"icid-half": 8.3, "icid-1core": 16.6, "icid-preset": 16.6})
runs = {o: run(f"icid-{o}") for o in olist}
half = run("icid-half")
one = run("icid-1core") if os.path.exists(os.path.join(work, "icid-1core.scan.json")) else None
whole = run("icid-preset") if os.path.exists(os.path.join(work, "icid-preset.scan.json")) else None
whole_peers = [load(f"peer-preset{k}.json") for k in (1, 2)] if whole else []


def acc(o):
    out = {}
    for p in presets:
        j = load(f"{p}.{o}.json")
        out[p] = j
    out["noise"] = {r: load(f"{r}.{o}.repeat.json") for r in repeats}
    return out


accs = {o: acc(o) for o in olist}


def label(p):
    """A preset's name, marked where it is held out of any tuning (photo-* at seeds >= 100)."""
    name, _, seed = p.partition("@")
    return f"{p} (held out)" if name.startswith("photo-") and seed and int(seed) >= 100 else p


def targets(a):
    """The accuracy targets of docs/accuracy.md (the accuracy tests' checks and issue 23's), per setting."""
    res = []
    for p in presets:
        j = a[p]
        ours, sgbm = j["ours"], j["sgbm"]
        hb, mb = ours.get("high_conf_bad_pct") or 0, ours.get("mid_conf_bad_pct") or 0
        # Vacuous under 100 doubtful cells (one cell is 1 % or more) or under 1 bad in 10 000 confident
        # ones, as in tests/integration/accuracy.cmake and scripts/accuracy_table.py.
        honest = hb <= 0.5 * mb or hb < 0.01 or (ours.get("mid_conf_pixels") or 0) < 100
        ratio = ours["rmse_mm"] / sgbm["rmse_mm"]
        comp = ours["completeness_pct"]
        scene = p.split("@")[0]
        if scene in ("sensors-trenches", "photo-trenches"):
            steps = all(abs(s["error_mm"]) <= 0.0015 for s in ours["steps"])
            res.append((p, "depths ±1.5 µm", steps))
            res.append((p, "RMSE ≤ ½ SGBM", ratio <= 0.5))
            want = 93 if scene == "sensors-trenches" else 95
            res.append((p, f"completeness ≥ {want} %", comp >= want))
        elif scene == "ei-steps":
            res.append((p, "RMSE < SGBM", ratio < 1))
        else:
            weak = scene in ("ei-relief", "photo-relief")
            res.append((p, "RMSE ≤ ⅓ SGBM", ratio <= 1 / 3))
            res.append((p, f"completeness ≥ {90 if weak else 95} %", comp >= (90 if weak else 95)))
        res.append((p, "honest confidence", honest))
        if "ece" in ours:
            res.append((p, "ECE ≤ 0.15", ours["ece"] <= 0.15))
    for r, n in a["noise"].items():
        res.append((f"{r} twice", "temporal noise ≤ ⅕ SGBM", n["ours_noise_mm"] <= 0.2 * n["sgbm_noise_mm"]))
    return res


met = {o: targets(accs[o]) for o in olist}
# What the schedule can do: the targets some setting keeps (those no setting keeps are the method's, not
# the schedule's). No setting need keep all of them (matching every row, `full`, keeps some that the band
# loses and loses others: its wrong matches have more partners to agree with). The choice is the setting
# that misses the fewest of them, the cheaper (by the daemon's time above) among equals.
reachable = [any(met[o][k][2] for o in olist) for k in range(len(met[olist[0]]))]
cost_order = sorted(olist, key=lambda o: runs[o]["s"])


def missed(o):
    return [f"{pr} {name}" for (pr, name, ok), r in zip(met[o], reachable) if r and not ok]


best = min(len(missed(o)) for o in olist)
cheapest = next(o for o in cost_order if len(missed(o)) == best)
# The configured default, from the schema's reference (ici-recon prints it).
ref = subprocess.run([os.path.join(os.path.dirname(__file__), "..", "build", "bin", "ici-recon"),
                      "--print-config-reference"], capture_output=True, text=True).stdout
m = re.search(r"\| `match\.oversampling` \| [^|]* \| `?(\w+)`? \|", ref)
configured = m.group(1) if m else None
default = configured if configured in runs else cheapest

L = []
out = L.append
out(f"{BEGIN} (written by scripts/bench-oversampling.sh; scripts/bench.sh keeps this section as it is) -->")
out("## The matching band: the daemon against OpenCV, and the oversampling (issue 8)")
out("")
out("Written by `scripts/bench-oversampling.sh`; do not edit by hand.")
out(f"- command: `scripts/bench-oversampling.sh (BENCH_OS_FRAMES={frames} BENCH_OS_LIST=\"{' '.join(olist)}\")`")
out(f"- date: {started}; commit {commit}; machine: {os.cpu_count()} cores, shared")
out(f"- scan: `ici-sim ei-pyramid-full DIR --frames {frames} --png-compression 0` (2320×1728, 4 lights, "
    "73 mm/s at 200 FPS: 16.6 px of transport per frame), frames stored as PNG without compression")
out("- icid: `icid --once --set camera.driver=replay --set camera.replay.path=DIR --set camera.replay.realtime=false "
    "--set recon.match.oversampling=O` (`Nonce`: oversampling N and `--set recon.match.match_both_directions=false`, "
    "each pair matched once; default config otherwise: 2 matcher threads, TGV, tiles written); "
    "frames/s = frames ÷ scan duration (start → result written, scan.json)")
out("- OpenCV peer: `bench_stereobm_scan DIR` (cv::imread of every frame, one transpose, two cv::StereoBM calls "
    "per frame against the same light's previous two frames, 16 disparities, 9×9, OpenCV on both cores), run "
    "before and after the daemon runs; its frames/s is the mean of the two")
out("")
out("### The daemon against its OpenCV peer")
out("")
out("| run | oversampling | status | frames | dropped | s | frames/s | ratio to peer | object rows/s (camera 3318) | "
    "Mpoints/s | matcher p50 ms/frame | peak RSS MiB |")
out("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for i, p in enumerate(peers):
    out(f"| OpenCV peer ({'before' if i == 0 else 'after'}) | — | ok | {p['frames']} | 0 | {p['seconds']:.2f} | "
        f"{p['frames_per_s']:.3f} | 1 | — | — | — | — |")
for o in olist:
    r = runs[o]
    out(f"| icid | {o} | {r['status']} | {r['frames']} | {r['dropped']} | {r['s']:.2f} | {r['fps']:.3f} | "
        f"{r['fps'] / peer_fps:.3f} | {r['rows_s']:.1f} | {r['mpts_s']:.3f} | {r['matcher_ms']:.0f} | {r['rss']:.0f} |")
out("")
p = peers[0]
out(f"The peer spends per frame {p['read_ms_per_frame']:.1f} ms reading, {p['transpose_ms_per_frame']:.1f} ms "
    f"transposing and {p['stereobm_ms_per_frame']:.1f} ms in StereoBM (first run). The target is 2 × "
    f"{peer_fps:.2f} = {2 * peer_fps:.2f} frames/s.")
out("")
if default is not None:
    r = runs[default]
    out(f"**Target (default oversampling {default}): ≥ 2× the peer's frames/s: {r['fps'] / peer_fps:.3f}× — "
        f"{'met' if r['fps'] >= 2 * peer_fps else 'not met'}.** Object rows/s {r['rows_s']:.1f} against the "
        f"camera's {CAMERA_ROWS_PER_S:.0f}.")
    out("")
if whole:
    wp = sum(p["frames_per_s"] for p in whole_peers) / len(whole_peers)
    out(f"**The whole preset** (its own {whole['frames']} frames, default config, `scan-preset`): the peer "
        f"{whole_peers[0]['frames_per_s']:.3f} and {whole_peers[1]['frames_per_s']:.3f} frames/s before and after, "
        f"icid {whole['status']}, {whole['dropped']} dropped, {whole['s']:.2f} s, {whole['fps']:.3f} frames/s = "
        f"**{whole['fps'] / wp:.3f}×** the peer ({whole['rows_s']:.1f} object rows/s, peak RSS {whole['rss']:.0f} MiB). "
        f"Rows close while frames are still matched there; in the {runs[default]['frames'] if default else frames}-"
        f"frame scan above nearly every row closes at its end, when TGV and the output are left with the cores.")
    out("")
    b2b = os.path.join(work, "icid-preset-b2b.txt")
    scans = []
    if os.path.exists(b2b):  # scripts/scans-back-to-back.py's table: | scan | status | s | VmHWM | VmRSS |
        for line in open(b2b):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) == 5 and cells[0].isdigit():
                scans.append((cells[1], float(cells[2]), int(cells[3])))
    if len(scans) >= 2:
        status, s2, hwm = scans[1]
        fps2 = whole["frames"] / s2
        out(f"**Scans after the first** (`scripts/scans-back-to-back.py` on `scan-preset`, two scans in one daemon, "
            f"which keeps a scan's large planes for the next, docs/daemon.md): the first {scans[0][1]:.2f} s, the "
            f"second {status}, {s2:.2f} s, {fps2:.3f} frames/s = **{fps2 / wp:.3f}×** the peer (VmHWM after both "
            f"{hwm} MiB). A line scans back to back, so this is its steady state.")
        out("")
out("### Accuracy per oversampling (every preset of docs/accuracy.md, ici-recon, ici-eval)")
out("")
out("Every metric of docs/accuracy.md per preset: completeness %, RMSE µm (ratio to SGBM), MAE µm, bad %, "
    "bad % at confidence ≥ 0.5 / 0.1–0.5, normals median °, and the step errors µm; `s`: ici-recon's wall time.")
out("")
out("| preset | oversampling | s | completeness % | RMSE µm (÷ SGBM) | MAE µm | bad % | bad % conf ≥ 0.5 / 0.1–0.5 | "
    "normals ° | step errors µm |")
out("|---|---|---:|---:|---|---:|---:|---|---:|---|")
for pr in presets:
    for o in olist:
        j = accs[o][pr]
        ours, sgbm = j["ours"], j["sgbm"]
        with open(os.path.join(work, f"{pr}.{o}.seconds")) as f:
            secs = float(f.read().split()[-1])
        steps = ", ".join(f"{s['name']} {s['error_mm'] * 1e3:+.2f}" for s in ours.get("steps", [])) or "—"
        out(f"| {label(pr)} | {o} | {secs:.1f} | {ours['completeness_pct']:.2f} | {ours['rmse_mm'] * 1e3:.2f} "
            f"({ours['rmse_mm'] / sgbm['rmse_mm']:.3f}) | {ours['mae_mm'] * 1e3:.2f} | {ours['bad_pct']:.2f} | "
            f"{ours.get('high_conf_bad_pct') or 0:.2f} / {ours.get('mid_conf_bad_pct') or 0:.2f} | "
            f"{ours.get('normal_median_deg', float('nan')):.2f} | {steps} |")
for r in repeats:
    for o in olist:
        n = accs[o]["noise"][r]
        out(f"| {r} twice (temporal noise) | {o} | | | {n['ours_noise_mm'] * 1e3:.3f} "
            f"({n['ours_noise_mm'] / n['sgbm_noise_mm']:.3f}) | | | | | |")
out("")
out("### Which targets each oversampling keeps")
out("")
out("| target | " + " | ".join(olist) + " |")
out("|---|" + "---|" * len(olist))
for k, (pr, name, _) in enumerate(met[olist[0]]):
    out(f"| {pr}: {name} | " + " | ".join("yes" if met[o][k][2] else "**no**" for o in olist) + " |")
out("")
never = [f"{pr} {name}" for k, (pr, name, _) in enumerate(met[olist[0]]) if not any(met[o][k][2] for o in olist)]
if never:
    out("Kept by no setting (the method's targets, not the schedule's): " + "; ".join(never) + ".")
    out("")
cheaper = [o for o in cost_order if runs[o]["s"] < runs[cheapest]["s"]]
dearer = [o for o in cost_order if runs[o]["s"] > runs[cheapest]["s"]]
out(f"The setting that misses the fewest targets that some setting keeps, the cheapest among equals (by the "
    f"daemon's time above): **{cheapest}** (the configured default of `match.oversampling`: {configured}); it "
    f"misses {'; '.join(missed(cheapest)) or 'none'}. What binds below it (targets it keeps that a cheaper "
    "setting misses): " +
    ("; ".join(f"{o}: " + (", ".join(t for t in missed(o) if t not in missed(cheapest)) or "nothing more")
               for o in cheaper) or "nothing cheaper in the sweep") + ". Above it: " +
    ("; ".join(f"{o} keeps " + (", ".join(t for t in missed(cheapest) if t not in missed(o)) or "nothing more") +
               " and misses " + (", ".join(t for t in missed(o) if t not in missed(cheapest)) or "nothing more")
               for o in dearer) or "nothing dearer in the sweep") + ".")
out("")
out("### Cost per object row against the transport step")
out("")
d = runs.get(default) if default else None
if d:
    out(f"The same preset rendered at half the speed (36.5 mm/s, 8.3 px per frame) with twice the frames, default "
        f"oversampling: it needs twice the frames for the same object, so per grid row it should cost the same.")
    out("")
    out("| scan | frames | s | frames/s | object rows/s | ms per object row | matcher p50 ms/frame |")
    out("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in (("16.6 px/frame", d), ("8.3 px/frame (half step)", half)):
        out(f"| {name} | {r['frames']} | {r['s']:.2f} | {r['fps']:.3f} | {r['rows_s']:.1f} | {1000 / r['rows_s']:.2f} | "
            f"{r['matcher_ms']:.0f} |")
    out("")
    out(f"Ratio of the cost per object row, half step ÷ normal: {d['rows_s'] / half['rows_s']:.2f} (1 = the same).")
    out("")
if one and d:
    out("### The matcher stage on 1 and 2 cores")
    out("")
    out("`taskset -c 0` and `pipeline.matchers=1` (1 core) against the default run (2 cores, 2 matcher threads).")
    out("")
    out("| cores | s | frames/s | matcher p50 ms/frame | speed-up |")
    out("|---:|---:|---:|---:|---:|")
    out(f"| 1 | {one['s']:.2f} | {one['fps']:.3f} | {one['matcher_ms']:.0f} | 1 |")
    out(f"| 2 | {d['s']:.2f} | {d['fps']:.3f} | {d['matcher_ms']:.0f} | {d['fps'] / one['fps']:.2f} |")
    out("")
out("![frames/s and accuracy against the oversampling](oversampling.png)")
out("")
out(END)

with open(doc) as f:
    text = f.read()
section = "\n".join(L)
if BEGIN in text:
    a = text.index(BEGIN)
    b = text.index(END) + len(END)
    text = text[:a] + section + text[b:]
else:
    marker = "<!-- bench-modbus:begin"
    text = text.replace(marker, section + "\n\n" + marker, 1) if marker in text else text.rstrip("\n") + "\n\n" + section + "\n"
with open(doc, "w") as f:
    f.write(text)

try:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("oversampling_table.py: python3-matplotlib is missing: no plot written", file=sys.stderr)
    sys.exit(0)
x = list(range(len(olist)))
fig, (a1, a2) = plt.subplots(1, 2, figsize=(15, 4.5), gridspec_kw={"width_ratios": [1, 1.2]})
a1.bar(x, [runs[o]["fps"] for o in olist], color="#4477aa", label="icid")
a1.axhline(peer_fps, color="#cc6677", label=f"OpenCV peer {peer_fps:.2f}")
a1.axhline(2 * peer_fps, color="#cc6677", linestyle="--", label="target 2× peer")
a1.set_xticks(x, olist)
a1.set_xlabel("match.oversampling")
a1.set_ylabel("frames/s (2320×1728, 2 cores)")
a1.legend()
for pr in presets:
    a2.plot(x, [accs[o][pr]["ours"]["rmse_mm"] / accs[o][pr]["sgbm"]["rmse_mm"] for o in olist], marker="o", label=pr)
for r in repeats:
    a2.plot(x, [accs[o]["noise"][r]["ours_noise_mm"] / accs[o]["noise"][r]["sgbm_noise_mm"] for o in olist],
            marker="s", linestyle=":", label=f"{r} temporal noise")
a2.axhline(0.5, color="grey", linestyle="--", linewidth=0.8)
a2.axhline(1 / 3, color="grey", linestyle=":", linewidth=0.8)
a2.axhline(0.2, color="grey", linestyle="-.", linewidth=0.8)
a2.set_ylim(0, 1.2)  # photo-relief and the like go above: the table has them
a2.set_xticks(x, olist)
a2.set_xlabel("match.oversampling")
a2.set_ylabel("ours ÷ SGBM (RMSE; noise)")
a2.legend(fontsize=6, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: 33 lines
fig.tight_layout()
fig.savefig(png, dpi=110)
