#!/usr/bin/env bash
# Regenerates docs/accuracy.md: every preset scene rendered, reconstructed and scored against its
# ground truth and the two-view OpenCV StereoSGBM baseline, measured in the same run (ici-eval).
# Usage: scripts/accuracy.sh [WORKDIR]        (default out/accuracy; reduced-resolution presets)
#        PRESETS="ei-pyramid-full" REPEATS="" scripts/accuracy.sh   (any preset list, e.g. the -full ones)
# A preset written NAME@SEED is rendered with --seed SEED. The photo-* presets at seed 1 are the tuning
# set; at seeds >= 100 they are held out of any tuning (docs/accuracy.md says which is which).
# REPEATS: presets scanned twice with different sensor noise (temporal noise, ici-eval --repeat).
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-out/accuracy}"
# shellcheck source=scripts/accuracy-presets.sh
source scripts/accuracy-presets.sh
presets="${PRESETS:-$ACCURACY_PRESETS}"
repeats="${REPEATS-$ACCURACY_REPEATS}"
mkdir -p "$work"
[[ -x build/bin/ici-recon ]] || scripts/build.sh
seed_args() { [[ $1 == *@* ]] && echo "--seed ${1#*@}" || true; }
for p in $presets; do
  echo "== $p"
  rm -rf "$work/$p.scan" "$work/$p.result"
  # shellcheck disable=SC2046
  build/bin/ici-sim "${p%@*}" "$work/$p.scan" --quiet $(seed_args "$p")
  build/bin/ici-recon "$work/$p.scan" "$work/$p.result" --quiet
  build/bin/ici-eval "$work/$p.scan" "$work/$p.result" --json "$work/$p.json" | tail -n +2
done
# Temporal noise: each repeat preset twice, same scene, different sensor noise.
for p in $repeats; do
  echo "== $p twice"
  for run in a b; do
    seed=1; [[ $run == b ]] && seed=2
    rm -rf "$work/$p.$run.scan" "$work/$p.$run.result"
    # shellcheck disable=SC2046
    build/bin/ici-sim "${p%@*}" "$work/$p.$run.scan" --quiet --set noise_seed=$seed $(seed_args "$p")
    build/bin/ici-recon "$work/$p.$run.scan" "$work/$p.$run.result" --quiet
  done
  build/bin/ici-eval --repeat "$work/$p.a.scan" "$work/$p.a.result" "$work/$p.b.scan" \
    "$work/$p.b.result" --json "$work/$p.repeat.json" | tail -n +2
done
# shellcheck disable=SC2086
REPEATS="$repeats" /usr/bin/python3 scripts/accuracy_table.py "$work" $presets > "${ACCURACY_MD:-docs/accuracy.md}"
echo "wrote ${ACCURACY_MD:-docs/accuracy.md}"
