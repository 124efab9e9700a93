#!/usr/bin/python3
"""Issue 6's cost-growth measurements, run by scripts/bench.sh (not a ctest):

1. frames/s of the whole pipeline (`icid --once`, a replayed ici-sim scan, default config) against frame size
   (0.5, 1, 2, 4 Mpixel: the full-resolution EI preset's sensor cropped about its centre, optics unchanged,
   so every pixel sees the same disparities) and against the number of lights (1, 4, 6 at 1 Mpixel);
2. icid's peak RSS after 1 000 and after 10 000 frames: the daemon on its simulated camera scanning back
   to back over the control socket, sampled from /proc after every scan.

Writes WORK/growth.json (the rows and the verdicts) and WORK/growth.md (the Markdown section of
docs/performance.md). usage: cost_growth.py BIN WORK [--frames N] [--full-scan-json P] [--rss-frames N]"""

import argparse
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

PRESET = "ei-pyramid-full"
FULL = (2320, 1728)
# A row is "linear in pixels" when its pixel rate (frames/s × Mpixel) is within this share of the median of
# the size rows; a light row when its frames/s is within it of the 4-light row at the same size.
LINEAR_TOLERANCE = 0.25
# "Peak RSS after 10 000 frames equals that after 1 000": equal up to this share plus RSS_SLACK_MIB.
RSS_TOLERANCE = 0.01
RSS_SLACK_MIB = 1.0


def crop(mpx):
    """Sensor size of about `mpx` Mpixel with the full sensor's aspect ratio, both sides multiples of 8."""
    s = math.sqrt(mpx * 1e6 / (FULL[0] * FULL[1]))
    return (max(8, round(FULL[0] * s / 8) * 8), max(8, round(FULL[1] * s / 8) * 8))


def matches_per_frame(baselines, frames, lights):
    """Pair matches a frame of this scan makes: every light's frames in turn (the sequence is round-robin,
    nothing dropped), each baseline b pairing n − b of a light's n frames, each pair matched in both
    directions (the default); a long scan tends to 2 × the number of baselines."""
    try:
        bs = [int(x) for x in baselines.strip("[]").split(",")]
    except ValueError:
        return float("nan")
    per_light = [frames // lights + (1 if i < frames % lights else 0) for i in range(lights)]
    return 2 * sum(max(0, n - b) for n in per_light for b in bs) / frames


def loadavg():
    return open("/proc/loadavg").read().split()[0]


def peak_kb(time_file):
    m = re.search(r"Maximum resident set size \(kbytes\): *(\d+)", open(time_file).read())
    return int(m.group(1)) if m else None


def run(cmd, **kw):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)
    if r.returncode != 0:
        sys.exit(f"cost_growth.py: {' '.join(cmd)} failed (exit {r.returncode}):\n{r.stdout[-3000:]}")
    return r.stdout


def replay(binary, work, name, scan_dir):
    """icid --once on a recorded scan, as fast as the pipeline takes it; returns its scan.json and peak RSS."""
    out = os.path.join(work, f"icid_{name}")
    shutil.rmtree(out, ignore_errors=True)
    before = loadavg()
    cmd = [f"{binary}/icid", "--once", "--set", "camera.driver=replay", "--set", f"camera.replay.path={scan_dir}",
           "--set", "camera.replay.realtime=false", "--set", f"output.dir={out}", "--set",
           f"control.socket={work}/growth.sock", "--set", "log.level=warn"]
    run(["/usr/bin/time", "-v", "-o", f"{out}.time"] + cmd)
    scans = [d for d in os.listdir(out) if os.path.exists(os.path.join(out, d, "scan.json"))]
    if len(scans) != 1:
        sys.exit(f"cost_growth.py: {out}: expected one scan, found {len(scans)}")
    sj = json.load(open(os.path.join(out, scans[0], "scan.json")))
    return sj, peak_kb(f"{out}.time"), f"{before} → {loadavg()}"


