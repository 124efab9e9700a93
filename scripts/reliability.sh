#!/usr/bin/env bash
# Regenerates docs/reliability.md, the robustness record of issue 7, in one command:
#   1. the fault-injection cases (ctest label `fault`: tests/integration/faults_case.sh, dds_case.sh
#      slow-killed) inside a private network namespace with only loopback up; each prints a RELIABILITY
#      line, tabulated as fault case -> detected, reported on, data lost, recovered;
#   2. the libFuzzer targets for --fuzz-seconds each (scripts/fuzz.sh): executions and crashes per target;
#   3. the soak for --soak-seconds (scripts/soak.sh, which also rewrites docs/soak.md): duration, scans,
#      RSS, descriptors and threads at start and end, violations. --soak-seconds 0 runs no soak and
#      carries the numbers of the last one from docs/soak.md, saying so.
# Needs root (the disk cases mount tmpfs in a private mount namespace) and a release build
# (scripts/build.sh). Exit 1 when a fault case fails, a fuzz target finds something or the soak reports
# a violation; the table is written either way once the fault cases have run.
# usage: sudo scripts/reliability.sh [--fuzz-seconds N (60)] [--soak-seconds N (3600)] [-- extra ctest args]
set -euo pipefail
cd "$(dirname "$0")/.."
fuzz_s=60
soak_s=3600
ctest_args=()
while (($#)); do
  case "$1" in
    --fuzz-seconds) fuzz_s="$2"; shift 2 ;;
    --soak-seconds) soak_s="$2"; shift 2 ;;
    --) shift; ctest_args=("$@"); break ;;
    *) echo "reliability: unknown argument '$1' (usage: scripts/reliability.sh [--fuzz-seconds N] [--soak-seconds N] [-- ctest args])" >&2; exit 2 ;;
  esac
done
[[ "$fuzz_s" =~ ^[0-9]+$ && "$soak_s" =~ ^[0-9]+$ ]] || { echo "reliability: --fuzz-seconds and --soak-seconds take whole seconds" >&2; exit 2; }
[ -x build/bin/icid ] || { echo "reliability: no release build (build/bin/icid): run scripts/build.sh first" >&2; exit 2; }

faults_log=build/reliability.log
fuzz_log=build/reliability-fuzz.log
soak_log=build/reliability-soak.log
status=0

echo "reliability: fault cases (ctest -L fault)"
unshare --net -- bash -c 'ip link set lo up && exec ctest --test-dir build -L fault -j"${ICID_TEST_JOBS:-1}" -V "$@"' \
  ctest "${ctest_args[@]}" >"$faults_log" 2>&1 || {
  grep -E "Test +#|Passed|Failed|RELIABILITY" "$faults_log"; echo "reliability: a fault case failed (full log: $faults_log)"; exit 1; }

: >"$fuzz_log"
if ((fuzz_s > 0)); then
  echo "reliability: fuzzing, ${fuzz_s} s per target (scripts/fuzz.sh)"
  scripts/fuzz.sh "$fuzz_s" 2>&1 | tee "$fuzz_log" | grep -E "^fuzz_" || true
  grep -q "crash(es)" "$fuzz_log" || { echo "reliability: scripts/fuzz.sh printed no result (log: $fuzz_log)"; status=1; }
  grep -qE "exit status|input kept" "$fuzz_log" && status=1
fi

: >"$soak_log"
if ((soak_s > 0)); then
  echo "reliability: soak, ${soak_s} s (scripts/soak.sh; about $((soak_s / 60 + 2)) min)"
  scripts/soak.sh --duration "$soak_s" >"$soak_log" 2>&1 || { echo "reliability: the soak reported violations (log: $soak_log)"; status=1; }
fi

/usr/bin/python3 scripts/reliability_table.py --faults "$faults_log" --fuzz "$fuzz_log" --fuzz-seconds "$fuzz_s" \
  --soak-doc docs/soak.md --soak-ran "$soak_s" --out docs/reliability.md
exit "$status"
