#!/usr/bin/env bash
# Regenerates docs/accuracy.md: every preset scene rendered, reconstructed and scored against its
# ground truth and the two-view OpenCV StereoSGBM baseline, measured in the same run (ici-eval).
# Usage: scripts/accuracy.sh [WORKDIR]        (default out/accuracy; reduced-resolution presets)
#        PRESETS="ei-pyramid-full" scripts/accuracy.sh   (any preset list, e.g. the -full ones)
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-out/accuracy}"
presets="${PRESETS:-ei-pyramid ei-relief ei-sphere-jitter ei-steps sensors-trenches}"
mkdir -p "$work"
[[ -x build/bin/ici-recon ]] || scripts/build.sh
for p in $presets; do
  echo "== $p"
  rm -rf "$work/$p.scan" "$work/$p.result"
  build/bin/ici-sim "$p" "$work/$p.scan" --quiet
  build/bin/ici-recon "$work/$p.scan" "$work/$p.result" --quiet
  build/bin/ici-eval "$work/$p.scan" "$work/$p.result" --json "$work/$p.json" | tail -n +2
done
# Temporal noise: ei-flat twice, same scene, different sensor noise.
for run in a b; do
  seed=1; [[ $run == b ]] && seed=2
  rm -rf "$work/ei-flat.$run.scan" "$work/ei-flat.$run.result"
  build/bin/ici-sim ei-flat "$work/ei-flat.$run.scan" --quiet --set noise_seed=$seed
  build/bin/ici-recon "$work/ei-flat.$run.scan" "$work/ei-flat.$run.result" --quiet
done
build/bin/ici-eval --repeat "$work/ei-flat.a.scan" "$work/ei-flat.a.result" "$work/ei-flat.b.scan" \
  "$work/ei-flat.b.result" --json "$work/ei-flat.repeat.json" | tail -n +2
/usr/bin/python3 scripts/accuracy_table.py "$work" $presets > docs/accuracy.md
echo "wrote docs/accuracy.md"
