#!/usr/bin/env bash
# The main job on the embedded default: render a preset scene with the simulator, reconstruct it
# offline and print the accuracy table against ground truth and the two-view SGBM baseline.
# Usage: scripts/demo.sh [PRESET] [WORKDIR]      (default: ei-pyramid, ./out/demo)
set -euo pipefail
cd "$(dirname "$0")/.."
preset="${1:-ei-pyramid}"
work="${2:-out/demo}"
rm -rf "$work/$preset" "$work/$preset-result"
mkdir -p "$work"
build/bin/ici-sim "$preset" "$work/$preset"
build/bin/ici-recon "$work/$preset" "$work/$preset-result"
build/bin/ici-eval "$work/$preset" "$work/$preset-result"
