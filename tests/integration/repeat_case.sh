#!/usr/bin/env bash
# Temporal noise: the same scene scanned twice with different sensor noise, each reconstructed, and
# the std of the difference / sqrt 2 compared with the SGBM baseline's on the same pair of scans.
# usage: repeat_case.sh BIN_DIR WORK_DIR PRESET MAX_RATIO
set -euo pipefail
bin="$1" work="$2" preset="$3" maxratio="$4"
mkdir -p "$work"
scan_and_reconstruct() { # RUN SEED
  rm -rf "$work/$preset.$1.scan" "$work/$preset.$1.result"
  "$bin/ici-sim" "$preset" "$work/$preset.$1.scan" --quiet --threads 1 --set noise_seed="$2"
  "$bin/ici-recon" "$work/$preset.$1.scan" "$work/$preset.$1.result" --quiet
}
# The two runs side by side (ici-recon is single-threaded; the case holds 2 of ctest's slots).
scan_and_reconstruct a 1 & pid_a=$!
scan_and_reconstruct b 2 & pid_b=$!
wait $pid_a
wait $pid_b
"$bin/ici-eval" --repeat "$work/$preset.a.scan" "$work/$preset.a.result" "$work/$preset.b.scan" \
  "$work/$preset.b.result" --json "$work/$preset.repeat.json"
/usr/bin/python3 "$(dirname "$0")/check_eval.py" "$work/$preset.repeat.json" \
  "ours_noise_mm <= $maxratio * sgbm_noise_mm" "pixels > 1000"
