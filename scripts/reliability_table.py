#!/usr/bin/python3
"""Writes docs/reliability.md from what scripts/reliability.sh ran: the RELIABILITY lines of the fault
cases, scripts/fuzz.sh's per-target line and the soak's report (docs/soak.md, written by scripts/soak.py)."""
import argparse
import datetime
import os
import platform
import re
import sys

# The rows in table order (dicts keep insertion order): case name -> what the row is.
WHAT = {
    "camera-restart": "Camera killed mid-scan (SIGKILL of the fake GigE camera), then restarted",
    "camera-lost-idle": "Camera killed while the daemon is idle (no scan running), then restarted",
    "camera-silent": "Camera that never answers (fake camera SIGSTOPped): before a scan, and mid-scan",
    "camera-loss-1": "Packet loss 1 % on the GigE link (`arv-fake-gv-camera-0.8 -r 10`, no resends)",
    "camera-loss-5": "Packet loss 5 % (`-r 50`)",
    "camera-loss-20": "Packet loss 20 % (`-r 200`)",
    "camera-counter-jump": "Camera frame counter jumps 19 → 30 (sim camera, `transport.drop_list`)",
    "encoder-stopped": "Encoder server stopped mid-scan (stage controller SIGTERM)",
    "encoder-frozen": "Encoder frozen mid-scan: the same counts answered (SIGUSR1)",
    "encoder-backwards": "Encoder jumping backwards: the stage runs back mid-scan (SIGHUP)",
    "plc-flood": "PLC: 50 clients connect at once during a scan, a poller reads input 0–13 at 10 Hz",
    "plc-misbehave": "PLC: garbage, a silent client, half a request, commands in the wrong state",
    "plc-start-storm": "PLC: start storm, 100 start writes per second for 2 s during a scan",
    "dds-killed": "DDS subscriber killed (kill -9) mid-scan",
    "dds-slow": "DDS reader slower than the tile rate (1 s per tile, 1 tile deep)",
    "disk-output": "`output.dir` on a full file system (tmpfs)",
    "disk-record": "`record.dir` on a full file system (tmpfs)",
    "sigkill": "SIGKILL of the daemon mid-scan, then restart",
}
# The soak report's rows carried into this record, by the start of their quantity column.
SOAK_ROWS = ["duration (scanning)", "scans", "icid RSS at start", "icid RSS at the end", "icid RSS median", "icid RSS trend",
             "icid file descriptors", "icid threads", "frames acquired", "tiles published", "PLC poller", "violations"]

HOW_TO_READ = """\
How to read the columns:

- **detected, in**: camera and encoder cases: from the fault (kill, SIGSTOP, freeze, reversal; for
  packet loss the start of the scan) to state `fault` on the control socket; 0 where the fault is
  counted as it happens and nothing is latched (frames found missing by their counter); PLC cases: the
  longest time until the server closed a bad client or answered a refused command (0 where the refusal
  is immediate, at accept); disk cases: from the start command to state `fault`; SIGKILL: from the kill
  to the restarted daemon serving, with the interrupted scan already closed as failed (the daemon cannot
  see its own death: the next start-up does; docs/daemon.md, Interrupted scans). `no`: the daemon has
  nothing to detect (a dead DDS reader costs it nothing; the reader's lease runs out later).
- **reported on**: `modbus_input_0_3` state 3 and fault code in input 3; `modbus_input_8_9` frames
  dropped; `modbus_input_15_20` camera connected and the refused start's reason; `modbus_exception` the
  exception code in the answer; `modbus_input_18_20` refused writes and the last write's result;
  `status`/`health` `ici-ctl`; `log` the daemon's log; `scan.json`/`result.yaml` the scan's files;
  `dds_event` a failed ScanEvent and `dds_health` Health in state fault with the fault code, both as
  `ici-sub --events` received them (checked in the camera-restart and encoder rows; every other fault
  goes out on the same two topics, tested in the dds.* cases); `subscriber` the subscriber's own report.
- **data lost**: `none` means every file of every earlier scan is byte for byte the same after the
  fault, and the scan hit by the fault is marked failed, never left looking complete (a scan that ends
  ok under packet loss or a counter jump is ok with the frames that arrived, each with the light of its
  own counter; the missing ones are counted as dropped).
- **recovered, in**: the time until the line can run again; every case then also asserts that the
  next scan ends ok. Camera and encoder cases: from the fault's removal (camera restarted or SIGCONT,
  stage restarted or unfrozen) to `reset` and the next `start` accepted (camera-lost-idle: to the
  camera reconnected, no reset needed); packet loss: `no` where the next scan on the still lossy link
  failed too; disk cases: from freeing the space to `reset` and the next `start` accepted; SIGKILL: from
  the kill to the restarted daemon idle with its camera connected; PLC and DDS cases: the daemon never
  stopped serving (plc-flood: until a new client is served once the flood has gone).
"""


def fault_rows(log):
    rows = {}
    for line in open(log, errors="replace"):
        m = re.search(r"RELIABILITY (.*)$", line)
        if not m:
            continue
        head, _, note = m.group(1).partition(" note=")
        kv = dict(re.findall(r"(\w+)=(\S+)", head))
        kv["note"] = note.strip()
        rows[kv["case"]] = kv
    missing = [c for c in WHAT if c not in rows]
    if missing:
        sys.exit(f"reliability: no RELIABILITY line from {missing} in {log}")
    return rows


