#!/usr/bin/env python3
"""A journald stand-in for tests: binds SOCKET (AF_UNIX, SOCK_DGRAM) and decodes every datagram with
journald's native protocol (systemd's JOURNAL_NATIVE_PROTOCOL: items 'NAME=value\\n', or 'NAME\\n', a
64-bit little-endian length, the value's bytes and '\\n'; a large entry comes as an empty datagram
carrying a memfd). Each entry is appended to OUT as one JSON object per line. Runs until killed.
usage: journal_server.py SOCKET OUT"""
import array
import json
import os
import socket
import struct
import sys


def parse(data: bytes) -> dict:
    entry, i = {}, 0
    while i < len(data):
        nl = data.index(b"\n", i)
        line = data[i:nl]
        if b"=" in line:
            name, value = line.split(b"=", 1)
            i = nl + 1
        else:  # binary-safe form
            name = line
            (size,) = struct.unpack_from("<Q", data, nl + 1)
            start = nl + 9
            value = data[start:start + size]
            if data[start + size:start + size + 1] != b"\n":
                raise ValueError(f"{name!r}: value not followed by a newline")
            i = start + size + 1
        entry[name.decode()] = value.decode(errors="replace")
    return entry


def main():
    path, out = sys.argv[1], sys.argv[2]
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    with open(out, "a", buffering=1) as f:
        while True:
            fds = array.array("i")
            data, anc, _, _ = s.recvmsg(1 << 20, socket.CMSG_SPACE(4 * fds.itemsize))
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
                    fds.frombytes(payload[: len(payload) - len(payload) % fds.itemsize])
            for fd in fds:  # the entry travels in a sealed memfd
                with os.fdopen(fd, "rb") as m:
                    data = m.read()
            if data:
                f.write(json.dumps(parse(data)) + "\n")


if __name__ == "__main__":
    main()