def pipeline_rows(binary, work, frames, full_scan_json):
    cases = [(0.5, 4), (1, 4), (2, 4), (4, 4), (1, 1), (1, 6)]
    rows = []
    for mpx, lights in cases:
        w, h = crop(mpx) if mpx < 4 else FULL
        name = f"{w}x{h}_{lights}"
        if (w, h) == FULL and lights == 4 and full_scan_json:
            # bench.sh has just replayed the full preset itself (same frames, same command): reuse that run.
            sj = json.load(open(full_scan_json))
            peak, load = None, "see the pipeline section"
        else:
            scan_dir = os.path.join(work, f"scan_{name}")
            shutil.rmtree(scan_dir, ignore_errors=True)
            print(f"== cost growth: {w}x{h}, {lights} light(s), {frames} frames", flush=True)
            run([f"{binary}/ici-sim", PRESET, scan_dir, "--frames", str(frames), "--quiet", "--set",
                 f"sensor.width={w}", "--set", f"sensor.height={h}", "--set", f"lights.count={lights}"])
            sj, peak, load = replay(binary, work, name, scan_dir)
            shutil.rmtree(scan_dir, ignore_errors=True)
        c = sj["counters"]
        fps = c["frames_acquired"] / sj["duration_s"] if sj["duration_s"] > 0 else float("nan")
        baselines = str(sj.get("summary", {}).get("baselines_frames", "?"))
        matches = matches_per_frame(baselines, c["frames_acquired"], lights)
        rows.append({"width": w, "height": h, "mpx": w * h / 1e6, "lights": lights, "status": sj["status"],
                     "frames": c["frames_acquired"], "dropped": c["frames_dropped"], "seconds": sj["duration_s"],
                     "fps": fps, "mpx_per_s": fps * w * h / 1e6, "peak_rss_mib": peak / 1024 if peak else None,
                     "load": load, "baselines": baselines, "matches_per_frame": matches})
    sizes = [r for r in rows if r["lights"] == 4]
    ref = statistics.median(r["mpx_per_s"] for r in sizes)
    for r in sizes:
        r["rel"] = r["mpx_per_s"] / ref
    base = next(r for r in sizes if r["width"] == crop(1)[0])
    for r in rows:
        if r["lights"] != 4:
            r["rel"] = r["fps"] / base["fps"]
    return rows, ref


