#!/usr/bin/python3
"""Fits the confidence calibration (recon fusion.calibration_raw / fusion.calibration_probability).

usage: scripts/fit-confidence.py [WORKDIR]      (default out/accuracy, as scripts/accuracy.sh leaves it)

For every preset scan in WORKDIR (NAME.scan, rendered by scripts/accuracy.sh) it reconstructs the scan with
the calibration off (raw confidence), scores it with `ici-eval --cells-out` and reads the reliability
cells: (raw confidence, |error| <= tolerance) over the cells ici-eval's reliability table uses. On the
tuning presets (the EI and sensors presets and photo-* at seed 1; never a preset at a seed >= 100) it fits
the probability of "within tolerance" as a non-decreasing function of the raw confidence (isotonic
regression, pool-adjacent-violators, on 500 log-spaced bins of the raw confidence from 1e-10), keeps
about 20 blocks (a knot at each end of a block, 4 significant digits), and prints them with the expected
calibration error before and after on every preset, held-out ones included. Cells of raw confidence 0
(nothing measured them) stay 0 and are not fitted.
"""
import os
import subprocess
import sys

import numpy as np

TUNING = ["ei-pyramid", "ei-relief", "ei-sphere-jitter", "ei-steps", "sensors-trenches", "photo-pyramid",
          "photo-relief", "photo-sphere-jitter", "photo-trenches"]
HELD_OUT = [f"{p}@{s}" for s in (101, 102, 103, 104, 105)
            for p in ("photo-pyramid", "photo-relief", "photo-sphere-jitter", "photo-trenches")]
RAW = ["--set", "fusion.calibration_raw=[]", "--set", "fusion.calibration_probability=[]"]


def cells(work, preset):
    out = os.path.join(work, preset + ".raw")
    csv = os.path.join(work, preset + ".raw.csv")
    if not os.path.exists(csv):
        subprocess.run(["build/bin/ici-recon", os.path.join(work, preset + ".scan"), out, "--quiet"] + RAW, check=True)
        subprocess.run(["build/bin/ici-eval", os.path.join(work, preset + ".scan"), out, "--no-sgbm", "--cells-out", csv],
                       check=True, stdout=subprocess.DEVNULL)
    a = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    return a[:, 0], a[:, 1]


def ece(c, w, bins=10):
    b = np.minimum((np.clip(c, 0, 1) * bins).astype(int), bins - 1)
    return sum((b == k).sum() / len(c) * abs(c[b == k].mean() - w[b == k].mean()) for k in range(bins) if (b == k).any())


def isotonic(c, w):
    edges = np.concatenate([[0], np.geomspace(1e-10, 1, 500)])
    idx = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, len(edges) - 2)
    n = np.bincount(idx, minlength=len(edges) - 1).astype(float)
    ok = np.bincount(idx, weights=w, minlength=len(edges) - 1)
    lo = np.full(len(edges) - 1, np.inf)
    hi = np.full(len(edges) - 1, -np.inf)
    np.minimum.at(lo, idx, c)
    np.maximum.at(hi, idx, c)
    keep = n > 0
    blocks = []  # [within sum, cells, lowest raw, highest raw]
    for y, m, x0, x1 in zip(ok[keep], n[keep], lo[keep], hi[keep]):
        blocks.append([y, m, x0, x1])
        while len(blocks) > 1 and blocks[-2][0] / blocks[-2][1] >= blocks[-1][0] / blocks[-1][1]:
            y2, m2, _, x12 = blocks.pop()
            blocks[-1] = [blocks[-1][0] + y2, blocks[-1][1] + m2, blocks[-1][2], x12]
    ky = np.array([b[0] / b[1] for b in blocks])
    # about 20 blocks: a new one every 0.2 decades of raw confidence or 0.02 of probability
    sel = [0]
    for k in range(1, len(blocks)):
        if np.log10(max(blocks[k][2], 1e-10)) - np.log10(max(blocks[sel[-1]][2], 1e-10)) >= 0.2 or \
                ky[k] - ky[sel[-1]] >= 0.02:
            sel.append(k)
    if sel[-1] != len(blocks) - 1:
        sel.append(len(blocks) - 1)
    # Each kept block is flat over the raw confidences it holds, from its lowest to its highest, as the
    # isotonic fit is, and the function is linear between blocks. A knot at the block's mean instead put
    # a block whose cells all share one raw value at its edge (the normals-only band's 1e-7, where TGV
    # took a measured cell's stereo confidence) halfway up the ramp to the next block. Knots keep 4
    # significant digits: the normals-only band (tgv.normals_only_confidence, 1e-7) lies decades below
    # the stereo confidences, and rounding to fixed decimals once moved it onto the 0 knot.
    kx, kp = [], []
    for k in sel:
        p = min(round(float(ky[k]), 3), 0.999)
        for x in ([blocks[k][2], blocks[k][3]] if blocks[k][3] > blocks[k][2] * 1.001 else [blocks[k][2]]):
            x = float(f"{max(x, 1e-12):.4g}")
            if not kx or x > kx[-1]:
                kx.append(x)
                kp.append(max(p, kp[-1]) if kp else p)
    return np.array(kx), np.array(kp)


def apply(c, kx, ky):
    return np.where(c > 0, np.interp(c, np.concatenate([[0], kx]), np.concatenate([[0], ky])), 0.0)


def main():
    work = sys.argv[1] if len(sys.argv) > 1 else "out/accuracy"
    data = {p: cells(work, p) for p in TUNING + HELD_OUT if os.path.isdir(os.path.join(work, p + ".scan"))}
    tuning = [p for p in TUNING if p in data]
    if not tuning:
        sys.exit(f"fit-confidence: no tuning preset scans in {work} (run scripts/accuracy.sh first)")
    c = np.concatenate([data[p][0][data[p][0] > 0] for p in tuning])
    w = np.concatenate([data[p][1][data[p][0] > 0] for p in tuning])
    kx, ky = isotonic(c, w)
    print(f"fitted on {', '.join(tuning)}: {len(c)} cells, {len(kx)} knots")
    print("  fusion.calibration_raw: [" + ", ".join(f"{v:g}" for v in kx) + "]")
    print("  fusion.calibration_probability: [" + ", ".join(f"{v:g}" for v in ky) + "]")
    print("| preset | set | cells | ECE raw | ECE calibrated | share conf >= 0.1 raw | calibrated |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for p, (pc, pw) in data.items():
        cc = apply(pc, kx, ky)
        print(f"| {p} | {'tuning' if p in TUNING else 'held out'} | {len(pc)} | {ece(pc, pw):.3f} | {ece(cc, pw):.3f} "
              f"| {(pc >= 0.1).mean():.3f} | {(cc >= 0.1).mean():.3f} |")


if __name__ == "__main__":
    main()
