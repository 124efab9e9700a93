#!/usr/bin/env bash
# The daemon's scan and fault log lines as structured journal entries (daemon/journal.h): a journald
# stand-in (journal_server.py) on /run/systemd/journal/socket, in a private mount namespace where a
# tmpfs hides the host's /run/systemd, decodes what sd_journal_sendv sends with the native protocol.
# One scan ends with a verdict, the next fails on a full output.dir (fault output): the entries carry
# SCAN_ID, PART_ID, VERDICT and FAULT, their MESSAGE is the console line, and the console lines are as
# they were. Root only (a mount namespace); skipped otherwise.
# usage: journal_case.sh BIN_DIR SOURCE_DIR WORK_DIR
set -euo pipefail
bin="$1" src="$2" work="$3"
if [ -z "${ICI_JOURNAL_MOUNTNS:-}" ]; then
  if ! unshare --mount --propagation private -- true 2>/dev/null; then
    echo "skipped: a private mount namespace needs root (CAP_SYS_ADMIN)"; exit 77
  fi
  ICI_JOURNAL_MOUNTNS=1 exec unshare --mount --propagation private -- "$0" "$@"
fi
dir="$work/journal"
umount "$dir/out" 2>/dev/null || true
source "$(dirname "${BASH_SOURCE[0]}")/case_lib.sh"
mkdir -p /run/systemd
mount -t tmpfs -o size=1m tmpfs /run/systemd # this namespace only
mkdir -p /run/systemd/journal
/usr/bin/python3 "$src/tests/integration/journal_server.py" /run/systemd/journal/socket "$dir/entries.jsonl" &
pids+=($!)
for _ in $(seq 50); do [ -S /run/systemd/journal/socket ] && break; sleep 0.1; done
test -S /run/systemd/journal/socket
mkdir -p out
mount -t tmpfs -o size=160m tmpfs out
"$bin/icid" --set 'camera.sim.overrides=["transport.frames=48"]' --set recon.tgv.iterations=60 \
  --set control.socket="$dir/icid.sock" --set modbus.enabled=false --set dds.enabled=false \
  --set output.dir="$dir/out" >log 2>&1 &
pids+=($!)
for _ in $(seq 150); do ctl status 2>/dev/null | grep -q '"camera_connected":true' && break; sleep 0.2; done
ctl start --part 7
ctl wait-state idle --timeout "$scan_wait"
ok=$(ctl status | json "d['last_scan']['scan_id']")
dd if=/dev/zero of=out/.fill bs=64k 2>/dev/null || true # until ENOSPC
ctl start --part 8
ctl wait-state fault --timeout "$scan_wait"
bad=$(ctl status | json "d['last_scan']['scan_id']")
sleep 0.5 # the last datagram reaches the stand-in
kill -TERM "${pids[-1]}"; wait "${pids[-1]}" || true
umount "$dir/out"
cat log
cat entries.jsonl
/usr/bin/python3 - "$dir/entries.jsonl" "$dir/log" "$ok" "$bad" <<'PY'
import json, sys
entries = [json.loads(l) for l in open(sys.argv[1])]
log = open(sys.argv[2]).read()
ok, bad = sys.argv[3], sys.argv[4]
def one(starts="", **want):
    hits = [e for e in entries if all(e.get(k) == v for k, v in want.items()) and e["MESSAGE"].startswith(starts)]
    assert len(hits) == 1, f"{len(hits)} entries with {want}; entries: {entries}"
    e = hits[0]
    assert e["SYSLOG_IDENTIFIER"] == "icid", e
    assert e["MESSAGE"] in log, f"MESSAGE is not a console line: {e['MESSAGE']!r}"
    return e
start = one(f"scan {ok} started (part 7", SCAN_ID=ok, PART_ID="7", PRIORITY="6", RECIPE="default")
assert "VERDICT" not in start and "FAULT" not in start, start
verdict = one(SCAN_ID=ok, PART_ID="7", SCAN_STATUS="ok")
assert verdict["VERDICT"] in ("pass", "fail", "none"), verdict
assert f"scan {ok} part 7 recipe 0 'default': verdict {verdict['VERDICT']}" in log, verdict
one(f"scan {bad} started (part 8", SCAN_ID=bad, PART_ID="8", PRIORITY="6", RECIPE="default")
failed = one(SCAN_ID=bad, FAULT="output", PRIORITY="3")
assert failed["PART_ID"] == "8" and failed["FAULT_CODE"] == "6", failed
assert "No space left on device" in failed["FAULT_MESSAGE"], failed
assert failed["MESSAGE"] == f"scan {bad} failed: {failed['FAULT_MESSAGE']} (output)", failed
assert one(SCAN_ID=bad, SCAN_STATUS="failed")["VERDICT"] == "fail"
assert all("CODE_FILE" not in e for e in entries), "a wrapper's source location is no use to a reader"
print(f"{len(entries)} journal entries; scan {ok}: verdict {verdict['VERDICT']}; scan {bad}: fault output")
PY
