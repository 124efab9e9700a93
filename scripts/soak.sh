#!/usr/bin/env bash
# Soak (outside ctest; docs/reliability.md#soak, numbers in docs/soak.md): icid on the simulated camera of
# its embedded config (config/icid.yaml: scene ei-pyramid, TGV, DDS on loopback) scans back to back over
# the control socket for an hour (default) or --duration S seconds or --scans N scans, while mbpoll reads
# the 25 input registers every 100 ms as a PLC would and ici-sub assembles every scan from DDS. Every 10 s
# it samples icid's RSS, open file descriptors and threads (/proc). It fails (exit 1, each violation
# printed) when a scan is not ok or incomplete on either side, a scan's frame counters disagree (acquired !=
# matched + dropped), ici-sub's scan.json differs from the daemon's, mbpoll misses an answer, Modbus input
# 21-22 disagrees with the scans run, or RSS, fds or threads are not flat after the warm-up (scripts/soak.py
# says exactly what that means). Writes out/soak/soak.md and docs/soak.md.
# usage: scripts/soak.sh [--duration S | --scans N] [--set KEY=VALUE]... [--work DIR] [--doc FILE]
# Needs a release build (scripts/build.sh, or cmake --build build --target icid ici-sub) and mbpoll.
set -euo pipefail
cd "$(dirname "$0")/.."
# Sockets (Modbus, DDS, the control socket) only ever on loopback, in a private network namespace.
if [ -z "${ICID_SOAK_NETNS:-}" ]; then
  exec env ICID_SOAK_NETNS=1 unshare --net -- bash -c 'ip link set lo up && exec "$0" "$@"' "$PWD/scripts/soak.sh" "$@"
fi
args=("$@")
doc=docs/soak.md
for a in "$@"; do [ "$a" = "--doc" ] && doc=""; done
exec /usr/bin/python3 scripts/soak.py ${doc:+--doc "$doc"} "${args[@]}"
