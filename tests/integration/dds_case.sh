#!/usr/bin/env bash
# icid on DDS with real peers in other processes: ici-sub assembling scans, late joiners, slow and
# killed subscribers, a wrong-typed writer and a writer of malformed samples. Runs inside the test
# command's private network namespace; each case has its own DDS domain (no cross-talk under ctest -j).
# usage: dds_case.sh BIN_DIR SOURCE_DIR WORK_DIR CASE DOMAIN
set -euo pipefail
bin="$1" src="$2" work="$3" case="$4" domain="$5"
dir="$work/dds-$case"
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"
compare() { /usr/bin/python3 "$src/tests/integration/compare_results.py" "$@"; }
# A small sim scene so a scan takes seconds; DDS on this case's domain, the built-in loopback XML.
small=(--set 'camera.sim.overrides=["transport.frames=48"]' --set recon.tgv.iterations=60 --set output.dir="$dir/results"
       --set control.socket="$dir/icid.sock" --set modbus.enabled=false --set dds.domain="$domain" --set dds.source=line1)
sub() { "$bin/ici-sub" --domain "$domain" "$@"; }
# Starts icid in the background, waits for its camera.
start_icid() {
  "$bin/icid" "${small[@]}" "$@" >icid.log 2>&1 &
  pids+=($!)
  for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && return 0; sleep 0.2; done
  echo "icid did not come up"; cat icid.log; exit 1
}
# Waits until the daemon's tile writer has matched N readers (discovery over unicast loopback).
wait_readers() {
  for _ in $(seq 100); do
    [ "$(ctl health | json "d['dds']['tile_readers']")" -ge "$1" ] && return 0
    sleep 0.1
  done
  echo "ici-sub was not discovered"; ctl health; exit 1
}
scan() { ctl start --part "$1" && ctl wait-state idle --timeout "$scan_wait"; }
last_id() { ctl status | json "d['last_scan']['scan_id']"; }

