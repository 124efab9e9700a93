#!/usr/bin/env bash
# ici-web against a real daemon on DDS, inside the test command's private network namespace (each
# case its own DDS domain and HTTP port, so ctest -j cannot cross-talk):
#   browser    headless Chromium loads the page during a scan; what it shows equals `ici-ctl status`
#              and the daemon's result (tests/integration/web_browser.py); a screenshot is kept
#   bad-input  ici-web lives through the fuzz corpus sent over the bus, too many and stalled clients,
#              and a daemon that is killed and comes back; the daemon drops nothing meanwhile
# usage: web_case.sh BIN_DIR SOURCE_DIR WORK_DIR CASE DOMAIN PORT
set -euo pipefail
bin="$1" src="$2" work="$3" case="$4" domain="$5" port="$6"
dir="$work/web-$case"
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"
# A short sim scan in tiles of 64 cells (60 tiles); a recipe whose tolerances the scan fails, so the
# verdict has reasons to show. A row of tiles (10) becomes final at once: the publisher's queue holds a
# row (dds.queue 4 would drop tiles of a burst on a loaded machine, docs/dds.md).
small=(--set 'camera.sim.overrides=["transport.frames=48"]' --set recon.tgv.iterations=60
       --set recon.tgv.tile_px=64 --set recon.tgv.halo_px=16 --set output.dir="$dir/results"
       --set control.socket="$dir/icid.sock" --set modbus.enabled=false --set dds.domain="$domain"
       --set dds.source=line1 --set dds.queue=16 --set 'recipes=[{name: strict, height_max_mm: 0.1, coverage_min: 0.9}]')
start_icid() {
  "$bin/icid" "${small[@]}" "$@" >>icid.log 2>&1 &
  icid_pid=$!
  pids+=($icid_pid)
  for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && return 0; sleep 0.2; done
  echo "icid did not come up"; cat icid.log; exit 1
}
start_web() {
  "$bin/ici-web" --set port="$port" --set dds.domain="$domain" --set data_dir="$dir/web" "$@" >>web.log 2>&1 &
  web_pid=$!
  pids+=($web_pid)
  for _ in $(seq 100); do curl -sf "http://127.0.0.1:$port/api/status" >/dev/null && return 0; sleep 0.1; done
  echo "ici-web did not come up"; cat web.log; exit 1
}
api() { curl -sf --max-time 10 "http://127.0.0.1:$port$1"; }
# Waits until the daemon's tile writer has matched N readers.
wait_readers() {
  for _ in $(seq 100); do
    [ "$(ctl health | json "d['dds']['tile_readers']")" -ge "$1" ] && return 0
    sleep 0.1
  done
  echo "ici-web was not discovered"; ctl health; exit 1
}
# Polls an ici-web JSON endpoint until the Python condition on it (as d) holds: a hang guard, not a timing.
wait_api() {
  for _ in $(seq 600); do
    api "$1" | json "$2" 2>/dev/null | grep -qx True && return 0
    sleep 0.2
  done
  echo "ici-web never reached: $2"; api "$1"; exit 1
}
metric() { api /metrics | awk -v m="$1" '$1 == m { print $2 }'; }
scan_ok() { # the daemon's last scan: every frame kept, every tile published
  ctl status | json "(d['last_scan']['status'], d['last_scan']['dropped'])" | tee s
  grep -qx "('ok', 0)" s
  ctl health | json "d['dds']['tiles_dropped']" | grep -qx 0
}

