#!/usr/bin/python3
"""The soak run behind scripts/soak.sh (docs/soak.md): icid on its simulated camera scanning back to back
over the control socket, a PLC (mbpoll) reading the input registers at 10 Hz and ici-sub assembling every
scan from DDS, for a duration or a number of scans. Samples icid's RSS, open file descriptors and threads
from /proc, checks every scan, and writes the numbers as Markdown. Exit 0 when nothing was violated, 1 when
something was (each violation is printed), 2 when the run could not be set up.

Run it through scripts/soak.sh, which puts it in a private network namespace with only lo up."""

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time

# What "flat" means (docs/soak.md): after the warm-up, the samples are cut into quarters; RSS is flat when
# the last quarter's median exceeds the first quarter's by at most RSS_TOLERANCE (relative) + RSS_SLACK_KB;
# file descriptors and threads are flat when the last quarter's minimum is no higher than the first's.
RSS_TOLERANCE = 0.05
RSS_SLACK_KB = 1024
WARMUP_SCANS = 2          # samples before the end of this many scans are the warm-up ...
WARMUP_FRACTION = 0.10    # ... or before this fraction of the run, whichever is later
MIN_JUDGED_SAMPLES = 8    # fewer samples after the warm-up: too short to judge flatness (reported, not failed)
INPUT_REGISTERS = 25      # input registers 0..24 (docs/modbus.md)


def now():
    return time.monotonic()


class Proc:
    """/proc readings of one process."""

    def __init__(self, pid):
        self.pid = pid

    def sample(self):
        rss = threads = None
        with open(f"/proc/{self.pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1])
                elif line.startswith("Threads:"):
                    threads = int(line.split()[1])
        fds = len(os.listdir(f"/proc/{self.pid}/fd"))
        return rss, fds, threads


class Control:
    """The control socket (docs/control.md): one request line, one JSON reply line."""

    def __init__(self, path):
        self.path = path

    def request(self, line, timeout=10.0):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(timeout)
        try:
            s.connect(self.path)
            s.sendall(line.encode() + b"\n")
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    raise ConnectionError(f"control socket {self.path}: closed before replying to '{line}'")
                buf += chunk
            return json.loads(buf)
        finally:
            s.close()


class Poller(threading.Thread):
    """Runs mbpoll and reads its output: one block per poll, a register line each, or an error line.
    After a timeout mbpoll (libmodbus) stays one reply behind (every later answer is the previous
    request's: "Invalid data"), so the poller does what a PLC does: it drops the connection and
    reconnects, i.e. restarts mbpoll. Timeouts, other errors and restarts are counted."""

    reg = re.compile(r"^\[(\d+)\]:\s+(-?\d+)")

    def __init__(self, cmd):
        super().__init__(daemon=True)
        self.cmd = cmd
        self.proc = None
        self.stopping = False
        self.polls = self.answers = self.errors = self.timeouts = self.restarts = 0
        self.error_lines = []
        self.values = {}
        self.current = {}
        self.last_answer = None
        self.max_gap = 0.0
        self.states = {}
        self.heartbeats = set()
        self.summary = [0, 0, 0]  # (transmitted, received, errors) as the mbpoll runs counted them
        self.summaries = 0
        self.lock = threading.Lock()

    def _close_block(self):
        if not self.current:
            return
        t = now()
        with self.lock:
            if len(self.current) == INPUT_REGISTERS:
                self.answers += 1
                self.values = dict(self.current)
                self.states[self.current.get(0)] = self.states.get(self.current.get(0), 0) + 1
                self.heartbeats.add(self.current.get(1))
                if self.last_answer is not None:
                    self.max_gap = max(self.max_gap, t - self.last_answer)
                self.last_answer = t
            else:
                self.errors += 1
                self.error_lines.append(f"short answer: {len(self.current)} of {INPUT_REGISTERS} registers")
        self.current = {}

    def stop(self):
        self.stopping = True
        p = self.proc
        if p and p.poll() is None:
            p.send_signal(signal.SIGINT)

    def run(self):
        while not self.stopping:
            self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                         bufsize=1)
            restart = False
            for raw in self.proc.stdout:
                line = raw.rstrip("\n")
                m = self.reg.match(line)
                if m:
                    self.current[int(m.group(1))] = int(m.group(2))
                    if len(self.current) == INPUT_REGISTERS:
                        self._close_block()
                    continue
                self._close_block()
                m = re.match(r"^(\d+) frames transmitted, (\d+) received, (\d+) errors", line)
                if m:  # mbpoll's own summary when it is stopped
                    for i in range(3):
                        self.summary[i] += int(m.group(i + 1))
                    self.summaries += 1
                    continue
                if line.startswith("-- Polling"):
                    with self.lock:
                        self.polls += 1
                elif "fail" in line.lower() or "error" in line.lower() or "timed out" in line.lower():
                    with self.lock:
                        self.errors += 1
                        if "timed out" in line.lower():
                            self.timeouts += 1
                        if len(self.error_lines) < 20:
                            self.error_lines.append(line)
                    if "timed out" in line.lower() and not self.stopping and not restart:
                        restart = True
                        self.proc.send_signal(signal.SIGINT)
            self._close_block()
            self.proc.wait()
            if restart and not self.stopping:
                self.restarts += 1
                time.sleep(0.1)
            else:
                break


