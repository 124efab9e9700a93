#!/usr/bin/env bash
# scripts/sanitize.sh asan|tsan [CTEST_ARGS...]: configures and builds one sanitizer preset (build-asan/ or
# build-tsan/, benchmarks off) and runs its ctest subset inside a private network namespace with only
# loopback up, as scripts/test.sh does for the release build. docs/sanitizers.md says what runs where.
#   asan  AddressSanitizer + LeakSanitizer + UndefinedBehaviorSanitizer over the unit and integration
#         tests except label `slow` (the accuracy cases); builds everything (the integration cases run
#         the icid, ici-ctl, ici-sim, ici-sub... binaries).
#   tsan  ThreadSanitizer over the label sanitize-tsan (the multithreaded unit tests); builds only the
#         target ici_sanitize_tsan, i.e. those tests.
# The test presets (CMakePresets.json) carry the label filter and the sanitizer options (halt on the
# first report; the suppression files in tests/sanitizers/; reports written to build-PRESET/sanitizer-logs/,
# which this script prints and fails on, so a report from a process expected to fail is not lost). Extra arguments go to ctest, e.g.
# `scripts/sanitize.sh tsan -R Ring`. ICID_BUILD_JOBS and ICID_TEST_JOBS default to nproc and 2.
# Prints the build and test times; exits non-zero if either fails.
set -euo pipefail
cd "$(dirname "$0")/.."
preset="${1:-}"
case "$preset" in
  asan) target=all ;;
  tsan) target=ici_sanitize_tsan ;;
  *) echo "scripts/sanitize.sh: unknown preset '${preset}' (expected asan or tsan)" >&2; exit 2 ;;
esac
shift
build_jobs="${ICID_BUILD_JOBS:-$(nproc)}"
test_jobs="${ICID_TEST_JOBS:-2}"

t0=$SECONDS
cmake --preset "$preset" >/dev/null
cmake --build --preset "$preset" --target "$target" -j"$build_jobs"
t1=$SECONDS
echo "sanitize.sh $preset: build ${target} took $((t1 - t0)) s"
logs="build-$preset/sanitizer-logs" # the presets' log_path: every report of every process lands here
rm -rf "$logs" && mkdir -p "$logs"
rc=0
unshare --net -- bash -c 'ip link set lo up && exec ctest --preset "$0" -j"$1" "${@:2}"' "$preset" "$test_jobs" "$@" ||
  rc=$?
echo "sanitize.sh $preset: tests took $((SECONDS - t1)) s (ctest exit $rc)"
# A report from a process whose failure a test expected (or from a helper the test ignores) still fails
# the run.
reports=$(find "$logs" -type f | sort)
if [ -n "$reports" ]; then
  for f in $reports; do echo "=== $f"; cat "$f"; done
  echo "sanitize.sh $preset: $(echo "$reports" | wc -l) sanitizer report file(s) in $logs" >&2
  rc=1
fi
exit "$rc"