def fuzz_section(log, seconds):
    out = ["## Fuzzing", ""]
    if seconds == 0:
        return out + ["Not run by this regeneration (`--fuzz-seconds 0`); docs/fuzzing.md has the runs so far.", ""]
    found = re.findall(r"^(fuzz_\w+): (\S+) executions in (\d+) s, (\d+) crash\(es\)$", open(log).read(), re.M)
    out += [f"`scripts/fuzz.sh {seconds}` (libFuzzer, ASan + UBSan, each target from its seed corpus in "
            "tests/fuzz/corpus/, one after the other); what each target feeds, the findings so far and how a "
            "finding becomes a regression test: docs/fuzzing.md.", "",
            "| target | seconds | executions | executions/s | crashes found |", "| --- | ---: | ---: | ---: | ---: |"]
    for name, execs, secs, crashes in found:
        rate = f"{int(execs) / int(secs):.0f}" if execs.isdigit() and int(secs) else "—"
        out.append(f"| `{name}` | {secs} | {execs} | {rate} | {crashes} |")
    if not found:
        out.append("| (scripts/fuzz.sh printed no result: see build/reliability-fuzz.log) | | | | |")
    return out + [""]


def soak_section(doc, ran):
    out = ["## Soak", ""]
    if not os.path.exists(doc):
        return out + [f"No soak on record ({doc} is missing): run `scripts/soak.sh`.", ""]
    text = open(doc).read()
    last = re.search(r"^Last run: (.*)$", text, re.M)
    how = (f"run by this regeneration (`scripts/soak.sh --duration {ran}`)" if ran
           else "not run by this regeneration (`--soak-seconds 0`): the last soak's numbers, from docs/soak.md")
    out += [f"The daemon on the simulated camera, scanning back to back with a PLC polling at 10 Hz and a DDS "
            f"subscriber; {how}. Last soak: {last.group(1).rstrip('.') if last else 'unknown'}. What each check means, "
            "every violation and the /proc samples: docs/soak.md.", "",
            "| quantity | value |", "| --- | --- |"]
    rows = re.findall(r"^\| (.+?) \| (.+) \|$", text, re.M)
    for want in SOAK_ROWS:
        for q, v in rows:
            if q.startswith(want):
                out.append(f"| {q} | {v} |")
                break
    viol = re.search(r"^Violations:\n\n((?:- .*\n)+)", text, re.M)
    if viol:
        out += ["", "Violations of that soak:", "", viol.group(1).rstrip()]
    return out + [""]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--faults", required=True)
    ap.add_argument("--fuzz", required=True)
    ap.add_argument("--fuzz-seconds", type=int, required=True)
    ap.add_argument("--soak-doc", required=True)
    ap.add_argument("--soak-ran", type=int, required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    rows = fault_rows(a.faults)

    def s(v):
        return "—" if v in (None, "", "None") else f"{float(v):.3f} s"

    def chans(v):
        return "—" if v in (None, "", "none") else v.replace(",", ", ")

    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Reliability: fault injection, fuzzing, soak",
        "",
        "Generated by `scripts/reliability.sh` (do not edit by hand). One command regenerates all of it:",
        "`scripts/build.sh && sudo scripts/reliability.sh` (root: the disk cases mount tmpfs in a private",
        "mount namespace; `--fuzz-seconds N`, default 60 per target; `--soak-seconds N`, default 3600, 0 to",
        "keep the last soak's numbers). The sanitizer runs are in docs/sanitizers.md (`scripts/sanitize.sh`).",
        "",
        "## Fault injection",
        "",
        "The `fault` ctest cases (tests/integration/faults_case.sh; the DDS rows: dds_case.sh slow-killed), run",
        "inside `unshare --net`, tabulated from the `RELIABILITY` line each case prints. Every row is also an",
        "assertion in its case: what the line sees (Modbus registers and exceptions, `ici-ctl status`/`health`,",
        "the log, scan.json, DDS ScanEvent and Health as `ici-sub --events` receives them) and what is kept (the",
        "files of earlier scans, compared by SHA-256 before and after). The times are single measurements on a",
        "shared, noisy machine, for orientation only; no test asserts them.",
        "",
        f"Last run: {now}, {platform.machine()}, {os.cpu_count()} CPUs, cases run one at a time.",
        "",
        "| fault case | detected | in | reported on | data lost | recovered | in | notes |",
        "| --- | --- | ---: | --- | --- | --- | ---: | --- |",
    ]
    for c in WHAT:
        r = rows[c]
        lines.append(f"| {WHAT[c]} | {r['detected']} | {s(r.get('detected_s'))} | {chans(r.get('channels'))} | "
                     f"{r['lost']} | {r['recovered']} | {s(r.get('recovered_s'))} | {r['note']} |")
    lines += ["", HOW_TO_READ]
    lines += fuzz_section(a.fuzz, a.fuzz_seconds)
    lines += soak_section(a.soak_doc, a.soak_ran)
    open(a.out, "w").write("\n".join(lines))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