def status(sock, binary):
    out = subprocess.run([f"{binary}/ici-ctl", "--socket", sock, "status"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    return json.loads(out.stdout) if out.returncode == 0 else None


def proc_kb(pid, key):
    m = re.search(rf"^{key}:\s+(\d+) kB", open(f"/proc/{pid}/status").read(), re.M)
    return int(m.group(1)) if m else None


def wait_ready(sock, binary, proc, who, log):
    """Until the daemon is idle with its camera open (the sim camera renders its scene's rasters first)."""
    deadline = time.time() + 120
    while True:
        st = status(sock, binary)
        if st and st.get("state") == "idle" and st.get("camera_connected"):
            return
        if proc.poll() is not None or time.time() > deadline:
            sys.exit(f"{who}: icid is not ready to scan (status {st}; see {log})")
        time.sleep(0.2)


def wait_scan(results, n, sock, binary, proc, who, log):
    """Until the n-th scan's scan.json exists under results and the daemon is idle again; its scan.json."""
    while True:
        done = [d for d in os.listdir(results) if os.path.exists(os.path.join(results, d, "scan.json"))]
        st = status(sock, binary)
        if len(done) >= n and st and st.get("state") == "idle":
            return json.load(open(os.path.join(results, max(done), "scan.json")))
        if proc.poll() is not None:
            sys.exit(f"{who}: icid exited during scan {n} (see {log})")
        time.sleep(0.2)


def stop(proc):
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()


def rss_run(binary, work, total, per_scan, width, height):
    """Back-to-back scans of `per_scan` frames until `total` frames; VmHWM/VmRSS after each scan."""
    out = os.path.join(work, "rss")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(f"{out}/results")
    sock = os.path.join(out, "icid.sock")
    cmd = [f"{binary}/icid", "--set", f"output.dir={out}/results", "--set", f"control.socket={sock}", "--set",
           "log.level=warn", "--set", "output.keep_tiles=false", "--set",
           f"camera.sim.overrides=[sensor.width={width},sensor.height={height},transport.frames={per_scan}]"]
    print(f"== cost growth: icid RSS over {total} frames ({per_scan} per scan, {width}x{height})", flush=True)
    log = os.path.join(out, "icid.log")
    proc = subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT)
    samples = []
    try:
        wait_ready(sock, binary, proc, "cost_growth.py", log)
        samples.append({"scans": 0, "frames": 0, "hwm_kb": proc_kb(proc.pid, "VmHWM"),
                        "rss_kb": proc_kb(proc.pid, "VmRSS")})
        frames = scans = 0
        t0 = time.time()
        while frames < total:
            wait_ready(sock, binary, proc, "cost_growth.py", log)
            run([f"{binary}/ici-ctl", "--socket", sock, "start"])
            scans += 1
            sj = wait_scan(f"{out}/results", scans, sock, binary, proc, "cost_growth.py", log)
            if sj["status"] != "ok":
                sys.exit(f"cost_growth.py: scan {sj['scan_id']} is {sj['status']}: {sj['fault']}")
            frames += sj["counters"]["frames_acquired"]
            samples.append({"scans": scans, "frames": frames, "hwm_kb": proc_kb(proc.pid, "VmHWM"),
                            "rss_kb": proc_kb(proc.pid, "VmRSS"), "seconds": time.time() - t0})
    finally:
        stop(proc)
    return samples


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("work")
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--full-scan-json", default="")
    ap.add_argument("--rss-frames", type=int, default=10000)
    ap.add_argument("--rss-per-scan", type=int, default=500)
    ap.add_argument("--rss-size", default="160x120")
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    rows, ref = pipeline_rows(a.bin, a.work, a.frames, a.full_scan_json)
    rw, rh = (int(x) for x in a.rss_size.split("x"))
    samples = rss_run(a.bin, a.work, a.rss_frames, a.rss_per_scan, rw, rh)
    early = next(s for s in samples if s["frames"] >= min(1000, a.rss_frames))
    late = samples[-1]
    growth = (late["hwm_kb"] - early["hwm_kb"]) / 1024
    rss_ok = late["hwm_kb"] / 1024 <= early["hwm_kb"] / 1024 * (1 + RSS_TOLERANCE) + RSS_SLACK_MIB
    sizes_ok = all(abs(r["rel"] - 1) <= LINEAR_TOLERANCE for r in rows if r["lights"] == 4)
    lights_ok = all(abs(r["rel"] - 1) <= LINEAR_TOLERANCE for r in rows if r["lights"] != 4)
    result = {"rows": rows, "ref_mpx_per_s": ref, "samples": samples, "rss_early": early, "rss_late": late,
              "rss_growth_mib": growth, "rss_ok": rss_ok, "sizes_ok": sizes_ok, "lights_ok": lights_ok,
              "frames": a.frames, "rss_size": a.rss_size, "rss_per_scan": a.rss_per_scan}
    json.dump(result, open(os.path.join(a.work, "growth.json"), "w"), indent=1)

    md = []
    o = md.append
    o("## Cost growth: frame size, lights, frames (`scripts/cost_growth.py`)")
    o("")
    o(f"Frame size and lights: `ici-sim {PRESET} DIR --frames {a.frames} --set sensor.width=W --set "
      "sensor.height=H --set lights.count=S`, the full sensor cropped about its centre with the optics unchanged "
      "(every pixel sees the disparities it has at full size), replayed by `icid --once` exactly as in the "
      "pipeline section (default config, replay not paced, nothing dropped). frames/s = frames ÷ scan duration "
      "(start → result written); pixel rate = frames/s × Mpixel. `relative`: for the 4-light rows the pixel "
      f"rate ÷ the median of the 4-light rows ({ref:.3f} Mpixel/s): linear in pixels is 1; for the 1- and "
      "6-light rows frames/s ÷ that of 4 lights at the same size (the target is 1: frames/s independent of the "
      f"number of lights). `linear` allows ±{LINEAR_TOLERANCE:.0%}. `baselines`: the same-light "
      "frame distances matched (result summary `baselines_frames`): each configured fraction of the field of "
      "view (`match.baselines_fov`) becomes a distinct number of same-light frames, so every row matches four "
      "baselines (docs/reconstruction.md). `matches/frame`: the pair matches this scan makes per frame "
      "(every baseline b pairs n − b of a light's n frames, both directions); a long scan tends to 8 whatever "
      "the size and the number of lights. The rows share one frame count, so that each light has enough "
      "frames for its largest baseline: with fewer, a row's rate measures how few pairs its short scan "
      "holds rather than what a frame costs. With 1 light the second matcher has no light of its own and "
      "matches the reverse directions (docs/daemon.md).")
    o("")
    o("| W×H | Mpixel | lights | status | frames | dropped | s | frames/s | Mpixel/s | relative | linear | "
      "baselines | matches/frame | peak RSS MiB | load avg |")
    o("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---|---|---:|---:|---|")
    for r in rows:
        peak = f"{r['peak_rss_mib']:.0f}" if r["peak_rss_mib"] else "see the pipeline section"
        o(f"| {r['width']}×{r['height']} | {r['mpx']:.2f} | {r['lights']} | {r['status']} | {r['frames']} | "
          f"{r['dropped']} | {r['seconds']:.2f} | {r['fps']:.3f} | {r['mpx_per_s']:.3f} | {r['rel']:.2f} | "
          f"{'yes' if abs(r['rel'] - 1) <= LINEAR_TOLERANCE else 'no'} | {r['baselines']} | "
          f"{r['matches_per_frame']:.2f} | {peak} | "
          f"{r['load']} |")
    o("")
    o(f"Frames: `icid` on its embedded config (sim camera rendering each frame on the fly, TGV, DDS on "
      f"loopback) with `camera.sim.overrides=[sensor.width={rw},sensor.height={rh},transport.frames="
      f"{a.rss_per_scan}]` and `output.keep_tiles=false`, scans started back to back with `ici-ctl start` "
      f"until {a.rss_frames} frames; after each scan (daemon idle, scan.json written) VmHWM (peak RSS) and "
      "VmRSS from /proc/PID/status. A small frame keeps 10 000 frames to minutes; one scan's assembled result "
      "is held in memory while it is written (DESIGN §3 is one map per scan), so the peak of one scan grows with "
      "its length, the daemon's across scans must not. Equal means within "
      f"{RSS_TOLERANCE:.0%} + {RSS_SLACK_MIB:.0f} MiB.")
    o("")
    o("| after | scans | frames | peak RSS (VmHWM) MiB | RSS now MiB | s |")
    o("|---|---:|---:|---:|---:|---:|")
    picks = [samples[0], early] + [s for s in samples if s["frames"] >= 5000][:1] + [late]
    seen = set()
    for s in picks:
        if s["scans"] in seen:
            continue
        seen.add(s["scans"])
        label = "start (idle)" if s["scans"] == 0 else f"{s['frames']} frames"
        o(f"| {label} | {s['scans']} | {s['frames']} | {s['hwm_kb'] / 1024:.1f} | {s['rss_kb'] / 1024:.1f} | "
          f"{s.get('seconds', 0):.0f} |")
    o("")
    o(f"Peak RSS after {late['frames']} frames − after {early['frames']}: {growth:+.1f} MiB "
      f"({'equal' if rss_ok else 'not equal'}).")
    o("")
    open(os.path.join(a.work, "growth.md"), "w").write("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