class Subscriber(threading.Thread):
    """Reads ici-sub's lines: 'scan ID part P from S: ok, n/m tiles ...' per scan written."""

    line_re = re.compile(r"^scan (\S+) part (\d+) from (\S+): (\S+?),? (?:(\d+)/(\d+) tiles)?")

    def __init__(self, proc):
        super().__init__(daemon=True)
        self.proc = proc
        self.scans = {}
        self.ready = threading.Event()
        self.lines = []
        self.lock = threading.Lock()

    def run(self):
        for raw in self.proc.stdout:
            line = raw.rstrip("\n")
            with self.lock:
                if len(self.lines) < 10000:
                    self.lines.append(line)
            if line.startswith("ici-sub: domain"):
                self.ready.set()
            m = self.line_re.match(line)
            if m:
                with self.lock:
                    self.scans[m.group(1)] = {"status": m.group(4), "received": m.group(5), "expected": m.group(6),
                                              "line": line}


def median(xs):
    return statistics.median(xs) if xs else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=None, help="seconds of scanning (default 3600)")
    ap.add_argument("--scans", type=int, default=None, help="number of scans instead of a duration")
    ap.add_argument("--sample-s", type=float, default=10.0, help="seconds between /proc samples (default 10)")
    ap.add_argument("--work", default="out/soak", help="working directory (default out/soak; emptied first)")
    ap.add_argument("--doc", default="", help="also write the report here (scripts/soak.sh: docs/soak.md)")
    ap.add_argument("--bin", default="build/bin", help="where icid, ici-sub are (default build/bin)")
    ap.add_argument("--port", type=int, default=1502, help="Modbus TCP port (default 1502)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra icid --set overrides")
    a = ap.parse_args()
    if a.duration is not None and a.scans is not None:
        ap.error("--duration and --scans exclude each other")
    if a.scans is not None and a.scans < 1:
        ap.error(f"--scans: {a.scans} (expected >= 1)")
    if a.scans is None and a.duration is None:
        a.duration = 3600.0
    if a.duration is not None and a.duration <= 0:
        ap.error(f"--duration: {a.duration} (expected > 0 s)")
    root = os.getcwd()
    binary = {n: os.path.join(root, a.bin, n) for n in ("icid", "ici-sub")}
    for n, p in binary.items():
        if not os.access(p, os.X_OK):
            sys.exit(f"soak: {p}: not built (cmake --build build --target icid ici-sub)")
    if not shutil.which("mbpoll"):
        sys.exit("soak: mbpoll not installed (scripts/install-deps.sh)")
    work = os.path.abspath(a.work)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    violations = []
    procs = []

    def violation(text):
        violations.append(text)
        print(f"soak: VIOLATION: {text}", flush=True)

    def stop_all():
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()

    # ici-sub first, so it sees every scan's start.
    sub = subprocess.Popen([binary["ici-sub"], "--out", "sub", "--grace", "5"], cwd=work, stdout=subprocess.PIPE,
                           stderr=open(os.path.join(work, "sub.err"), "w"), text=True, bufsize=1)
    procs.append(sub)
    subr = Subscriber(sub)
    subr.start()
    if not subr.ready.wait(30):
        stop_all()
        sys.exit("soak: ici-sub did not come up in 30 s (see sub.err)")
    icid_args = [binary["icid"], "--set", "output.dir=results", "--set", "control.socket=icid.sock",
                 "--set", "log.level=warn", "--set", f"modbus.port={a.port}"]
    for s in a.set:
        icid_args += ["--set", s]
    icid_log = open(os.path.join(work, "icid.log"), "w")
    icid = subprocess.Popen(icid_args, cwd=work, stdout=icid_log, stderr=subprocess.STDOUT)
    procs.append(icid)
    ctl = Control(os.path.join(work, "icid.sock"))
    t_up = now()
    status = None
    while now() - t_up < 60:
        if icid.poll() is not None:
            break
        try:
            status = ctl.request("status")
            if status.get("state") == "idle" and status.get("camera_connected"):
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    if not status or status.get("state") != "idle" or not status.get("camera_connected"):
        stop_all()
        sys.exit(f"soak: icid did not reach idle with its camera connected in 60 s (last status {status}; see {work}/icid.log)")

    poller = Poller(["stdbuf", "-oL", "mbpoll", "-m", "tcp", "-p", str(a.port), "-a", "1", "-t", "3", "-0",
                     "-r", "0", "-c", str(INPUT_REGISTERS), "-l", "100", "-o", "1", "127.0.0.1"])
    poller.start()
    while poller.proc is None:
        time.sleep(0.05)

    pid = Proc(icid.pid)
    subproc = Proc(sub.pid)
    samples = []  # (t, rss_kb, fds, threads, sub_rss_kb, scans_done)
    scans = []    # per scan: dict
    stop_sampling = threading.Event()
    t0 = now()
    load_start = os.getloadavg()[0]

    def sampler():
        while True:
            try:
                r, f, th = pid.sample()
                sr = subproc.sample()[0]
                samples.append((now() - t0, r, f, th, sr, len(scans)))
            except (OSError, TypeError):
                pass
            if stop_sampling.wait(a.sample_s):
                return

    st = threading.Thread(target=sampler, daemon=True)
    st.start()

    part = 1000
    print(f"soak: icid pid {icid.pid}, ici-sub pid {sub.pid}, mbpoll pid {poller.proc.pid}; "
          + (f"{a.scans} scans" if a.scans else f"{a.duration:.0f} s"), flush=True)
    keep = []
    while True:
        elapsed = now() - t0
        if a.scans is not None and len(scans) >= a.scans:
            break
        if a.duration is not None and elapsed >= a.duration:
            break
        if icid.poll() is not None:
            violation(f"icid exited with status {icid.returncode} during the run")
            break
        part += 1
        ts = now()
        r = ctl.request(f"start {part}")
        if not r.get("ok"):
            violation(f"start {part}: refused: {r.get('error')}")
            time.sleep(1)
            if ctl.request("status").get("state") == "fault":
                ctl.request("reset")
            continue
        scan_id = ""
        deadline = ts + 600
        last = None
        while now() < deadline:
            last = ctl.request("status")
            scan_id = scan_id or last.get("scan_id", "")
            ls = last.get("last_scan") or {}
            if last.get("state") in ("idle", "fault") and scan_id and ls.get("scan_id") == scan_id:
                break
            time.sleep(0.2)
        else:
            violation(f"scan {scan_id or '?'} (part {part}) did not end in 600 s (status {last})")
            break
        rec = {"id": scan_id, "part": part, "seconds": now() - ts, "state": last.get("state")}
        if last.get("state") == "fault":
            violation(f"scan {scan_id}: daemon in fault: {last.get('fault')}")
            ctl.request("reset")
        d = os.path.join(work, "results", scan_id)
        try:
            sj = json.load(open(os.path.join(d, "scan.json")))
        except (OSError, ValueError) as e:
            violation(f"scan {scan_id}: daemon's scan.json: {e}")
            sj = {}
        c = sj.get("counters", {})
        rec.update(status=sj.get("status"), acquired=c.get("frames_acquired"), dropped=c.get("frames_dropped"),
                   matched=c.get("frames_matched"), tiles=c.get("tiles"))
        if sj and sj.get("status") != "ok":
            violation(f"scan {scan_id}: daemon status {sj.get('status')} ({sj.get('fault')})")
        if sj:
            if c.get("frames_acquired") != (c.get("frames_matched") or 0) + (c.get("frames_dropped") or 0):
                violation(f"scan {scan_id}: frames_acquired {c.get('frames_acquired')} != frames_matched "
                          f"{c.get('frames_matched')} + frames_dropped {c.get('frames_dropped')}")
            stages = {s["name"]: s for s in sj.get("stages", [])}
            for name in ("acquisition", "demux"):
                s = stages.get(name)
                if s and s["in"] != s["out"] + s["drops"]:
                    violation(f"scan {scan_id}: stage {name}: in {s['in']} != out {s['out']} + drops {s['drops']}")
            matchers = [s for n, s in stages.items() if n.startswith("matcher")]
            if stages.get("demux") and matchers and sum(s["in"] for s in matchers) != stages["demux"]["out"]:
                violation(f"scan {scan_id}: matchers took {sum(s['in'] for s in matchers)} frames, demux passed "
                          f"{stages['demux']['out']}")
            if not os.path.exists(os.path.join(d, "result.yaml")):
                violation(f"scan {scan_id}: the daemon wrote no result.yaml")
        # ici-sub's copy: its line, result.yaml ok, the same scan.json.
        tw = now()
        while now() - tw < 30 and scan_id not in subr.scans:
            time.sleep(0.1)
        s = subr.scans.get(scan_id)
        if not s:
            violation(f"scan {scan_id}: ici-sub wrote nothing within 30 s")
        else:
            rec["sub"] = s["status"]
            rec["sub_tiles"] = s["received"]
            if s["status"] != "ok" or s["received"] != s["expected"]:
                violation(f"scan {scan_id}: ici-sub: {s['line']}")
            elif str(c.get("tiles")) != s["received"]:
                violation(f"scan {scan_id}: daemon published {c.get('tiles')} tiles, ici-sub received {s['received']}")
            sd = os.path.join(work, "sub", scan_id)
            try:
                if open(os.path.join(sd, "scan.json")).read() != open(os.path.join(d, "scan.json")).read():
                    violation(f"scan {scan_id}: ici-sub's scan.json differs from the daemon's")
                if "status: ok" not in open(os.path.join(sd, "result.yaml")).read():
                    violation(f"scan {scan_id}: ici-sub's result.yaml is not ok")
            except OSError as e:
                violation(f"scan {scan_id}: ici-sub's result: {e}")
        scans.append(rec)
        print(f"soak: {now() - t0:7.0f} s  scan {len(scans)} {scan_id}: {rec.get('status')}, "
              f"{rec.get('acquired')} frames ({rec.get('dropped')} dropped), {rec.get('tiles')} tiles, "
              f"ici-sub {rec.get('sub')} {rec.get('sub_tiles')}, {rec['seconds']:.1f} s; "
              f"RSS {samples[-1][1] / 1024 if samples else 0:.1f} MiB", flush=True)
        # Results are ~90 MB a scan: keep the last two of each side only.
        keep.append(scan_id)
        while len(keep) > 2:
            old = keep.pop(0)
            shutil.rmtree(os.path.join(work, "results", old), ignore_errors=True)
            shutil.rmtree(os.path.join(work, "sub", old), ignore_errors=True)

    t_end = now() - t0
    load_end = os.getloadavg()[0]
    time.sleep(1.0)  # a last poll after the last scan
    stop_sampling.set()
    st.join()
    try:
        r, f, th = pid.sample()
        samples.append((now() - t0, r, f, th, subproc.sample()[0], len(scans)))
    except OSError:
        pass
    poller.stop()
    poller.join(timeout=15)
    health = {}
    final_status = {}
    try:
        health = ctl.request("health")
        final_status = ctl.request("status")
    except (OSError, ValueError) as e:
        violation(f"control socket at the end: {e}")
    poller.join(timeout=10)
    icid.send_signal(signal.SIGTERM)
    try:
        icid_rc = icid.wait(timeout=60)
    except subprocess.TimeoutExpired:
        icid.kill()
        icid_rc = "killed after 60 s"
    sub.send_signal(signal.SIGTERM)
    try:
        sub_rc = sub.wait(timeout=30)
    except subprocess.TimeoutExpired:
        sub.kill()
        sub_rc = "killed after 30 s"
    subr.join(timeout=10)
    if icid_rc != 0:
        violation(f"icid exit status at SIGTERM: {icid_rc}")
    if sub_rc != 0:
        violation(f"ici-sub exit status at SIGTERM: {sub_rc} (1: a scan it wrote was incomplete)")

    # Poller: every poll answered with all registers; the daemon's own count of scans on input 21-22.
    if poller.errors:
        violation(f"mbpoll: {poller.errors} polls not answered: {poller.error_lines[:5]}")
    if poller.summaries != poller.restarts + 1:
        violation(f"mbpoll: {poller.summaries} summaries from {poller.restarts + 1} runs (killed?)")
    elif poller.summary[1] != poller.summary[0] or poller.summary[2]:
        violation(f"mbpoll: {poller.summary[0]} requests, {poller.summary[1]} answers, {poller.summary[2]} errors")
    if poller.answers == 0:
        violation("mbpoll: no answer at all")
    regs = poller.values
    plc_scans = (regs.get(21, 0) << 16) | regs.get(22, 0) if regs else None
    if plc_scans is not None and plc_scans != len(scans):
        violation(f"Modbus input 21-22 (scans completed) is {plc_scans}, the soak ran {len(scans)} scans")

    # The daemon's own totals against the scans.
    if not scans:
        violation("no scan completed")
    dds_h = health.get("dds") or {}
    mb_h = health.get("modbus") or {}
    if final_status and final_status.get("failed_scans"):
        violation(f"the daemon counts {final_status.get('failed_scans')} failed scans")
    if final_status and final_status.get("scans") != len(scans):
        violation(f"the daemon counts {final_status.get('scans')} scans, the soak ran {len(scans)}")
    if dds_h and (dds_h.get("tiles_dropped") or dds_h.get("write_timeouts")):
        violation(f"DDS: {dds_h.get('tiles_dropped')} tiles dropped, {dds_h.get('write_timeouts')} write timeouts")
    if dds_h and dds_h.get("tiles_published") != sum(s.get("tiles") or 0 for s in scans):
        violation(f"DDS: {dds_h.get('tiles_published')} tiles published, the scans count "
                  f"{sum(s.get('tiles') or 0 for s in scans)}")
    if mb_h and sum((mb_h.get("exceptions") or {}).values()):
        violation(f"Modbus: exceptions {mb_h.get('exceptions')}")
    if mb_h and mb_h.get("requests", 0) < poller.answers:
        violation(f"Modbus: the server counts {mb_h.get('requests')} requests, mbpoll got {poller.answers} answers")

    # Flatness.
    warm_t = 0.0
    if len(scans) >= WARMUP_SCANS:
        warm_t = sum(s["seconds"] for s in scans[:WARMUP_SCANS])
    warm_t = max(warm_t, WARMUP_FRACTION * t_end)
    steady = [s for s in samples if s[0] >= warm_t]
    judged = len(steady) >= MIN_JUDGED_SAMPLES
    q = max(1, len(steady) // 4)
    first, lastq = steady[:q], steady[-q:]
    flat = {}
    if judged:
        r0, r1 = median([s[1] for s in first]), median([s[1] for s in lastq])
        flat["rss"] = (r0, r1, r1 <= r0 * (1 + RSS_TOLERANCE) + RSS_SLACK_KB)
        f0, f1 = min(s[2] for s in first), min(s[2] for s in lastq)
        flat["fds"] = (f0, f1, f1 <= f0)
        t0_, t1_ = min(s[3] for s in first), min(s[3] for s in lastq)
        flat["threads"] = (t0_, t1_, t1_ <= t0_)
        for k, (x, y, ok) in flat.items():
            if not ok:
                violation(f"{k} not flat: first quarter {x}, last quarter {y} (after {warm_t:.0f} s warm-up)")
    # RSS slope over the steady samples (least squares), MiB per hour.
    slope = None
    if judged:
        xs = [s[0] for s in steady]
        ys = [s[1] / 1024 for s in steady]
        mx, my = statistics.mean(xs), statistics.mean(ys)
        den = sum((x - mx) ** 2 for x in xs)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / den * 3600 if den else 0.0

    # Report.
    acq = sum(s.get("acquired") or 0 for s in scans)
    drp = sum(s.get("dropped") or 0 for s in scans)
    mat = sum(s.get("matched") or 0 for s in scans)
    tiles = sum(s.get("tiles") or 0 for s in scans)
    sub_ok = sum(1 for s in scans if s.get("sub") == "ok")
    d_ok = sum(1 for s in scans if s.get("status") == "ok")
    durs = [s["seconds"] for s in scans]
    mib = lambda kb: f"{kb / 1024:.1f} MiB" if kb is not None else "—"
    s_first, s_last = (samples[0], samples[-1]) if samples else ((0,) * 6, (0,) * 6)
    rate = poller.answers / t_end if t_end > 0 else 0
    cmd = "scripts/soak.sh " + (f"--scans {a.scans}" if a.scans else f"--duration {a.duration:.0f}") + \
        "".join(f" --set {s}" for s in a.set)
    L = []
    L += ["# Soak", "",
          "Generated by `scripts/soak.sh` (do not edit by hand). The soak is a command outside ctest: the daemon on "
          "the simulated camera of its embedded config scans back to back over the control socket while a PLC "
          "(`mbpoll`) reads input registers 0-24 every 100 ms and `ici-sub` assembles every scan from DDS, all "
          "inside a private network namespace (loopback only). The default run is **one hour** "
          "(`scripts/soak.sh`); `--duration S` or `--scans N` shortens it, `--set KEY=VALUE` changes the config.",
          "", "It fails (exit 1, each violation listed) when:", "",
          "- a scan is not `ok` in the daemon's scan.json or is incomplete in ici-sub (its line, `result.yaml` "
          "status, `scan.json` byte-identical to the daemon's, tiles received = tiles published);",
          "- a scan's counters disagree: `frames_acquired` != `frames_matched` + `frames_dropped`, a 1:1 stage "
          "(acquisition, demux) with `in` != `out` + `drops`, or the matchers taking other than what demux passed;",
          "- at the end, the daemon's totals disagree with the scans run (status `scans`, `failed_scans`; health "
          "`dds.tiles_published`, `dds.tiles_dropped`, `dds.write_timeouts`; Modbus exceptions; Modbus input "
          "21-22, scans completed, as the poller last read it);",
          "- mbpoll missed an answer (an error or a timeout, 1 s) or its own count shows a request unanswered "
          "(after a timeout the poller reconnects, as a PLC does: libmodbus would otherwise stay one reply behind);",
          f"- RSS, file descriptors or threads are not flat. icid is sampled from `/proc/PID` every "
          f"{a.sample_s:.0f} s; the warm-up (the first {WARMUP_SCANS} scans or the first "
          f"{WARMUP_FRACTION:.0%} of the run, whichever is longer) is left out and the rest cut into quarters. "
          f"**Flat** means: the last quarter's median RSS is at most {RSS_TOLERANCE:.0%} + {RSS_SLACK_KB // 1024} MiB "
          "above the first quarter's, and the last quarter's lowest fd and thread counts are no higher than "
          f"the first quarter's (the floor: a leak raises it; the soak's own control connection, open at a "
          f"sampling instant, only raises the peak). With fewer than {MIN_JUDGED_SAMPLES} samples after the warm-up flatness is "
          "reported as not judged.", "",
          f"Last run: {datetime.datetime.utcnow().strftime('%Y-%m-%d %H:%M')} UTC, `{cmd}`, on {platform.node()} "
          f"({os.cpu_count()} CPUs; the soak at nice {os.nice(0)}; 1-minute load average {load_start:.2f} at the first "
          f"scan, {load_end:.2f} after the last, icid's own threads included), embedded config/icid.yaml "
          f"(sim camera, scene ei-pyramid, TGV on, DDS on loopback){', with ' + ', '.join(a.set) if a.set else ''}.",
          "", "| quantity | value |", "| --- | --- |",
          f"| duration (scanning) | {t_end:.0f} s ({t_end / 60:.1f} min) |",
          f"| scans | {len(scans)} (daemon ok: {d_ok}; ici-sub ok and complete: {sub_ok}) |",
          f"| scan time (start to result) | median {median(durs) or 0:.1f} s, max {max(durs) if durs else 0:.1f} s |",
          f"| icid RSS at start (idle, before the first scan) | {mib(s_first[1])} |",
          f"| icid RSS at the end (idle, after the last scan) | {mib(s_last[1])} |",
          f"| icid RSS median, first / last quarter after warm-up | "
          + (f"{mib(flat['rss'][0])} / {mib(flat['rss'][1])}" if judged else "not judged (run too short)") + " |",
          f"| icid RSS peak | {mib(max(s[1] for s in samples)) if samples else '—'} |",
          f"| icid RSS trend after warm-up | {slope:+.2f} MiB/h |" if slope is not None else "| icid RSS trend | — |",
          f"| icid file descriptors start / end (lowest in the first / last quarter) | {s_first[2]} / {s_last[2]} ("
          + (f"{flat['fds'][0]} / {flat['fds'][1]}" if judged else "—") + ") |",
          f"| icid threads start / end (lowest in the first / last quarter) | {s_first[3]} / {s_last[3]} ("
          + (f"{flat['threads'][0]} / {flat['threads'][1]}" if judged else "—") + ") |",
          f"| ici-sub RSS start / end | {mib(s_first[4])} / {mib(s_last[4])} |",
          f"| frames acquired = matched + dropped | {acq} = {mat} + {drp} "
          f"({'consistent in every scan' if not any('frames_acquired' in v for v in violations) else 'VIOLATED'}) |",
          f"| tiles published by icid / received by ici-sub | {tiles} / "
          f"{sum(int(s.get('sub_tiles') or 0) for s in scans)} |",
          f"| daemon at the end (status) | state {final_status.get('state', '—')}, scans {final_status.get('scans', '—')}, "
          f"failed_scans {final_status.get('failed_scans', '—')}, commands accepted "
          f"{final_status.get('commands_accepted', '—')} / rejected {final_status.get('commands_rejected', '—')} |",
          f"| daemon health at the end | DDS tiles published {dds_h.get('tiles_published', '—')}, dropped "
          f"{dds_h.get('tiles_dropped', '—')}, write timeouts {dds_h.get('write_timeouts', '—')}; Modbus requests "
          f"{mb_h.get('requests', '—')}, exceptions {sum((mb_h.get('exceptions') or {}).values())}, clients accepted "
          f"{mb_h.get('clients_accepted', '—')}, timed out {mb_h.get('clients_timed_out', '—')} |",
          f"| Modbus input 21-22 (scans completed) at the end | {plc_scans} |",
          f"| PLC poller (mbpoll, input 0-24, every 100 ms, 1 s timeout) | mbpoll: "
          f"{poller.summary[0]} requests, {poller.summary[1]} answers, {poller.summary[2]} errors "
          f"({poller.timeouts} timeouts, {poller.restarts} reconnects); {poller.answers} complete answers read, "
          f"{poller.errors} missed, "
          f"{rate:.1f} answers/s; longest gap between two answers as read by the soak {poller.max_gap:.2f} s "
          "(client side, at the soak's nice level; a late server reply would be an mbpoll timeout error) |",
          f"| /proc samples | {len(samples)}, every {a.sample_s:.0f} s; warm-up {warm_t:.0f} s |",
          f"| violations | {len(violations)} |", ""]
    if violations:
        L += ["Violations:", ""] + [f"- {v}" for v in violations] + [""]
    L += ["Samples (seconds since the first scan, icid RSS, fds, threads, ici-sub RSS, scans done):", "", "```"]
    step = max(1, len(samples) // 40)
    for s in samples[::step] + ([samples[-1]] if samples and (len(samples) - 1) % step else []):
        L.append(f"{s[0]:7.0f} s  {s[1] / 1024:7.1f} MiB  {s[2]:4d} fds  {s[3]:3d} threads  "
                 f"sub {s[4] / 1024:6.1f} MiB  {s[5]:4d} scans")
    L += ["```", ""]
    text = "\n".join(L)
    open(os.path.join(work, "soak.md"), "w").write(text)
    if a.doc:
        open(os.path.join(root, a.doc), "w").write(text)
    print(text)
    with open(os.path.join(work, "samples.csv"), "w") as f:
        f.write("t_s,rss_kb,fds,threads,sub_rss_kb,scans\n")
        for s in samples:
            f.write(",".join(str(round(x, 1) if isinstance(x, float) else x) for x in s) + "\n")
    print(f"soak: {'FAILED, ' + str(len(violations)) + ' violation(s)' if violations else 'ok'}; "
          f"report {work}/soak.md{', ' + a.doc if a.doc else ''}")
    return 1 if violations else 0


if __name__ == "__main__":
    sys.exit(main())
