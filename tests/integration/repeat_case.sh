#!/usr/bin/env bash
# Temporal noise: the same scene scanned twice with different sensor noise, each reconstructed, and
# the std of the difference / sqrt 2 compared with the SGBM baseline's on the same pair of scans.
# usage: repeat_case.sh BIN_DIR WORK_DIR PRESET MAX_RATIO
set -euo pipefail
bin="$1" work="$2" preset="$3" maxratio="$4"
mkdir -p "$work"
for run in a b; do
  seed=1; [[ $run == b ]] && seed=2
  rm -rf "$work/$preset.$run.scan" "$work/$preset.$run.result"
  "$bin/ici-sim" "$preset" "$work/$preset.$run.scan" --quiet --set noise_seed=$seed
  "$bin/ici-recon" "$work/$preset.$run.scan" "$work/$preset.$run.result" --quiet
done
"$bin/ici-eval" --repeat "$work/$preset.a.scan" "$work/$preset.a.result" "$work/$preset.b.scan" \
  "$work/$preset.b.result" --json "$work/$preset.repeat.json"
/usr/bin/python3 "$(dirname "$0")/check_eval.py" "$work/$preset.repeat.json" \
  "ours_noise_mm <= $maxratio * sgbm_noise_mm" "pixels > 1000"
