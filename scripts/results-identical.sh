#!/usr/bin/env bash
# Behaviour unchanged? Compares this tree's binaries (build/bin) with a reference build's, byte for byte:
# every reduced accuracy preset and ei-flat rendered by each ici-sim (the scans cmp'd file by file),
# reconstructed by each ici-recon, and a daemon run (icid --once on a replay of ei-pyramid), with every
# result raster (TIFF/PNG) cmp'd. result.yaml and scan.json are not compared (times, paths).
#   scripts/results-identical.sh REF_BIN [WORKDIR]
# e.g. the commit before a refactor:  git worktree add /tmp/ref ec52384 && (cd /tmp/ref && scripts/build.sh)
#                                     scripts/results-identical.sh /tmp/ref/build/bin
# Prints IDENTICAL or each file that differs; exits 1 when any does.
set -uo pipefail
cd "$(dirname "$0")/.."
ref_bin="${1:?usage: scripts/results-identical.sh REF_BIN [WORKDIR]}"
work="${2:-out/results-identical}"
presets="ei-pyramid ei-relief ei-sphere-jitter ei-steps sensors-trenches ei-flat"
[[ -x build/bin/icid ]] || scripts/build.sh
run_side() { # BIN DEST
  local bin=$1 dest=$2
  rm -rf "$dest" && mkdir -p "$dest/daemon"
  for p in $presets; do
    "$bin/ici-sim" "$p" "$dest/$p.scan" --quiet >/dev/null && "$bin/ici-recon" "$dest/$p.scan" "$dest/$p.result" --quiet >/dev/null ||
      echo "FAIL $bin on $p"
  done
  "$bin/icid" --once --set camera.driver=replay --set camera.replay.path="$dest/ei-pyramid.scan" \
    --set camera.replay.realtime=false --set output.dir="$dest/daemon" --set control.socket="$dest/icid.sock" \
    --set log.level=warn --set dds.enabled=false --set modbus.enabled=false >"$dest/daemon.log" 2>&1 ||
    echo "FAIL $bin: daemon (see $dest/daemon.log)"
}
run_side "$ref_bin" "$work/ref"
run_side "$(pwd)/build/bin" "$work/new"
fail=0
compare() { # REL_DIR FIND_ARGS...
  local rel=$1; shift
  [[ -d "$work/ref/$rel" ]] || { echo "MISSING $rel"; fail=1; return; }
  while IFS= read -r f; do
    cmp -s "$work/ref/$rel/$f" "$work/new/$rel/$f" || { echo "DIFF $rel/$f"; fail=1; }
  done < <(cd "$work/ref/$rel" && find . -type f "$@" | sort)
}
for p in $presets; do
  compare "$p.scan"
  compare "$p.result" \( -name '*.tif*' -o -name '*.png' \)
done
rd=$(cd "$work/ref/daemon" && ls -d */ | head -1) nd=$(cd "$work/new/daemon" 2>/dev/null && ls -d */ | head -1)
if [[ -z "$rd" || -z "$nd" ]]; then echo "FAIL: no daemon result"; fail=1; else
  mv "$work/new/daemon/$nd" "$work/new/daemon/$rd" 2>/dev/null || true # the scan ids carry the time
  compare "daemon/$rd" \( -name '*.tif*' -o -name '*.png' \)
fi
[[ $fail == 0 ]] && echo "IDENTICAL: every scan file and result raster of $presets and the daemon run equals $ref_bin's"
exit $fail
