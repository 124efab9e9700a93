#!/usr/bin/env python3
"""Per-thread CPU of a command over time: where the cores go during one scan (docs/profiling.md).

  scripts/thread-cpu.py [--every S] -- COMMAND [ARGS...]
e.g. scripts/thread-cpu.py -- build/bin/icid --once --set camera.driver=replay --set camera.replay.path=DIR ...

Samples /proc/PID/task/*/stat every S seconds (default 0.5) until the command exits, then prints one row per
second of run time with each thread name's CPU use in cores (threads of one name are summed; names that used
under 0.05 s left out), and the total CPU seconds per thread name. Linux only; reads /proc, changes nothing.
"""
import os
import subprocess
import sys
import time


def sample(pid):
    per = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{t}/comm") as f:
                comm = f.read().strip()
            with open(f"/proc/{pid}/task/{t}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            per[comm] = per.get(comm, 0) + int(fields[11]) + int(fields[12])  # utime + stime, ticks
        except OSError:
            pass
    return per


def main():
    args = sys.argv[1:]
    every = 0.5
    if args[:1] == ["--every"]:
        every, args = float(args[1]), args[2:]
    if args[:1] == ["--"]:
        args = args[1:]
    if not args:
        sys.exit(__doc__)
    hz = os.sysconf("SC_CLK_TCK")
    proc = subprocess.Popen(args)
    t0 = time.monotonic()
    series = []
    while proc.poll() is None:
        try:
            series.append((time.monotonic() - t0, sample(proc.pid)))
        except OSError:
            break
        time.sleep(every)
    last = series[-1][1] if series else {}
    # Threads that used at least 0.05 s, busiest first.
    names = sorted((n for n in last if last[n] >= 0.05 * hz), key=lambda n: -last[n])
    print("t_s " + " ".join(f"{n:>13s}" for n in names))
    step = max(1, round(1.0 / every))
    for i in range(step, len(series), step):
        (t, a), (tp, b) = series[i], series[i - step]
        print(f"{t:4.1f}" + "".join(f" {(a.get(n, 0) - b.get(n, 0)) / hz / (t - tp):13.2f}" for n in names))
    if series:
        print("CPU s " + " ".join(f"{n}={series[-1][1].get(n, 0) / hz:.2f}" for n in names))
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
