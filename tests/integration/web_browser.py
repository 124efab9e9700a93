#!/usr/bin/python3
"""web_browser.py: ici-web in a real browser (tests/integration/web_case.sh, case browser).

Starts headless Chromium and drives it over the DevTools protocol (python3-websocket): starts a scan
on the daemon, loads ici-web's page while the scan runs, waits for the scan to end and then checks
that what the page shows equals the daemon's own account and files:
  - the verdict panel's frames, dropped frames and tiles equal `ici-ctl status`; the verdict and its
    reasons equal the daemon's;
  - the page holds exactly the scan's tiles (as many as `ici-ctl status` says), and every cell it holds
    equals the daemon's result height.tiff at that cell (bit for bit, NaN for NaN);
  - the canvas shows them: a known cell is coloured, an unknown one is the background;
  - reloaded after the scan (the snapshot path), the page holds the same tiles again.
It saves a screenshot and prints the numbers: page weight, update latency (a tile's publication to its
pixels on the page, p50 and p99). Exit 0 when every check passed, 1 with the first failure."""
import argparse
import http.client
import json
import math
import os
import shlex
import struct
import subprocess
import sys
import time

import websocket  # python3-websocket (Debian)

HANG_S = 120  # hang guard only, below ctest's TIMEOUT


def fail(msg):
    print("FAIL:", msg)
    sys.exit(1)


def read_tiff_float32(path):
    """(width, height, list of floats) of an uncompressed single-channel float32 TIFF (core/io writes these)."""
    data = open(path, "rb").read()
    if data[:4] != b"II*\x00":
        fail(f"{path}: not a little-endian TIFF")
    (ifd,) = struct.unpack_from("<I", data, 4)
    (n,) = struct.unpack_from("<H", data, ifd)
    tags = {}
    for i in range(n):
        entry = ifd + 2 + 12 * i
        tag, typ, count = struct.unpack_from("<HHI", data, entry)
        code = "H" if typ == 3 else "I"
        # The values are in the entry itself when they fit in its 4 bytes, else at the offset it holds.
        at = entry + 8 if count * struct.calcsize(code) <= 4 else struct.unpack_from("<I", data, entry + 8)[0]
        values = list(struct.unpack_from("<" + code * count, data, at))
        tags[tag] = values if count > 1 else values[0]
    w, h = tags[256], tags[257]
    if tags.get(259, 1) != 1 or tags.get(258) != 32 or tags.get(339) != 3:
        fail(f"{path}: expected uncompressed float32")
    offsets = tags[273] if isinstance(tags[273], list) else [tags[273]]
    counts = tags[279] if isinstance(tags[279], list) else [tags[279]]
    raw = b"".join(data[o:o + c] for o, c in zip(offsets, counts))
    return w, h, struct.unpack(f"<{w * h}f", raw[: 4 * w * h])


class Cdp:
    def __init__(self, port):
        self.port = port
        for _ in range(150):
            try:
                c = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
                c.request("PUT", "/json/new?about:blank")
                target = json.loads(c.getresponse().read())
                break
            except (OSError, ValueError):
                time.sleep(0.2)
        else:
            fail("Chromium's DevTools endpoint did not come up")
        self.ws = websocket.create_connection(target["webSocketDebuggerUrl"], timeout=60, suppress_origin=True)
        self.next_id = 0

    def call(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            m = json.loads(self.ws.recv())
            if m.get("id") == self.next_id:
                if "error" in m:
                    fail(f"{method}: {m['error']}")
                return m.get("result", {})

    def eval(self, expr):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            fail(f"page script failed: {expr[:80]}: {r['exceptionDetails'].get('text')}")
        return r["result"].get("value")

    def wait(self, expr, what, timeout=HANG_S):
        t0 = time.time()
        while time.time() - t0 < timeout:
            if self.eval(expr):
                return
            time.sleep(0.1)
        state = self.eval("JSON.stringify({live: window.iciWeb && window.iciWeb.live, tiles: window.iciWeb && "
                          "window.iciWeb.tiles.size, drawn: window.iciWeb && window.iciWeb.tilesDrawn, latencies: "
                          "window.iciWeb && window.iciWeb.latenciesMs.length, end: window.iciWeb && window.iciWeb.end})")
        fail(f"the page never got there: {what}; page state {state}")


PAGE_STATE = """JSON.stringify({
  end: S.end, status: S.status, scans: S.scans, latencies: S.latenciesMs, drawn: S.tilesDrawn,
  shown: document.getElementById('tiles-shown').textContent,
  frames: document.getElementById('last-frames').textContent,
  dropped: document.getElementById('last-dropped').textContent,
  tilesText: document.getElementById('last-tiles').textContent,
  verdict: document.getElementById('verdict').textContent,
  reasons: Array.from(document.querySelectorAll('#reasons li')).map((li) => li.textContent),
  tiles: Array.from(S.tiles.values()).map((t) => ({row: t.row, col: t.col, side: t.side, step: t.step, w: t.w, h: t.h,
    x0: t.x0_mm, y0: t.y0_mm,
    height: Array.from(t.height, (v) => Number.isFinite(v) ? v : null)}))
})""".replace("S.", "window.iciWeb.")

# Each tile's canvas pixels against its cells: known cells coloured, unknown ones the background (17,17,17).
CANVAS_CHECK = """(() => { const S = window.iciWeb, c = document.getElementById('height-map').getContext('2d');
  let bad = 0, cells = 0;
  for (const t of S.tiles.values()) {
    const side = Math.ceil(t.side / t.step), img = c.getImageData(t.col * side, t.row * side, t.w, t.h).data;
    for (let r = 0; r < t.h; r++) for (let q = 0; q < t.w; q++) {
      const o = 4 * ((t.h - 1 - r) * t.w + q); // drawn bottom up: rows run in increasing Y
      const bg = img[o] === 17 && img[o+1] === 17 && img[o+2] === 17;
      if (bg === Number.isFinite(t.height[r * t.w + q])) bad++;
      cells++;
    }
  }
  return [bad, cells]; })()"""

# Bytes the page cost to load: the document and every resource but the event stream.
PAGE_WEIGHT = """(() => { const nav = performance.getEntriesByType('navigation')[0];
  let total = nav.transferSize, body = nav.decodedBodySize, n = 1;
  for (const r of performance.getEntriesByType('resource')) {
    if (r.name.endsWith('/events')) continue;
    total += r.transferSize; n++;
  }
  return [total, body, n]; })()"""


def quantile(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))] if xs else float("nan")


