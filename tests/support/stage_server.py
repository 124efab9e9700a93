#!/usr/bin/python3
"""A stage controller for the encoder tests: a Modbus TCP server (pymodbus 3.0) whose int32 position
register (high word first, holding or input table) follows a motion profile, computed at the moment each
request is answered. A sampler thread writes the true (CLOCK_MONOTONIC ns, position mm) trace to a file
at --trace-hz, independently of the requests, so the client's interpolation is compared with the truth
at times of neither side's choosing.

Profiles: const:SPEED (mm/s), varying (50 + 40 sin(2 pi 2 t) mm/s), vary:SPEED:AMPL:HZ
(SPEED (1 + AMPL sin(2 pi HZ t)) mm/s), wrap:SPEED[:SECONDS] (starts
SECONDS of travel, default 0.1, below the int32 limit, so the counter overflows during the run). The profile's t = 0 is --t0-ns, or with
--t0-ns -1 the first request (so a wrap happens after the client has seen the counter below the limit,
however long Python took to start); the trace starts there too. SIGUSR1 freezes the register (the same
counts keep being answered while the truth moves on); SIGUSR2 unfreezes. SIGHUP reverses the stage: from
that moment the position runs back along the path it came (p(t) = p(2 t_r - t)), the trace with it.

Run with Debian's /usr/bin/python3 (python3-pymodbus)."""

import argparse
import asyncio
import math
import os
import signal
import sys
import threading
import time
import types

# pymodbus 3.0's server module imports pyserial for its serial server at import time; Debian installs
# python3-serial only as a suggestion. The TCP server needs none of it, so stand-ins suffice.
for _name in ("serial", "serial_asyncio"):
    if _name not in sys.modules:
        try:
            __import__(_name)
        except ImportError:
            _stub = types.ModuleType(_name)
            _stub.create_serial_connection = None
            sys.modules[_name] = _stub

from pymodbus.datastore import ModbusSequentialDataBlock, ModbusServerContext, ModbusSlaveContext
from pymodbus.server import StartAsyncTcpServer


def make_profile(spec, counts_per_mm):
    kind, _, arg = spec.partition(":")
    if kind == "const":
        v = float(arg)
        return lambda t: v * t
    if kind == "varying":
        return lambda t: 50.0 * t - 40.0 / (4.0 * math.pi) * math.cos(4.0 * math.pi * t) + 40.0 / (4.0 * math.pi)
    if kind == "vary":  # vary:SPEED:AMPL:HZ  v(t) = SPEED (1 + AMPL sin(2 pi HZ t))
        v, amp, hz = (float(x) for x in arg.split(":"))
        w = 2.0 * math.pi * hz
        return lambda t: v * t + v * amp / w * (1.0 - math.cos(w * t))
    if kind == "wrap":  # wrap:SPEED[:SECONDS]  the int32 limit SECONDS (default 0.1) after t = 0
        parts = arg.split(":")
        v = float(parts[0])
        lead = float(parts[1]) if len(parts) > 1 else 0.100
        start = (2**31 - 1) / counts_per_mm - v * lead
        return lambda t: start + v * t
    raise SystemExit("unknown profile " + spec)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--unit", type=int, default=1)
    ap.add_argument("--table", choices=["holding", "input"], default="holding")
    ap.add_argument("--address", type=int, default=0)
    ap.add_argument("--counts-per-mm", type=float, default=1000.0)
    ap.add_argument("--profile", default="const:10")
    ap.add_argument("--trace", required=True)
    ap.add_argument("--trace-hz", type=float, default=2000.0)
    ap.add_argument("--t0-ns", type=int, default=0, help="profile origin (CLOCK_MONOTONIC ns); 0 = now")
    ap.add_argument("--start-mm", type=float, default=0.0, help="position at the profile's t = 0")
    a = ap.parse_args()

    base = make_profile(a.profile, a.counts_per_mm)
    state = {"frozen": None, "t0": None if a.t0_ns == -1 else (a.t0_ns or time.monotonic_ns()), "reverse_t": None}

    def profile(t):
        tr = state["reverse_t"]
        return a.start_mm + base(t if tr is None or t <= tr else 2.0 * tr - t)

    def counts_now():
        if state["t0"] is None:
            state["t0"] = time.monotonic_ns()
        t = (time.monotonic_ns() - state["t0"]) * 1e-9
        return int(round(profile(t) * a.counts_per_mm)) & 0xFFFFFFFF

    class PositionBlock(ModbusSequentialDataBlock):
        def getValues(self, address, count=1):
            c = state["frozen"] if state["frozen"] is not None else counts_now()
            regs = [(c >> 16) & 0xFFFF, c & 0xFFFF]
            out = []
            for i in range(address, address + count):
                k = i - a.address
                out.append(regs[k] if 0 <= k < 2 else 0)
            return out

    block = PositionBlock(0, [0] * (a.address + 16))
    other = ModbusSequentialDataBlock(0, [0] * 16)
    kw = {"hr": block, "ir": other} if a.table == "holding" else {"hr": other, "ir": block}
    slave = ModbusSlaveContext(zero_mode=True, **kw)
    context = ModbusServerContext(slaves={a.unit: slave}, single=False)

    stop = threading.Event()

    def sampler():
        period = 1.0 / a.trace_hz
        with open(a.trace, "w", buffering=1 << 16) as f:
            nxt = time.monotonic()
            while not stop.is_set():
                tn = time.monotonic_ns()
                t0 = state["t0"]
                if t0 is not None:
                    f.write("%d %.9f\n" % (tn, profile((tn - t0) * 1e-9)))
                nxt += period
                d = nxt - time.monotonic()
                if d > 0:
                    time.sleep(d)
                else:
                    nxt = time.monotonic()
            f.flush()

    th = threading.Thread(target=sampler, daemon=True)
    th.start()

    def freeze(*_):
        state["frozen"] = counts_now()

    def unfreeze(*_):
        state["frozen"] = None

    def reverse(*_):
        if state["t0"] is not None and state["reverse_t"] is None:
            state["reverse_t"] = (time.monotonic_ns() - state["t0"]) * 1e-9

    signal.signal(signal.SIGUSR1, freeze)
    signal.signal(signal.SIGUSR2, unfreeze)
    signal.signal(signal.SIGHUP, reverse)

    def terminate(*_):
        stop.set()
        th.join()
        os._exit(0)  # asyncio.run would swallow SystemExit raised in a signal handler

    signal.signal(signal.SIGTERM, terminate)
    asyncio.run(StartAsyncTcpServer(context=context, address=(a.host, a.port), allow_reuse_address=True))


if __name__ == "__main__":
    main()
