#!/usr/bin/env python3
"""One daemon, one recorded scan replayed N times back to back: each scan's duration and the daemon's memory
after it (docs/daemon.md, "Peak memory is flat").

  scripts/scans-back-to-back.py BIN SCAN [--scans N] [--work DIR]

BIN is the build's bin directory (icid and ici-ctl), SCAN an ici-scan/1 directory (e.g. from
`ici-sim ei-pyramid-full SCAN --frames 64 --png-compression 0`). The daemon replays SCAN as fast as it takes
it (`camera.replay.realtime=false`, `output.keep_tiles=false`); the script starts each scan with
`ici-ctl start`, waits for its scan.json and the daemon idle again, and prints the scan's status and
duration with VmHWM (peak RSS so far) and VmRSS from /proc/PID/status. Exits non-zero when a scan is not
ok. Run it where the control socket may be made (WORK, default /tmp/scans-back-to-back).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cost_growth  # noqa: E402  (status(), run(), proc_kb())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("scan")
    ap.add_argument("--scans", type=int, default=4)
    ap.add_argument("--work", default="/tmp/scans-back-to-back")
    a = ap.parse_args()
    shutil.rmtree(a.work, ignore_errors=True)
    results = os.path.join(a.work, "results")
    os.makedirs(results)
    sock = os.path.join(a.work, "icid.sock")
    cmd = [os.path.join(a.bin, "icid"), "--set", f"output.dir={results}", "--set", f"control.socket={sock}",
           "--set", "log.level=warn", "--set", "output.keep_tiles=false", "--set", "camera.driver=replay",
           "--set", f"camera.replay.path={os.path.abspath(a.scan)}", "--set", "camera.replay.realtime=false"]
    log = open(os.path.join(a.work, "icid.log"), "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    mib = lambda key: cost_growth.proc_kb(proc.pid, key) // 1024  # noqa: E731

    def idle():
        deadline = time.time() + 120
        while True:
            st = cost_growth.status(sock, a.bin)
            if st and st.get("state") == "idle" and st.get("camera_connected"):
                return
            if proc.poll() is not None or time.time() > deadline:
                sys.exit(f"scans-back-to-back.py: icid is not ready to scan (status {st}; see {a.work}/icid.log)")
            time.sleep(0.2)

    try:
        idle()
        print(f"{a.scan}, {a.scans} scans in one daemon; before the first: VmHWM {mib('VmHWM')} MiB", flush=True)
        print("| scan | status | s | VmHWM MiB | VmRSS MiB |\n|---:|---|---:|---:|---:|", flush=True)
        for i in range(1, a.scans + 1):
            cost_growth.run([os.path.join(a.bin, "ici-ctl"), "--socket", sock, "start"])
            while True:
                done = [d for d in os.listdir(results) if os.path.exists(os.path.join(results, d, "scan.json"))]
                st = cost_growth.status(sock, a.bin)
                if len(done) >= i and st and st.get("state") == "idle":
                    break
                if proc.poll() is not None:
                    sys.exit(f"scans-back-to-back.py: icid exited during scan {i} (see {a.work}/icid.log)")
                time.sleep(0.2)
            sj = json.load(open(os.path.join(results, max(done), "scan.json")))
            print(f"| {i} | {sj['status']} | {sj['duration_s']:.2f} | {mib('VmHWM')} | {mib('VmRSS')} |", flush=True)
            if sj["status"] != "ok":
                sys.exit(f"scans-back-to-back.py: scan {i} is {sj['status']}: {sj.get('fault')}")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


if __name__ == "__main__":
    main()
