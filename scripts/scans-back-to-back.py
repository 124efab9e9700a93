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
import os
import shutil
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cost_growth  # noqa: E402  (run(), proc_kb(), wait_ready(), wait_scan(), stop())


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
    log = os.path.join(a.work, "icid.log")
    proc = subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT)
    mib = lambda key: cost_growth.proc_kb(proc.pid, key) // 1024  # noqa: E731
    who = "scans-back-to-back.py"
    try:
        cost_growth.wait_ready(sock, a.bin, proc, who, log)
        print(f"{a.scan}, {a.scans} scans in one daemon; before the first: VmHWM {mib('VmHWM')} MiB", flush=True)
        print("| scan | status | s | VmHWM MiB | VmRSS MiB |\n|---:|---|---:|---:|---:|", flush=True)
        for i in range(1, a.scans + 1):
            cost_growth.run([os.path.join(a.bin, "ici-ctl"), "--socket", sock, "start"])
            sj = cost_growth.wait_scan(results, i, sock, a.bin, proc, who, log)
            print(f"| {i} | {sj['status']} | {sj['duration_s']:.2f} | {mib('VmHWM')} | {mib('VmRSS')} |", flush=True)
            if sj["status"] != "ok":
                sys.exit(f"{who}: scan {i} is {sj['status']}: {sj.get('fault')}")
    finally:
        cost_growth.stop(proc)


if __name__ == "__main__":
    main()
