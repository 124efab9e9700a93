# Sourced by scripts/accuracy.sh and scripts/bench-oversampling.sh: the scenes of docs/accuracy.md, so that
# both score the same table. A preset written NAME@SEED is rendered with --seed SEED; the photo-* presets
# at seeds >= 100 are held out of any tuning. Repeats: scanned twice with different sensor noise.
# shellcheck shell=bash disable=SC2034
ACCURACY_PRESETS="ei-pyramid ei-relief ei-sphere-jitter ei-steps sensors-trenches photo-pyramid photo-relief
  photo-sphere-jitter photo-trenches photo-pyramid@101 photo-relief@101 photo-sphere-jitter@101 photo-trenches@101
  photo-pyramid@102 photo-relief@102 photo-sphere-jitter@102 photo-trenches@102 photo-pyramid@103 photo-relief@103
  photo-sphere-jitter@103 photo-trenches@103 photo-pyramid@104 photo-relief@104 photo-sphere-jitter@104
  photo-trenches@104 photo-pyramid@105 photo-relief@105 photo-sphere-jitter@105 photo-trenches@105"
ACCURACY_REPEATS="ei-flat photo-flat photo-flat@101 photo-flat@102"