def result_grid(result_dir):
    """(x0, y0, pitch) of result.yaml's grid line: grid: {origin_mm: [X0, Y0], pitch_mm: q, size: [w, h]}."""
    import yaml  # python3-yaml
    g = yaml.safe_load(open(os.path.join(result_dir, "result.yaml")))["grid"]
    return g["origin_mm"][0], g["origin_mm"][1], g["pitch_mm"]


def check_tiles(page, result_dir, expected_tiles, label):
    w, h, cells = read_tiff_float32(os.path.join(result_dir, "height.tiff"))
    gx, gy, pitch = result_grid(result_dir)
    tiles = page["tiles"]
    if len(tiles) != expected_tiles:
        fail(f"{label}: the page holds {len(tiles)} tiles, ici-ctl status says {expected_tiles}")
    compared = 0
    for t in tiles:
        # Where the tile is in the result: from its own grid origin (each tile carries it), not its index.
        r0, c0 = round((t["y0"] - gy) / pitch), round((t["x0"] - gx) / pitch)
        for i in range(t["h"]):
            for j in range(t["w"]):
                r, c = r0 + i * t["step"], c0 + j * t["step"]
                if r >= h or c >= w:
                    fail(f"{label}: tile {t['row']},{t['col']} cell {i},{j} is outside the {w}x{h} result grid")
                v, ref = t["height"][i * t["w"] + j], cells[r * w + c]
                if math.isnan(ref):
                    ok = v is None
                else:
                    ok = v is not None and struct.pack("<f", v) == struct.pack("<f", ref)
                if not ok:
                    fail(f"{label}: tile {t['row']},{t['col']} cell ({r}, {c}) shows {v}, height.tiff has {ref}")
                compared += 1
    return compared


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--cdp-port", type=int, required=True)
    ap.add_argument("--ctl", required=True, help="the ici-ctl command line for the daemon")
    ap.add_argument("--results", required=True, help="the daemon's output.dir")
    ap.add_argument("--out", required=True, help="where the screenshot and Chromium's profile go")
    ap.add_argument("--part", default="51")
    a = ap.parse_args()
    ctl = shlex.split(a.ctl)

    def ctl_json(*args):
        return json.loads(subprocess.run(ctl + list(args), check=True, capture_output=True, text=True).stdout)

    chrome = subprocess.Popen(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                               "--disable-extensions", "--disable-background-networking", "--mute-audio",
                               f"--user-data-dir={a.out}/chromium-profile", f"--remote-debugging-port={a.cdp_port}",
                               "--window-size=1400,1000", "about:blank"],
                              stdout=open(f"{a.out}/chromium.log", "w"), stderr=subprocess.STDOUT)
    try:
        cdp = Cdp(a.cdp_port)
        cdp.call("Page.enable")
        cdp.call("Runtime.enable")
        # The page is loaded while the scan runs: every tile reaches it live.
        subprocess.run(ctl + ["start", "--part", a.part], check=True, capture_output=True)
        for _ in range(HANG_S * 10):
            if ctl_json("status")["state"] == "scanning":
                break
            time.sleep(0.1)
        cdp.call("Page.navigate", url=a.url)
        cdp.wait("window.iciWeb && window.iciWeb.live", "the live stream")
        tiles_at_load = cdp.eval("window.iciWeb.tiles.size")
        subprocess.run(ctl + ["wait-state", "idle", "--timeout", str(HANG_S)], check=True, capture_output=True)
        st = ctl_json("status")
        if "tiles_dropped" in str(cdp.eval("JSON.stringify(window.iciWeb.end)")) and cdp.eval("window.iciWeb.end.tiles_dropped"):
            fail(f"the daemon did not publish {cdp.eval('window.iciWeb.end.tiles_dropped')} tiles (its publisher queue "
                 "or write deadline, not ici-web's): the page cannot show them")
        last = st["last_scan"]
        sid, n = last["scan_id"], last["tiles"]
        cdp.wait(f"window.iciWeb.end && window.iciWeb.end.scan_id === '{sid}' && window.iciWeb.tilesDrawn === {n}"
                 f" && window.iciWeb.latenciesMs.length >= {n - tiles_at_load}", "the scan's end and all its tiles drawn")
        # Health is periodic: wait for a sample taken after the scan (idle, the scan's tile count).
        cdp.wait(f"window.iciWeb.status && window.iciWeb.status.daemons.some((x) => x.state === 'idle' && "
                 f"x.scan_id === '{sid}' && x.tiles === {n})", "a Health sample after the scan")
        page = json.loads(cdp.eval(PAGE_STATE))

        # Counters: the page against ici-ctl status.
        for shown, want, what in ((page["frames"], st["frames"], "frames"), (page["dropped"], st["dropped"], "dropped"),
                                  (page["tilesText"], st["tiles"], "tiles written"), (page["shown"], n, "tiles shown"),
                                  (page["end"]["frames"], last["frames"], "end frames")):
            if str(shown) != str(want):
                fail(f"the page shows {what} {shown}, ici-ctl status says {want}")
        daemon = [x for x in page["status"]["daemons"] if x["scan_id"] == sid][0]
        for k in ("frames", "dropped", "tiles"):
            if daemon[k] != st[k]:
                fail(f"the health table shows {k} {daemon[k]}, ici-ctl status says {st[k]}")
        verdict = last["verdict"]
        if page["verdict"] != verdict["result"] or page["reasons"] != verdict["reasons"]:
            fail(f"the page shows verdict {page['verdict']} {page['reasons']}, the daemon {verdict}")
        # Tiles: the page's cells against the daemon's result.
        compared = check_tiles(page, os.path.join(a.results, sid), n, "live")
        bad, cells = cdp.eval(CANVAS_CHECK)
        if bad:
            fail(f"{bad} of {cells} canvas pixels disagree with the tiles' known/unknown cells")
        total, html, resources = cdp.eval(PAGE_WEIGHT)
        lat = page["latencies"]
        if len(lat) < n - tiles_at_load:
            fail(f"{len(lat)} latencies for {n - tiles_at_load} live tiles")
        shot = cdp.call("Page.captureScreenshot", format="png")["data"]
        import base64
        with open(os.path.join(a.out, "web-screenshot.png"), "wb") as f:
            f.write(base64.b64decode(shot))

        # A browser that arrives after the scan gets the same tiles from the snapshot.
        cdp.call("Page.reload", ignoreCache=True)
        cdp.wait(f"window.iciWeb && window.iciWeb.live && window.iciWeb.tilesDrawn === {n}", "the reloaded page's tiles")
        again = json.loads(cdp.eval(PAGE_STATE))
        check_tiles(again, os.path.join(a.results, sid), n, "reloaded")
        if not any(s["scan_id"] == sid for s in again["scans"]):
            fail(f"the recent scans list lacks {sid}: {again['scans']}")

        print(f"page: scan {sid}, {n} tiles ({tiles_at_load} before the page was live), {compared} cells equal "
              f"height.tiff, {cells} canvas pixels checked, verdict {page['verdict']} {page['reasons']}")
        print(f"WEB page_weight_bytes={total} html_bytes={html} resources={resources} tiles={len(lat)} "
              f"latency_p50_ms={quantile(lat, 0.5):.1f} latency_p99_ms={quantile(lat, 0.99):.1f} "
              f"latency_max_ms={max(lat) if lat else float('nan'):.1f}")
        print(f"screenshot: {os.path.join(a.out, 'web-screenshot.png')}")
        # Where the latency goes: publication to receipt by ici-web, from its /metrics histogram.
        import urllib.request
        metrics = urllib.request.urlopen(a.url.rstrip("/") + "/metrics", timeout=10).read().decode()
        buckets = [(float(m[0]), float(m[1])) for m in
                   (l.split('le="')[1].split('"} ') for l in metrics.splitlines()
                    if l.startswith("ici_web_tile_latency_seconds_bucket") and "+Inf" not in l)]
        count = next(float(l.split()[1]) for l in metrics.splitlines() if l.startswith("ici_web_tile_latency_seconds_count"))
        def bucket(q):
            return next((f"<= {le * 1e3:g} ms" for le, n in buckets if n >= q * count), "> 5 s")
        print(f"WEB receipt_latency (daemon publication to ici-web, histogram bucket) p50 {bucket(0.5)}, p99 {bucket(0.99)}")
    finally:
        chrome.kill()
        chrome.wait()


if __name__ == "__main__":
    main()
