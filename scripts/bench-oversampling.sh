#!/usr/bin/env bash
# Issue 8's numbers: the daemon against its OpenCV peer on the full-resolution EI preset, and the matching
# band's oversampling swept from 1 to full (speed on the full sensor, every accuracy metric on every
# preset of docs/accuracy.md, reduced resolution), the cost per object row at half the transport step, the
# matcher stage on 1 and 2 cores, and peak memory. Writes its section of docs/performance.md (between the
# bench-oversampling markers; scripts/bench.sh keeps it) and docs/oversampling.png. Not a test: a
# benchmark, about 20 minutes on the 2-core machine once its scans exist (30 the first time, rendering them).
#   scripts/bench-oversampling.sh [WORKDIR]            (default out/bench-oversampling)
#   BENCH_OS_FRAMES=64 BENCH_OS_LIST="1 2 4 8 full 4once 8once" scripts/bench-oversampling.sh
#   BENCH_OS_PRESETS="..." BENCH_OS_REPEATS="..." (default: scripts/accuracy-presets.sh)
# A list entry Nonce is oversampling N with each pair matched once (match.match_both_directions false).
# Presets written NAME@SEED are rendered with --seed SEED (the photo-* ones at seeds >= 100 are held out).
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-out/bench-oversampling}"
frames="${BENCH_OS_FRAMES:-64}"
list="${BENCH_OS_LIST:-1 2 4 8 full 4once 8once}"
# Every scene of docs/accuracy.md (scripts/accuracy-presets.sh), so that the choice below sees every target.
# shellcheck source=scripts/accuracy-presets.sh
source scripts/accuracy-presets.sh
presets="${BENCH_OS_PRESETS:-$ACCURACY_PRESETS}"
repeats="${BENCH_OS_REPEATS-$ACCURACY_REPEATS}"
presets="$(echo $presets)"
repeats="$(echo $repeats)"
# The --set arguments of a list entry: N, full or Nonce.
osargs() { # PREFIX ENTRY
  case $2 in
    *once) echo "--set $1match.oversampling=${2%once} --set $1match.match_both_directions=false" ;;
    *) echo "--set $1match.oversampling=$2" ;;
  esac
}
seed_args() { [[ $1 == *@* ]] && echo "--seed ${1#*@}" || true; }
bin=build/bin
[[ -x $bin/icid && -x $bin/bench_stereobm_scan ]] || scripts/build.sh
# Peak RSS comes from GNU time (Debian's time); the plot needs matplotlib (python3-matplotlib).
sudo=; [[ $(id -u) -eq 0 ]] || sudo=sudo
[[ -x /usr/bin/time ]] || $sudo apt-get install -y time >/dev/null
if ! /usr/bin/python3 -c 'import matplotlib' 2>/dev/null; then
  $sudo apt-get install -y python3-matplotlib >/dev/null || echo "bench-oversampling: no matplotlib: no plot"
fi
mkdir -p "$work"
started="$(date -u '+%Y-%m-%d %H:%M UTC')"
commit="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
[[ -n "$(git status --porcelain --untracked-files=no 2>/dev/null)" ]] && commit="$commit + uncommitted changes"

# Frames as PNG without compression, so that decoding weighs little on either side.
render() { # DIR ARGS...
  local dir=$1; shift
  [[ -f $dir/frames.csv ]] || "$bin/ici-sim" ei-pyramid-full "$dir" --quiet --png-compression 0 "$@"
}
render "$work/scan" --frames "$frames"
render "$work/scan-half" --frames $((2 * frames)) --set transport.speed_mm_s=36.5
# The preset as it is defined (its own frame count, 160): rows close while frames are still matched, as on
# a line; a short scan closes nearly every row at its end.
render "$work/scan-preset"

peer() { "$bin/bench_stereobm_scan" "$1" >"$work/$2.json"; cat "$work/$2.json"; }
daemon() { # NAME SCAN ARGS... (the command runs under $pin when set, e.g. taskset)
  local name=$1 scan=$2; shift 2
  rm -rf "$work/$name"
  /usr/bin/time -v -o "$work/$name.time" ${pin:-} "$bin/icid" --once --set camera.driver=replay \
    --set camera.replay.path="$scan" --set camera.replay.realtime=false --set output.dir="$work/$name" \
    --set control.socket="$work/icid.sock" --set log.level=warn "$@" | head -1
  cp "$(ls -d "$work/$name"/*/ | head -1)scan.json" "$work/$name.scan.json"
  rm -rf "$work/$name"
}

echo "== OpenCV peer (before)"
peer "$work/scan" peer1
for o in $list; do
  echo "== icid, oversampling $o"
  # shellcheck disable=SC2046
  daemon "icid-$o" "$work/scan" $(osargs recon. "$o")
done
echo "== OpenCV peer (after)"
peer "$work/scan" peer2
echo "== the whole preset: OpenCV peer, icid default, OpenCV peer"
peer "$work/scan-preset" peer-preset1
daemon icid-preset "$work/scan-preset"
peer "$work/scan-preset" peer-preset2
echo "== the whole preset, two scans back to back in one daemon (the second finds the large planes kept)"
/usr/bin/python3 scripts/scans-back-to-back.py "$bin" "$work/scan-preset" --scans 2 --work "$work/b2b" \
  | tee "$work/icid-preset-b2b.txt"
rm -rf "$work/b2b"
echo "== icid, default oversampling, half the transport step"
daemon icid-half "$work/scan-half"
echo "== icid, default oversampling, 1 core (taskset -c 0, one matcher)"
if taskset -c 0 true 2>/dev/null; then
  pin="taskset -c 0" daemon icid-1core "$work/scan" --set pipeline.matchers=1
fi

# Accuracy: every preset of docs/accuracy.md and the temporal noise of every repeat, per oversampling.
for p in $presets; do
  # shellcheck disable=SC2046
  [[ -f $work/$p.scan/frames.csv ]] || "$bin/ici-sim" "${p%@*}" "$work/$p.scan" --quiet $(seed_args "$p")
done
for p in $repeats; do
  for run in a b; do
    seed=1; [[ $run == b ]] && seed=2
    # shellcheck disable=SC2046
    [[ -f $work/$p.$run.scan/frames.csv ]] ||
      "$bin/ici-sim" "${p%@*}" "$work/$p.$run.scan" --quiet --set noise_seed=$seed $(seed_args "$p")
  done
done
scans() { for p in $presets; do echo "$p"; done; for p in $repeats; do echo "$p.a"; echo "$p.b"; done; }
for o in $list; do
  echo "== accuracy, oversampling $o"
  for p in $(scans); do
    rm -rf "$work/$p.$o"
    # shellcheck disable=SC2046
    /usr/bin/time -f "%e" -o "$work/$p.$o.seconds" "$bin/ici-recon" "$work/$p.scan" "$work/$p.$o" --quiet \
      $(osargs "" "$o") >/dev/null
  done
  for p in $presets; do "$bin/ici-eval" "$work/$p.scan" "$work/$p.$o" --json "$work/$p.$o.json" >/dev/null; done
  for p in $repeats; do
    "$bin/ici-eval" --repeat "$work/$p.a.scan" "$work/$p.a.$o" "$work/$p.b.scan" "$work/$p.b.$o" \
      --json "$work/$p.$o.repeat.json" >/dev/null
  done
done

REPEATS="$repeats" /usr/bin/python3 scripts/oversampling_table.py "$work" "$list" "$presets" "$started" "$commit" "$frames" \
  docs/performance.md docs/oversampling.png
echo "wrote docs/performance.md (oversampling section) and docs/oversampling.png"
