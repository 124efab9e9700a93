#!/usr/bin/python3
"""ici-export and preview.png checked with readers of their own: numpy parses the PLY and PCD headers and
bodies and the CSV, the result's TIFF rasters are read by the small reader below, PNGs by Pillow. None of
icid's code reads anything here.

usage: check_export.py BIN_DIR RESULT WORK_DIR
"""
import os
import shutil
import struct
import subprocess
import sys

import numpy as np
import yaml
from PIL import Image

bin_dir, result, work = sys.argv[1:4]
export = os.path.join(bin_dir, "ici-export")
failures = []
checks = 0


def check(cond, what):
    global checks
    checks += 1
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def tiff_strips(path):
    """(array, [(file offset, byte count)...]) of an uncompressed, chunky float32 TIFF."""
    data = open(path, "rb").read()
    bo = {b"II": "<", b"MM": ">"}[data[:2]]
    (ifd,) = struct.unpack(bo + "I", data[4:8])
    (n,) = struct.unpack(bo + "H", data[ifd:ifd + 2])
    tags = {}
    for k in range(n):
        tag, typ, count, value = struct.unpack(bo + "HHI4s", data[ifd + 2 + 12 * k:ifd + 14 + 12 * k])
        size = {3: 2, 4: 4}.get(typ, 1)
        fmt = bo + {3: "H", 4: "I"}.get(typ, "B") * count
        raw = value if size * count <= 4 else data[struct.unpack(bo + "I", value)[0]:][:size * count]
        tags[tag] = struct.unpack(fmt, raw[:size * count])
    w, h = tags[256][0], tags[257][0]
    spp = tags.get(277, (1,))[0]
    assert tags.get(259, (1,))[0] == 1, path + ": compressed"
    assert tags[258][0] == 32 and tags.get(339, (3,))[0] == 3, path + ": not float32"
    strips = list(zip(tags[273], tags[279]))
    body = b"".join(data[o:o + c] for o, c in strips)
    arr = np.frombuffer(body, dtype=bo + "f4", count=w * h * spp).reshape(h, w, spp)
    return (arr[:, :, 0] if spp == 1 else arr), strips, bo


def read_tiff(path):
    return tiff_strips(path)[0]


def set_nan(path, cells):
    """Writes NaN into cells (row, col) of a 1-channel float32 TIFF, in place."""
    arr, strips, bo = tiff_strips(path)
    w = arr.shape[1]
    with open(path, "r+b") as f:
        for i, j in cells:
            pos = 4 * (i * w + j)
            for o, c in strips:
                if pos < c:
                    f.seek(o + pos)
                    f.write(struct.pack(bo + "f", float("nan")))
                    break
                pos -= c


def run(*args):
    return subprocess.run([export, *args], capture_output=True, text=True)


NP_TYPES = {"float": "<f4", "float32": "<f4", "uchar": "u1", "uint8": "u1", "double": "<f8"}


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    check(lines[0] == "ply", "PLY magic")
    check(lines[1] == "format binary_little_endian 1.0", "PLY format line: " + lines[1])
    n, props = None, []
    for l in lines:
        p = l.split()
        if p[:2] == ["element", "vertex"]:
            n = int(p[2])
        elif p[0] == "property":
            props.append((p[2], NP_TYPES[p[1]]))
    dt = np.dtype(props)
    check(len(data) - end == n * dt.itemsize, "PLY body is exactly vertex count x vertex size")
    return np.frombuffer(data, dtype=dt, count=n, offset=end)


def read_pcd(path):
    data = open(path, "rb").read()
    end = data.index(b"DATA binary\n") + len(b"DATA binary\n")
    head = {}
    for l in data[:end].decode("ascii").splitlines():
        if l and not l.startswith("#"):
            k, _, v = l.partition(" ")
            head[k] = v.split()
    check(head["VERSION"] == ["0.7"], "PCD version")
    types = {("F", "4"): "<f4", ("F", "8"): "<f8", ("U", "1"): "u1"}
    dt = np.dtype([(f, types[(t, s)]) for f, s, t, c in zip(head["FIELDS"], head["SIZE"], head["TYPE"], head["COUNT"])])
    check(all(c == "1" for c in head["COUNT"]), "PCD counts 1")
    w, h, pts = int(head["WIDTH"][0]), int(head["HEIGHT"][0]), int(head["POINTS"][0])
    check(pts == w * h, "PCD POINTS = WIDTH x HEIGHT")
    check(len(data) - end == pts * dt.itemsize, "PCD body is exactly POINTS x point size")
    return np.frombuffer(data, dtype=dt, count=pts, offset=end).reshape(h, w), head


