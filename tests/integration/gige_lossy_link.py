#!/usr/bin/env python3
"""A lossy GigE Vision link between a camera and its host, as a process (the kernel here has no
sch_netem, so `tc qdisc ... netem loss 5%` is not available). The host opens the camera at LISTEN (port
3956); every GVCP datagram is relayed to the camera at CAMERA:3956 and its answers back. The stream
destination the host writes (registers SCDA 0x0d18 and SCP0 port 0x0d00) is rewritten to this relay,
which forwards each GVSP packet to the host and drops a share LOSS of them, at random (seeded).

The camera side of packet resend: arv-fake-gv-camera-0.8 (Aravis 0.8.26) ignores PACKETRESEND_CMD (later
Aravis versions answer it), so the relay keeps the last packets the camera sent, as a camera keeps them
in its frame memory, and answers a host's resend request with those packets, over the same lossy link
(each resent packet is dropped with the same probability). A host that asks for no resends sees the
plain lossy link.

Counts go to STATS (JSON) every half second and at exit.
usage: gige_lossy_link.py CAMERA LISTEN LOSS SEED STATS"""
import json
import os
import random
import selectors
import signal
import socket
import struct
import sys
import time
from collections import OrderedDict

GVCP_PORT = 3956
CMD_WRITEREG = 0x0082
CMD_RESEND = 0x0040
REG_SCP0_PORT = 0x0D00
REG_SCDA0 = 0x0D18
KEEP_PACKETS = 50000  # about 20 frames of 256x256 in default-sized packets


def main():
    camera, listen, loss, seed, stats_path = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
    rng = random.Random(seed)
    sel = selectors.DefaultSelector()
    control = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the host's side of GVCP
    control.bind((listen, GVCP_PORT))
    stream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # GVSP from the camera, and to the host
    stream.bind((listen, 0))
    stream.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sel.register(control, selectors.EVENT_READ, "control")
    sel.register(stream, selectors.EVENT_READ, "stream")
    upstream = {}  # host address -> its own socket toward the camera (answers go back to that host)
    host_stream = [None, None]  # the stream destination the host asked for: ip, port
    kept = OrderedDict()  # (block id, packet id) -> GVSP packet, the newest KEEP_PACKETS
    n = dict(stream_packets=0, dropped=0, resend_requests=0, resent=0, resent_dropped=0, resend_unknown=0)

    def write_stats():
        with open(stats_path + ".tmp", "w") as f:
            json.dump(n, f)
        os.replace(stats_path + ".tmp", stats_path)

    def to_host(packet, resent):
        if host_stream[1] is None:
            return
        if rng.random() < loss:
            n["resent_dropped" if resent else "dropped"] += 1
            return
        stream.sendto(packet, (host_stream[0], host_stream[1]))

    def ids(packet):
        if packet[4] & 0x80:  # extended ids: 64-bit block id, 32-bit packet id
            block, pid = struct.unpack_from(">QI", packet, 8)
        else:
            block = struct.unpack_from(">H", packet, 2)[0]
            pid = struct.unpack_from(">I", packet, 4)[0] & 0xFFFFFF
        return block & 0xFFFF, pid

    def from_host(data, addr):
        if len(data) >= 8 and data[0] == 0x42:
            cmd = struct.unpack_from(">H", data, 2)[0]
            if cmd == CMD_RESEND:
                n["resend_requests"] += 1
                words = struct.unpack_from(">%dI" % ((len(data) - 8) // 4), data, 8)
                extended = data[1] & 0x10
                block = (words[4] if extended else words[0]) & 0xFFFF
                first, last = words[1] & (0xFFFFFFFF if extended else 0xFFFFFF), words[2] & (0xFFFFFFFF if extended else 0xFFFFFF)
                for pid in range(first, min(last, first + 10000) + 1):
                    p = kept.get((block, pid))
                    if p is None:
                        n["resend_unknown"] += 1
                        continue
                    n["resent"] += 1
                    to_host(p, True)
                return  # the camera would ignore it (and a resend command has no acknowledge)
            if cmd == CMD_WRITEREG:
                body = bytearray(data)
                for off in range(8, len(body) - 7, 8):
                    reg, value = struct.unpack_from(">II", body, off)
                    if reg == REG_SCP0_PORT:
                        host_stream[1] = value & 0xFFFF
                        struct.pack_into(">I", body, off + 4, (value & 0xFFFF0000) | stream.getsockname()[1])
                    elif reg == REG_SCDA0:
                        host_stream[0] = socket.inet_ntoa(struct.pack(">I", value))
                        struct.pack_into(">I", body, off + 4, struct.unpack(">I", socket.inet_aton(listen))[0])
                data = bytes(body)
        up = upstream.get(addr)
        if up is None:
            up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            up.bind((listen, 0))
            upstream[addr] = up
            sel.register(up, selectors.EVENT_READ, addr)
        up.sendto(data, (camera, GVCP_PORT))

    running = [True]
    signal.signal(signal.SIGTERM, lambda *_: running.__setitem__(0, False))
    next_stats = time.monotonic()
    while running[0]:
        for key, _ in sel.select(0.1):
            sock = key.fileobj
            try:
                data, addr = sock.recvfrom(65536)
            except OSError:
                continue
            if key.data == "control":
                from_host(data, addr)
            elif key.data == "stream":
                n["stream_packets"] += 1
                if len(data) >= 8:
                    kept[ids(data)] = data
                    if len(kept) > KEEP_PACKETS:
                        kept.popitem(last=False)
                to_host(data, False)
            else:  # an answer of the camera to host key.data
                control.sendto(data, key.data)
        if time.monotonic() >= next_stats:
            write_stats()
            next_stats = time.monotonic() + 0.5
    write_stats()


if __name__ == "__main__":
    main()
