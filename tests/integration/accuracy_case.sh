#!/usr/bin/env bash
# One accuracy case: render a preset with ici-sim, reconstruct it with ici-recon, score it with
# ici-eval (our result beside the SGBM baseline, measured in the same run) and assert the numbers.
# usage: accuracy_case.sh BIN_DIR WORK_DIR PRESET "SIM ARGS" CHECK...
set -euo pipefail
bin="$1" work="$2" preset="$3" simargs="$4"
shift 4
mkdir -p "$work"
scan="$work/$preset.scan"
out="$work/$preset.result"
rm -rf "$scan" "$out"
# shellcheck disable=SC2086
"$bin/ici-sim" "$preset" "$scan" --quiet $simargs
"$bin/ici-recon" "$scan" "$out" --quiet
"$bin/ici-eval" "$scan" "$out" --json "$work/$preset.json"
/usr/bin/python3 "$(dirname "$0")/check_eval.py" "$work/$preset.json" "$@"
