#!/usr/bin/python3
"""Misbehaving PLCs against a running icid (raw Modbus TCP frames, no library between the test and the wire).

usage: faults_plc.py PORT flood N          N clients connect at once while a poller reads input 0..13 at 10 Hz
       faults_plc.py PORT misbehave        garbage, a silent client, commands in the wrong state, with the poller
       faults_plc.py PORT storm RATE SECS  start (holding 0 = 1) written RATE times a second for SECS seconds

Prints one JSON object (the counts and times the shell case asserts on and reports).
"""
import json
import socket
import struct
import sys
import threading
import time

HOST = "127.0.0.1"


class Client:
    def __init__(self, port, timeout=2.0):
        self.s = socket.create_connection((HOST, port), timeout=timeout)
        self.s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.tid = 0

    def request(self, pdu):
        """Sends one PDU; returns the response PDU, or raises ConnectionError (closed) / socket.timeout."""
        self.tid = (self.tid + 1) & 0xFFFF
        self.s.sendall(struct.pack(">HHHB", self.tid, 0, len(pdu) + 1, 1) + pdu)
        head = self.recv_exact(7)
        tid, pid, length, _unit = struct.unpack(">HHHB", head)
        body = self.recv_exact(length - 1)
        if tid != self.tid or pid != 0:
            raise ValueError(f"response tid {tid} pid {pid}, expected {self.tid} 0")
        return body

    def recv_exact(self, n):
        out = b""
        while len(out) < n:
            chunk = self.s.recv(n - len(out))
            if not chunk:
                raise ConnectionError("closed by the server")
            out += chunk
        return out

    def read_input(self, addr, count):
        r = self.request(struct.pack(">BHH", 4, addr, count))
        if r[0] & 0x80:
            return ("exception", r[1])
        return ("ok", list(struct.unpack(f">{count}H", r[2:2 + 2 * count])))

    def write_holding(self, addr, value):
        r = self.request(struct.pack(">BHH", 6, addr, value))
        return ("exception", r[1]) if r[0] & 0x80 else ("ok", None)

    def close(self):
        self.s.close()


class Poller(threading.Thread):
    """A well-behaved PLC: reads the 14 DESIGN registers every 100 ms, each answer within its 1 s time-out."""

    def __init__(self, port):
        super().__init__(daemon=True)
        self.c = Client(port, timeout=1.0)
        self.answers, self.errors, self.worst_s = 0, [], 0.0
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            t0 = time.monotonic()
            try:
                kind, _ = self.c.read_input(0, 14)
                if kind != "ok":
                    self.errors.append(kind)
                self.answers += 1
            except Exception as e:  # noqa: BLE001 (any failure disturbs the poller)
                self.errors.append(repr(e))
                return
            self.worst_s = max(self.worst_s, time.monotonic() - t0)
            self.stop.wait(0.1)

    def finish(self):
        self.stop.set()
        self.join(3)
        self.c.close()
        return {"answers": self.answers, "errors": self.errors, "worst_s": round(self.worst_s, 4)}


def wait_closed(sock, limit_s):
    """Seconds until the server closes `sock` (EOF or reset), None when it stays open for limit_s."""
    t0 = time.monotonic()
    sock.settimeout(limit_s)
    try:
        while True:
            if not sock.recv(4096):
                break
    except (ConnectionError, OSError) as e:
        if isinstance(e, socket.timeout):
            return None
    return round(time.monotonic() - t0, 4)


def flood(port, n):
    poller = Poller(port)
    poller.start()
    time.sleep(0.3)
    clients = [Client(port, timeout=5.0) for _ in range(n)]  # every connect completes before any request
    answered, closed, other = 0, 0, []
    for c in clients:
        try:
            kind, _ = c.read_input(0, 14)
            answered += kind == "ok"
        except (ConnectionError, OSError) as e:
            if isinstance(e, socket.timeout):
                other.append("timeout")
            else:
                closed += 1
    time.sleep(0.5)  # the poller keeps reading while all of them are held open
    for c in clients:
        c.close()
    # Recovery: once the flood is gone, a new client is served again.
    t0 = time.monotonic()
    recovered_s = None
    while time.monotonic() - t0 < 10:
        try:
            c = Client(port)
            if c.read_input(0, 1)[0] == "ok":
                recovered_s = round(time.monotonic() - t0, 4)
                c.close()
                break
            c.close()
        except (ConnectionError, OSError):
            time.sleep(0.05)
    return {"clients": n, "answered": answered, "closed": closed, "other": other,
            "recovered_s": recovered_s, "poller": poller.finish()}


