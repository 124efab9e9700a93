#!/usr/bin/env python3
"""compare_results.py A B: the result directories A and B hold the same files with the same content.

Rasters are compared bit for bit and NaN-aware (a NaN equals a NaN of any payload, nothing else), the
other files byte for byte. Prints what differs and exits 1, or prints a summary and exits 0."""
import os
import struct
import sys


def files(root):
    out = set()
    for d, _, names in os.walk(root):
        for n in names:
            out.add(os.path.relpath(os.path.join(d, n), root))
    return out


def floats_equal(a, b):
    """Same length; every 4-byte float equal bit for bit, or both NaN."""
    if len(a) != len(b):
        return False
    if a == b:
        return True
    n = len(a) // 4
    fa = struct.unpack(f"<{n}f", a[: 4 * n])
    fb = struct.unpack(f"<{n}f", b[: 4 * n])
    for x, y, i in zip(fa, fb, range(n)):
        if x != x and y != y:
            continue
        if struct.pack("<f", x) != struct.pack("<f", y):
            return False
    return a[4 * n:] == b[4 * n:]


def main():
    a, b = sys.argv[1], sys.argv[2]
    fa, fb = files(a), files(b)
    bad = []
    for f in sorted(fa ^ fb):
        bad.append(f"{f}: only in {a if f in fa else b}")
    rasters = 0
    for f in sorted(fa & fb):
        da = open(os.path.join(a, f), "rb").read()
        db = open(os.path.join(b, f), "rb").read()
        if f.endswith(".tiff"):
            rasters += 1
            # Uncompressed float TIFFs: same layout, so the payload compares as floats (NaN-aware).
            if not floats_equal(da, db):
                bad.append(f"{f}: rasters differ")
        elif da != db:
            bad.append(f"{f}: contents differ")
    if not fa:
        bad.append(f"{a}: empty")
    for line in bad:
        print(line)
    if bad:
        return 1
    print(f"identical: {len(fa)} files ({rasters} rasters) in {a} and {b}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
