#!/usr/bin/env bash
# ici-ctl against a ControlServer hosted by ctl_fake_icid: exit codes 0-4, the printed JSON, the socket
# file's life cycle (removed on stop, stale one replaced, one in use refused).
# usage: ctl_case.sh BIN_DIR WORK_DIR
set -euo pipefail
bin="$1" work="$2"
rm -rf "$work"
mkdir -p "$work"
sock="$work/icid.sock" out="$work/out" err="$work/err"
py=/usr/bin/python3
pid=""
trap '[ -n "$pid" ] && kill "$pid" 2>/dev/null || true' EXIT

fail() { echo "FAIL: $*"; echo "--- stdout"; cat "$out"; echo "--- stderr"; cat "$err"; exit 1; }
# expect RC CMD...: runs CMD with stdout/stderr in $out/$err and checks its exit status.
expect() {
  local want="$1"; shift
  local rc=0
  "$@" >"$out" 2>"$err" || rc=$?
  [ "$rc" -eq "$want" ] || fail "'$*' exited $rc, expected $want"
  passed=$((passed + 1))
}
ctl() { "$bin/ici-ctl" --socket "$sock" "$@"; }
# field KEY: the top-level member KEY of the JSON object printed on stdout (fails if it is not one line of JSON).
field() {
  "$py" -c 'import json,sys
lines = open(sys.argv[1]).read().splitlines()
assert len(lines) == 1, lines
v = json.loads(lines[0])[sys.argv[2]]
print(json.dumps(v) if isinstance(v, (bool, dict, list)) or v is None else v)' "$out" "$1" || fail "no JSON member $1"
}
has() { grep -qF -- "$1" "$err" || fail "stderr lacks '$1'"; }
start_daemon() { "$bin/ctl_fake_icid" "$sock" >"$work/daemon.log" 2>&1 & pid=$!; }
passed=0

# 3: nobody there.
expect 3 ctl status
has "ici-ctl: no icid listening on $sock (connect: No such file or directory)"
test ! -s "$out" || fail "stdout not empty without a daemon"

start_daemon
expect 0 ctl wait-state idle --timeout 10 # also waits for the daemon to come up
[ "$(field state)" = idle ] || fail "not idle"

expect 0 ctl status
for key in ok state scan_id part_id frames dropped tiles fault; do field "$key" >/dev/null; done
[ "$(field ok)" = true ] || fail "status not ok"

expect 0 ctl start --part 42
[ "$(field ok)" = true ] || fail "start not ok"
expect 0 ctl status
[ "$(field state)" = scanning ] && [ "$(field part_id)" = 42 ] || fail "not scanning part 42"

# 1: rejected, the daemon's reason on stderr and in the JSON.
expect 1 ctl start
[ "$(field ok)" = false ] || fail "rejected start printed ok"
[ "$(field error)" = "start: already scanning (state scanning)" ] || fail "wrong error"
has "ici-ctl: start: already scanning (state scanning)"

expect 0 ctl stop
expect 0 ctl wait-state idle --timeout 10 # processing, then idle
[ "$(field tiles)" = 6 ] || fail "tiles"

# 4: the state is not reached in time.
expect 4 ctl wait-state scanning --timeout 0.3
has "state is 'idle', not 'scanning'"
[ "$(field state)" = idle ] || fail "last status not printed"

# The toy daemon has no recipes: recipe 0 is a plain start, recipe 1 is refused by the daemon.
expect 1 ctl start --part 50 --recipe 1
has "start: no recipe 1"
expect 1 ctl abort
has "abort: no scan to abort (state idle)"
expect 0 ctl start --part 13 # the toy daemon faults on part 13
expect 0 ctl wait-state fault --timeout 5
[ "$(field fault)" = "camera lost" ] || fail "fault text"
expect 1 ctl start --part 1
has "start: not idle (state fault)"
expect 0 ctl reset
expect 0 ctl wait-state idle --timeout 5
expect 0 ctl health
[ "$(field uptime_s)" = 1 ] || fail "health"

# The socket from the environment, options in any order, --opt=value.
expect 0 env ICID_CONTROL_SOCKET="$sock" "$bin/ici-ctl" status
expect 0 "$bin/ici-ctl" status --timeout=2 --socket="$sock"

# 2: usage errors, nothing sent.
expect 0 ctl --help
grep -q "wait-state STATE" "$out" || fail "help"
expect 2 ctl
expect 2 ctl launch
has "unknown command 'launch'"
expect 2 ctl start --part x
expect 2 ctl start --part 4294967296
expect 2 ctl start --part
expect 2 ctl stop --part 3
expect 2 ctl start --recipe 65536
expect 2 ctl start --part 1 --recipe x
expect 2 ctl stop --recipe 1
expect 2 ctl status now
expect 2 ctl --timeout 0 status
expect 2 ctl --bogus status
expect 2 ctl wait-state
expect 0 ctl status
[ "$(field state)" = idle ] || fail "a usage error changed the state"

# A second daemon on the same socket is refused and leaves the first alone.
expect 1 "$bin/ctl_fake_icid" "$sock"
has "control socket $sock is in use by another icid"
expect 0 ctl status

# Stop: the socket file goes; 3 again.
kill -TERM "$pid"
wait "$pid" || fail "fake daemon exited $?"
pid=""
test ! -e "$sock" || fail "socket left after stop"
expect 3 ctl status

# A daemon killed hard leaves its socket: ici-ctl says nobody listens, the next daemon replaces it.
start_daemon
expect 0 ctl wait-state idle --timeout 10
{ kill -KILL "$pid" && wait "$pid"; } 2>/dev/null || true # (the shell's "Killed" notice is expected)
pid=""
test -S "$sock" || fail "no stale socket to test with"
expect 3 ctl status
has "(connect: Connection refused)"
start_daemon
expect 0 ctl wait-state idle --timeout 10
grep -q "replaced the stale socket" "$work/daemon.log" || fail "stale socket not reported"

echo "$passed passed, 0 failed"
