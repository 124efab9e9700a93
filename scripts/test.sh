#!/usr/bin/env bash
# Runs the whole test suite (ctest) inside a private network namespace with only loopback up, so
# no test can reach or disturb a real network (the network rule in README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="${ICID_TEST_JOBS:-2}"
exec unshare --net -- bash -c "ip link set lo up && ctest --preset release -j$jobs $*"
