#!/usr/bin/env bash
# Runs the whole test suite (ctest) inside a private network namespace with only loopback up, so
# no test can reach or disturb a real network (the network rule in README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
# 3 jobs on 2 cores: most integration cases wait on sockets, timeouts and paced cameras, not the CPU;
# the CPU-heavy accuracy cases start first (COST) and take one slot each.
jobs="${ICID_TEST_JOBS:-3}"
exec unshare --net -- bash -c "ip link set lo up && ctest --preset release -j$jobs $*"
