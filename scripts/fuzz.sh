#!/usr/bin/env bash
# Builds the libFuzzer targets (the fuzz preset, build-fuzz/) and runs each for SECONDS_PER_TARGET
# (default 30; `scripts/fuzz.sh 3600` for a longer run) on a copy of its seed corpus
# tests/fuzz/corpus/<target>/, so a run never grows the repository's corpus. Prints executions and
# crashes per target; a crash, sanitizer report, leak, hang (> 10 s on one input) or out-of-memory
# (> 2048 MB) leaves its input in build-fuzz/artifacts/<target>/ and makes the script exit 1.
# docs/fuzzing.md says what each target feeds and how to turn a finding into a regression test.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-30}"
# FUZZ_TARGETS="sub" scripts/fuzz.sh 600 runs one target only.
read -r -a targets <<<"${FUZZ_TARGETS:-config scan modbus sub}"

cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j"$(nproc)"

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
failed=0
for t in "${targets[@]}"; do
  artifacts="build-fuzz/artifacts/$t"
  rm -rf "$artifacts" && mkdir -p "$artifacts"
  cp -r "tests/fuzz/corpus/$t" "$work/$t"
  log="$work/$t.log"
  rc=0
  "build-fuzz/bin/fuzz_$t" -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$artifacts/" "$work/$t" >"$log" 2>&1 || rc=$?
  execs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)"
  found="$(find "$artifacts" -type f | wc -l)"
  echo "fuzz_$t: ${execs:-?} executions in ${seconds} s, $found crash(es)"
  if ((rc != 0 || found != 0)); then
    failed=1
    echo "fuzz_$t: exit status $rc; the end of its log:"
    tail -n 40 "$log"
    find "$artifacts" -type f -printf '  input kept: %p\n'
  fi
done
exit "$failed"