def read_csv(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
        rows = [list(map(float, l.split(","))) for l in f]
    return header, np.array(rows, dtype=np.float64).reshape(-1, len(header))


# --- the result, read independently ------------------------------------------------------------------
meta = yaml.safe_load(open(os.path.join(result, "result.yaml")))
x0, y0 = meta["grid"]["origin_mm"]
q = meta["grid"]["pitch_mm"]
gw, gh = meta["grid"]["size"]
height = read_tiff(os.path.join(result, "height.tiff")).copy()
conf = read_tiff(os.path.join(result, "confidence.tiff"))
texture = np.array(Image.open(os.path.join(result, "texture.png")))
normals = read_tiff(os.path.join(result, "normals.tiff"))
check(height.shape == (gh, gw) and conf.shape == (gh, gw) and texture.shape == (gh, gw), "rasters over the grid")
check(normals.shape == (gh, gw, 3), "normals x 3")

# --- preview.png: the documented layout, unknown cells black, known ones never ----------------------
preview = np.array(Image.open(os.path.join(result, "preview.png")))
step = -(-max(gw, gh) // 1024)
pw, ph = -(-gw // step), -(-gh // step)
slot = max(pw, 96)
expected_size = (20 + max(ph, 120) + 28, 8 + slot + 8 + 14 + 64 + 8 + slot + 8 + slot + 8)
check(preview.shape == expected_size + (3,), f"preview.png is {preview.shape}, expected {expected_size} x 3")
known = np.isfinite(height) & (conf > 0)
check(known.any() and (~known).any(), "the scan has known and unknown cells")
cells = known[::step, ::step]
hp = preview[20:20 + ph, 8:8 + pw].astype(int)
cx = 8 + slot + 8 + 14 + 64 + 8
cp = preview[20:20 + ph, cx:cx + pw].astype(int)
check(np.array_equal(hp.sum(axis=2) == 0, ~cells), "height panel: black exactly where unknown")
check(np.array_equal(cp.sum(axis=2) == 0, ~cells | (np.round(conf[::step, ::step] * 255) == 0)),
      "confidence panel: black where unknown")

# --- a few known cells made unknown by a NaN height (written into the TIFF here, not by icid) --------
r2 = os.path.join(work, "export-nan")
shutil.rmtree(r2, ignore_errors=True)
shutil.copytree(result, r2)
ki, kj = np.nonzero(known)
picked = [(int(ki[k]), int(kj[k])) for k in np.linspace(0, len(ki) - 1, 5).astype(int)]
set_nan(os.path.join(r2, "height.tiff"), picked)
for i, j in picked:
    height[i, j] = np.nan
check(np.isnan(read_tiff(os.path.join(r2, "height.tiff"))).sum() == np.isnan(height).sum(), "NaN cells written")

# The second minimum is the known cells' median confidence, so that it leaves some out whatever the
# calibration makes of the confidences.
c_mid = float(np.median(conf[np.isfinite(height) & (conf > 0)]))
for cmin in (0.0, c_mid):
    mask = np.isfinite(height) & (conf > 0) & (conf >= np.float32(cmin))
    rows, cols = np.nonzero(mask)  # row-major: the exporters' order
    n = len(rows)
    xs, ys = x0 + cols * q, y0 + rows * q
    tag = f"min-confidence {cmin}"
    outs = {}
    for ext in ("ply", "pcd", "csv"):
        outs[ext] = os.path.join(work, f"export-{cmin}.{ext}")
        if os.path.exists(outs[ext]):
            os.remove(outs[ext])
        p = run(r2, outs[ext], "--min-confidence", str(cmin))
        check(p.returncode == 0, f"ici-export {ext} {tag}: rc {p.returncode} {p.stderr}")
        check(f": {n} points" in p.stdout, f"ici-export {ext} {tag} reports {n} points: {p.stdout.strip()}")

    v = read_ply(outs["ply"])
    check(v.dtype.names == ("x", "y", "z", "confidence", "intensity", "nx", "ny", "nz"), f"PLY fields {v.dtype.names}")
    check(len(v) == n, f"PLY {tag}: {len(v)} vertices, expected {n}")
    check(np.array_equal(v["x"], xs.astype(np.float32)), f"PLY {tag}: x = X0 + col*q")
    check(np.array_equal(v["y"], ys.astype(np.float32)), f"PLY {tag}: y = Y0 + row*q")
    check(np.array_equal(v["z"], height[mask]), f"PLY {tag}: z = height")
    check(np.array_equal(v["confidence"], conf[mask]), f"PLY {tag}: confidence")
    check(np.array_equal(v["intensity"], texture[mask]), f"PLY {tag}: intensity = texture")
    nrm = normals[mask]
    check(np.array_equal(np.stack([v["nx"], v["ny"], v["nz"]], 1), nrm, equal_nan=True), f"PLY {tag}: normals")
    check(cmin == 0 or v["confidence"].min() >= cmin, f"PLY {tag}: nothing below the minimum")

    pc, head = read_pcd(outs["pcd"])
    check(pc.shape == (gh, gw), f"PCD {tag}: organized {gw} x {gh}")
    check(head["FIELDS"] == ["x", "y", "z", "confidence", "intensity", "normal_x", "normal_y", "normal_z"],
          f"PCD fields {head['FIELDS']}")
    check(np.array_equal(np.isnan(pc["x"]), ~mask), f"PCD {tag}: NaN exactly where not exported")
    check(all(np.isnan(pc[f][~mask]).all() for f in head["FIELDS"]), f"PCD {tag}: every field NaN there")
    check(np.array_equal(pc["x"][mask], xs.astype(np.float32)) and np.array_equal(pc["y"][mask], ys.astype(np.float32)),
          f"PCD {tag}: x, y of the object grid")
    check(np.array_equal(pc["z"][mask], height[mask]), f"PCD {tag}: z = height")
    check(np.array_equal(pc["intensity"][mask], texture[mask].astype(np.float32)), f"PCD {tag}: intensity")

    header, c = read_csv(outs["csv"])
    check(header == ["x_mm", "y_mm", "z_mm", "confidence", "intensity", "nx", "ny", "nz"], f"CSV header {header}")
    check(len(c) == n, f"CSV {tag}: {len(c)} lines, expected {n}")
    check(np.array_equal(c[:, 0], xs) and np.array_equal(c[:, 1], ys), f"CSV {tag}: x, y exactly")
    check(np.array_equal(c[:, 2].astype(np.float32), height[mask]), f"CSV {tag}: z")
    check(np.array_equal(c[:, 4], texture[mask]), f"CSV {tag}: intensity")

    if cmin == 0.0:
        n_all = n
check(n < n_all, f"--min-confidence {c_mid} leaves out cells ({n} of {n_all})")


# --- refusals: a non-zero exit, a message that says why, no file left -----------------------------
def refused(what, res_dir, out, needle, *extra):
    if os.path.exists(out):
        os.remove(out)
    p = run(res_dir, out, *extra)
    check(p.returncode != 0, f"{what}: refused (rc {p.returncode})")
    check(needle in p.stderr, f"{what}: the message says '{needle}': {p.stderr.strip()}")
    check(not os.path.exists(out), f"{what}: no {out} left")
    left = [f for f in os.listdir(os.path.dirname(out)) if ".tmp." in f]
    check(not left, f"{what}: no temporary left: {left}")
    print(f"{what}: {p.stderr.strip()}")


failed = os.path.join(work, "export-failed")
shutil.rmtree(failed, ignore_errors=True)
shutil.copytree(result, failed)
text = open(os.path.join(failed, "result.yaml")).read()
text = text.replace("status: ok", "status: failed").replace('failure: ""', 'failure: "camera vanished"')
open(os.path.join(failed, "result.yaml"), "w").write(text)
refused("failed result", failed, os.path.join(work, "export-failed.ply"), "camera vanished")

partial = os.path.join(work, "export-partial")
shutil.rmtree(partial, ignore_errors=True)
shutil.copytree(result, partial)
os.remove(os.path.join(partial, "confidence.tiff"))
refused("result without confidence.tiff", partial, os.path.join(work, "export-partial.pcd"), "confidence.tiff")
os.remove(os.path.join(partial, "result.yaml"))
refused("result without result.yaml", partial, os.path.join(work, "export-partial.csv"), "result.yaml")
refused("unknown extension", result, os.path.join(work, "export-x.xyz"), "unknown extension")
refused("min-confidence out of range", result, os.path.join(work, "export-x.ply"), "--min-confidence", "--min-confidence", "2")

print(f"{checks - len(failures)} passed, {len(failures)} failed")
sys.exit(1 if failures else 0)