case "$case" in
  identical)
    # ici-sub in its own process receives every tile of a scan and writes exactly the daemon's files.
    sub --out "$dir/sub" --count 1 --timeout "$scan_wait" --events >sub.out 2>sub.err &
    subpid=$!
    pids+=($subpid)
    start_icid
    wait_readers 1
    scan 21
    id=$(last_id)
    rc=0; wait "$subpid" || rc=$?
    cat sub.out sub.err
    test "$rc" -eq 0
    n=$(ctl status | json "d['last_scan']['tiles']")
    test "$n" -ge 2 # a scan of several tiles: the subscriber assembles them
    grep -q "scan $id part 21 from line1: ok, $n/$n tiles" sub.out
    compare "results/$id" "sub/$id"
    ctl health | tee h
    json "d['dds']['tiles_published'], d['dds']['tiles_dropped']" <h | grep -qx "($n, 0)"
    ;;
  late-joiner)
    # A subscriber that starts after the scan still gets the last ScanEvent and Health (transient-local):
    # health is published once a minute here, so only durability can deliver it within the timeout.
    start_icid --set dds.health_period_s=60
    scan 22
    id=$(last_id)
    sleep 1
    sub --out "$dir/sub" --timeout 4 --events >sub.out 2>sub.err || true
    cat sub.out sub.err
    grep -q "event line1 ended: scan $id part 22 ok" sub.out
    grep -q "last scan from line1 before this subscriber: $id part 22 ok" sub.out
    grep -q "health line1: state idle, scans 1, last scan $id" sub.out
    test ! -e "sub/$id" # history is reported, not written as an empty scan
    ;;
  slow-killed)
    # Scan A with no subscriber; scan B with a slow subscriber (one tile buffered, 1 s per tile) and one
    # killed mid-scan. The daemon drops no frame in either, and its results are the same bit for bit.
    start_icid --set camera.sim.frame_rate_hz=20
    scan 31
    a=$(last_id)
    sub --out "$dir/slow" --depth 1 --delay-ms 1000 --grace 1 --count 1 --timeout "$scan_wait" >slow.out 2>&1 &
    slow=$!
    pids+=($slow)
    # Not through sub(): in the background a shell function runs in a subshell, and kill -9 would hit
    # that subshell and leave ici-sub running.
    "$bin/ici-sub" --domain "$domain" --out "$dir/killed" >killed.out 2>&1 &
    killed=$!
    pids+=($killed)
    wait_readers 2
    ctl start --part 32
    for _ in $(seq 300); do [ "$(ctl status | json "d['tiles']")" -ge 1 ] && break; sleep 0.1; done
    kill -9 "$killed"
    ctl wait-state idle --timeout "$scan_wait"
    b=$(last_id)
    for id in "$a" "$b"; do
      json "d['status'], d['counters']['frames_acquired'], d['counters']['frames_dropped']" <"results/$id/scan.json" | tee s
      grep -qx "('ok', 48, 0)" s
    done
    mkdir -p ra rb
    for f in height.tiff confidence.tiff texture.png normals.tiff lights; do
      [ -e "results/$a/$f" ] && cp -r "results/$a/$f" ra/ && cp -r "results/$b/$f" rb/
    done
    compare ra rb
    rc=0; wait "$slow" || rc=$?
    cat slow.out
    ctl health | tee h
    # The slow subscriber lost tiles in its own one-deep buffer and says which; exit 1 = incomplete.
    test "$rc" -eq 1
    grep -q "INCOMPLETE" slow.out
    # The slow reader has exited (its reader deleted, unmatched at once); the killed one cannot say
    # goodbye: the daemon counts it until its DDS lease expires. It costs the daemon nothing either way.
    readers=$(json "d['dds']['tile_readers']" <h)
    pub="tiles published $(json "d['dds']['tiles_published']" <h), dropped $(json "d['dds']['tiles_dropped']" <h), write time-outs $(json "d['dds']['write_timeouts']" <h)"
    # docs/reliability.md rows (tests/integration/faults_case.sh explains the format).
    echo "RELIABILITY case=dds-killed detected=no detected_s= channels=none lost=none recovered=yes" \
         "recovered_s=0 note=kill -9 of a subscriber mid-scan: nothing to detect on the daemon's side (the scan ok, 0 frames dropped, files equal to a scan without subscribers; $pub); $readers tile reader(s) still matched at the end (the dead one until its DDS lease expires)"
    echo "RELIABILITY case=dds-slow detected=yes detected_s=0 channels=subscriber lost=none recovered=yes" \
         "recovered_s=0 note=a reader at 1 s per tile, 1 tile deep: the daemon drops no frame, files unchanged; the reader itself reports INCOMPLETE with the missing tiles ($(grep -o "INCOMPLETE.*" slow.out | head -1 | cut -c1-120))"
    ;;
  ros2-points)
    # A ROS 2 subscriber in its own process (dds_ros2_peer) reads each tile's sensor_msgs/PointCloud2 from
    # rt/line1/icid/points as raw CDR and checks it against the daemon's result files: layout, x, y, z in
    # metres on the object grid, NaN where unknown, confidence, intensity, every cell once, the TF frame,
    # and stamps that are acquisition times (within the scan's acquisition), not publish times.
    start_icid --set dds.ros2=true --set dds.ros2_prefix=line1/icid --set dds.ros2_frame_id=line1/scanner
    "$bin/dds_ros2_peer" "$domain" line1/icid line1/scanner "$dir/results" "$scan_wait" >peer.out 2>peer.err &
    peer=$!
    pids+=($peer)
    for _ in $(seq 100); do grep -q matched peer.out && break; sleep 0.1; done
    grep -q matched peer.out || { cat peer.out peer.err; exit 1; }
    scan 41
    rc=0; wait "$peer" || rc=$?
    cat peer.out peer.err
    test "$rc" -eq 0
    grep -q "scan $(last_id) ended" peer.out
    grep -q "ROS 2 rt/line1/icid/points" icid.log
    ;;
  bad-peers)
    # A writer of icid/v1/Tile with a different type never matches; malformed samples are refused with the
    # reason; ici-sub then assembles a real scan as if nothing happened.
    sub --out "$dir/sub" --count 1 --timeout "$scan_wait" >sub.out 2>sub.err &
    subpid=$!
    pids+=($subpid)
    "$bin/dds_wrong_type_peer" "$domain" | tee wrong.out
    grep -q "matched readers: 0" wrong.out
    "$bin/dds_malformed_peer" "$domain" | tee bad.out
    grep -q "sent 9 malformed samples to 1 reader" bad.out
    grep -q "sent 1 raw samples to 1 reader" bad.out
    start_icid
    wait_readers 1
    scan 41
    id=$(last_id)
    rc=0; wait "$subpid" || rc=$?
    cat sub.out sub.err
    test "$rc" -eq 0
    for why in "height: 10 values for a 4x4 tile" "tile -5, 0: out of range" "scan_id: '../../etc'" \
               "grid.pitch_mm: nan" "grid: 0x4 cells" "tile_side: 0" "lights\[0\].confidence: 3 values" \
               "normals: 5 values" "lights\[0\].name: '../x'"; do
      grep -q "rejected tile from 'impostor': $why" sub.err || { echo "no complaint: $why"; exit 1; }
    done
    # The older, shorter Tile (no grid) that Cyclone 0.10's dds_take would abort() on, sent over the wire
    # (docs/dds.md): ici-sub lived on to assemble the scan above. Cyclone 0.10.2's receive path drops it
    # before any reader (no complaint); should a Cyclone deliver it, ici-sub's own decoder must refuse it.
    if grep -q "rejected Tile sample of" sub.err; then
      grep -q "rejected Tile sample of [0-9]* bytes: CDR: the sample ends before member 6, a nested @appendable" \
        sub.err || { echo "the shorter Tile was refused for another reason"; exit 1; }
    fi
    compare "results/$id" "sub/$id"
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
