#!/usr/bin/python3
"""Fits the confidence calibration (recon fusion.calibration_raw / fusion.calibration_probability).

usage: scripts/fit-confidence.py [WORKDIR]      (default out/accuracy, as scripts/accuracy.sh leaves it)

For every preset scan in WORKDIR (NAME.scan, rendered by scripts/accuracy.sh) it reconstructs the scan with
the calibration off (raw confidence), scores it with `ici-eval --cells-out` and reads the reliability
cells: (raw confidence, |error| <= tolerance) over the cells ici-eval's reliability table uses. On the
tuning presets (the EI and sensors presets and photo-* at seed 1; never a preset at a seed >= 100) it fits
the probability of "within tolerance" as a non-decreasing function of the raw confidence (isotonic
regression, pool-adjacent-violators, on 500 log-spaced bins of the raw confidence from 1e-10), keeps
about 20 knots (4 significant digits each), and prints them with the expected calibration error before and after on every preset, held-out ones
included. Cells of raw confidence 0 (nothing measured them) stay 0 and are not fitted.
"""
import os
import subprocess
import sys

import numpy as np

TUNING = ["ei-pyramid", "ei-relief", "ei-sphere-jitter", "ei-steps", "sensors-trenches", "photo-pyramid",
          "photo-relief", "photo-sphere-jitter", "photo-trenches"]
HELD_OUT = ["photo-pyramid@101", "photo-relief@101", "photo-sphere-jitter@101", "photo-trenches@101"]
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
    sx = np.bincount(idx, weights=c, minlength=len(edges) - 1)
    keep = n > 0
    blocks = []  # [x sum, within sum, cells]
    for x, y, m in zip(sx[keep], ok[keep], n[keep]):
        blocks.append([x, y, m])
        while len(blocks) > 1 and blocks[-2][1] / blocks[-2][2] >= blocks[-1][1] / blocks[-1][2]:
            x2, y2, m2 = blocks.pop()
            blocks[-1] = [blocks[-1][0] + x2, blocks[-1][1] + y2, blocks[-1][2] + m2]
    kx = np.array([b[0] / b[2] for b in blocks])
    ky = np.array([b[1] / b[2] for b in blocks])
    # about 20 knots: a new one every 0.2 decades of raw confidence or 0.02 of probability
    sel = [0]
    for k in range(1, len(kx)):
        if np.log10(max(kx[k], 1e-10)) - np.log10(max(kx[sel[-1]], 1e-10)) >= 0.2 or ky[k] - ky[sel[-1]] >= 0.02:
            sel.append(k)
    if sel[-1] != len(kx) - 1:
        sel.append(len(kx) - 1)
    # Knots keep 4 significant digits: the normals-only band (tgv.normals_only_confidence, 1e-7) lies
    # decades below the stereo confidences, and rounding to fixed decimals once moved it onto the 0 knot.
    kx = np.array([float(f"{v:.4g}") for v in np.maximum(kx[sel], 1e-12)])
    ky = np.minimum(np.round(ky[sel], 3), 0.999)
    return kx, ky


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