case "$case" in
  browser)
    start_icid
    start_web
    wait_readers 1
    /usr/bin/python3 "$src/tests/integration/web_browser.py" --url "http://127.0.0.1:$port/" \
      --cdp-port $((port + 1)) --ctl "$bin/ici-ctl --socket $dir/icid.sock" --results "$dir/results" --out "$dir" |
      tee browser.out
    grep -q "^WEB page_weight_bytes=" browser.out
    test -s "$dir/web-screenshot.png"
    scan_ok
    # ici-web assembled the same scan from the bus: its files are the daemon's (tiles/ aside).
    id=$(ctl status | json "d['last_scan']['scan_id']")
    wait_api /api/scans "any(s['scan_id'] == '$id' and s['complete'] for s in d)"
    mkdir -p a b
    for f in height.tiff confidence.tiff texture.png; do cp "results/$id/$f" a/; cp "web/$id/$f" b/; done
    /usr/bin/python3 "$src/tests/integration/compare_results.py" a b
    # The recent scan's preview and its point cloud: the PLY download is the file ici-export writes of
    # the daemon's own result, byte for byte; the preview is a PNG.
    curl -sf -o preview.png "http://127.0.0.1:$port/scans/$id/preview.png"
    head -c 8 preview.png | od -An -tx1 | tr -d ' \n' | grep -qx 89504e470d0a1a0a
    curl -sf -D ply.headers -o web.ply "http://127.0.0.1:$port/scans/$id/$id.ply"
    grep -qi "content-disposition: attachment; filename=\"$id.ply\"" ply.headers
    "$bin/ici-export" "results/$id" export.ply
    cmp web.ply export.ply
    echo "preview.png $(stat -c %s preview.png) bytes; $id.ply $(stat -c %s web.ply) bytes, identical to ici-export's"
    test "$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$port/scans/$id/../../etc/passwd")" = 404
    test "$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$port/scans/$id/frames.csv")" = 404
    ;;
  bad-input)
    start_web --set max_clients=3 --set client_deadline_s=2 --set stale_after_s=2
    # 1. The fuzz target's corpus, byte for byte over the bus: ici-web refuses the bad samples with a
    #    reason, shows the made-up daemons' scans, and lives on.
    "$bin/dds_corpus_peer" "$domain" "$src"/tests/fuzz/corpus/sub/* | tee corpus.out
    grep -q "sent [1-9][0-9]* of [0-9]* corpus records" corpus.out
    wait_api /api/status "d['samples_rejected'] >= 1"
    kill -0 "$web_pid"
    # 2. Browsers that stall: max_clients streams that never read a byte hold every slot, so the next
    #    is refused at once with 503 ...
    /usr/bin/python3 - "$port" <<'PY' &
import socket, sys, time
socks = []
for _ in range(3):
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: a small window
    s.connect(("127.0.0.1", int(sys.argv[1])))
    s.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
    socks.append(s)
time.sleep(300)
PY
    pids+=($!)
    wait_api /api/status "d['streams'] == 3"
    code=$(curl -s -o refused.txt -w '%{http_code}' --max-time 10 "http://127.0.0.1:$port/events")
    test "$code" = 503
    grep -q "max_clients" refused.txt
    # ... and clients that send half a request and stop are closed at the read deadline, each of them,
    # more of them than there are worker threads (2 * 3 + 4).
    /usr/bin/python3 - "$port" <<'PY' | tee slow.out
import socket, sys, time
socks = [socket.create_connection(("127.0.0.1", int(sys.argv[1]))) for _ in range(16)]
for s in socks:
    s.sendall(b"GET /api/status HTTP/1.1\r\nHost:")
    s.settimeout(120)  # hang guard
closed, answers = 0, set()
for s in socks:
    try:
        reply = b""
        while chunk := s.recv(4096):  # an error status, perhaps, then the end of the connection
            reply += chunk
        answers.add(reply.split(b"\r\n")[0].decode(errors="replace") or "(nothing)")
        closed += 1
    except ConnectionResetError:
        answers.add("(reset)")
        closed += 1
print(f"{closed} of {len(socks)} half-request clients closed by ici-web: {', '.join(sorted(answers))}")
PY
    grep -q "^16 of 16 half-request clients closed" slow.out
    api /api/status >/dev/null
    # 3. A scan meanwhile: the daemon keeps every frame and publishes every tile; ici-web assembles the
    #    scan; the stalled streams' writes back up and each is dropped at the write deadline.
    start_icid
    wait_readers 1
    ctl start --part 61 && ctl wait-state idle --timeout "$scan_wait"
    scan_ok
    a=$(ctl status | json "d['last_scan']['scan_id']")
    wait_api /api/scans "any(s['scan_id'] == '$a' and s['complete'] for s in d)"
    wait_api /api/status "d['streams'] == 0"
    test "$(metric ici_web_streams_dropped_total)" -ge 3
    test "$(metric ici_web_streams_refused_total)" -ge 1
    # 4. The daemon disappears: ici-web says so, keeps serving, and takes the next daemon's scan.
    kill -9 "$icid_pid"
    wait_api /api/status "not [x for x in d['daemons'] if x['source'] == 'line1'][0]['alive']"
    test "$(metric 'icid_up{source="line1"}')" = 0
    start_icid
    wait_readers 1
    wait_api /api/status "[x for x in d['daemons'] if x['source'] == 'line1'][0]['alive']"
    ctl start --part 62 && ctl wait-state idle --timeout "$scan_wait"
    scan_ok
    b=$(ctl status | json "d['last_scan']['scan_id']")
    wait_api /api/scans "any(s['scan_id'] == '$b' and s['complete'] and s['tiles_received'] == s['tiles_expected'] for s in d)"
    api /metrics >metrics.txt
    grep -q '^icid_scans_total{source="line1",status="ok",verdict="fail"} 2$' metrics.txt
    grep -q '^ici_web_samples_rejected_total [1-9]' metrics.txt
    kill -0 "$web_pid"
    cat corpus.out
    grep -E "^ici_web_(streams|samples)" metrics.txt
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