def misbehave(port):
    poller = Poller(port)
    poller.start()
    time.sleep(0.3)
    out = {}
    first = Client(port)
    state0 = first.read_input(0, 3)[1]  # state, heartbeat, accepted commands
    first.close()
    # Garbage: protocol id != 0 and an impossible length; the server closes the connection at once.
    g = socket.create_connection((HOST, port), timeout=2)
    g.sendall(bytes.fromhex("0001 beef ffff 01") + bytes(range(256)) * 2)
    out["garbage_closed_s"] = wait_closed(g, 5)
    g.close()
    # Silent: connects and never speaks; closed after modbus.client_timeout_s.
    s = socket.create_connection((HOST, port), timeout=2)
    out["silent_closed_s"] = wait_closed(s, 10)
    s.close()
    # Half a request, then silence: closed after modbus.request_timeout_ms, never executed.
    h = socket.create_connection((HOST, port), timeout=2)
    h.sendall(struct.pack(">HHHB", 1, 0, 6, 1) + b"\x06\x00")  # FC 6 to holding 0, value missing
    out["half_request_closed_s"] = wait_closed(h, 10)
    h.close()
    # Commands that do not fit the state (idle): answered 04 and nothing executed; bad values 03; bad address 02.
    # (A new connection: the first would have passed modbus.client_timeout_s by now.)
    before = Client(port)
    w = {}
    t0 = time.monotonic()
    w["stop_idle"] = before.write_holding(0, 2)
    w["abort_idle"] = before.write_holding(0, 3)
    w["reset_idle"] = before.write_holding(0, 4)
    w["command_9"] = before.write_holding(0, 9)
    w["holding_7"] = before.write_holding(7, 1)
    w["fc_1"] = list(before.request(struct.pack(">BHH", 1, 0, 1)))
    out["wrong_state_answer_s"] = round((time.monotonic() - t0) / 6, 5)
    out["writes"] = w
    state1 = before.read_input(0, 3)[1]
    out["state_before"], out["accepted_before"] = state0[0], state0[2]
    out["state_after"], out["accepted_after"] = state1[0], state1[2]
    out["refused_writes"] = before.read_input(18, 3)[1]  # 18-19 refused, 20 last write result
    before.close()
    out["poller"] = poller.finish()
    return out


def storm(port, rate, secs):
    c = Client(port)
    accepted0 = c.read_input(2, 1)[1][0]
    results, worst_s = {"ok": 0}, 0.0
    period = 1.0 / rate
    t_start = time.monotonic()
    for i in range(int(rate * secs)):
        # Paced on the schedule, not on the answers: a slow answer does not slow the storm.
        delay = t_start + i * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t0 = time.monotonic()
        kind, code = c.write_holding(0, 1)
        worst_s = max(worst_s, time.monotonic() - t0)
        key = "ok" if kind == "ok" else f"exception_{code:02d}"
        results[key] = results.get(key, 0) + 1
    elapsed = time.monotonic() - t_start
    regs = c.read_input(0, 24)[1]
    c.close()
    return {"writes": int(rate * secs), "elapsed_s": round(elapsed, 3), "results": results,
            "worst_answer_s": round(worst_s, 4), "state": regs[0], "accepted": (regs[2] - accepted0) & 0xFFFF,
            "refused_writes": (regs[18] << 16) | regs[19], "last_write_result": regs[20]}


def main():
    port, mode = int(sys.argv[1]), sys.argv[2]
    if mode == "flood":
        r = flood(port, int(sys.argv[3]))
    elif mode == "misbehave":
        r = misbehave(port)
    elif mode == "storm":
        r = storm(port, float(sys.argv[3]), float(sys.argv[4]))
    else:
        sys.exit(f"unknown mode {mode}")
    print(json.dumps(r))


if __name__ == "__main__":
    main()
