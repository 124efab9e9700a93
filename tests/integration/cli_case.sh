#!/usr/bin/env bash
# Command-line behaviour of ici-recon on bad input.
# usage: cli_case.sh BIN_DIR WORK_DIR CASE
set -euo pipefail
bin="$1" work="$2" case="$3"
mkdir -p "$work"
scan="$work/cli-$case" out="$work/cli-$case.out" err="$work/cli-$case.err"
rm -rf "$scan" "$out"
case "$case" in
  telecentric)
    # Refused with the reason, never answered with zeros; no result directory is left looking complete.
    "$bin/ici-sim" ei-flat "$scan" --quiet --frames 24 --telecentric
    if "$bin/ici-recon" "$scan" "$out" --quiet 2>"$err"; then echo "telecentric scan accepted"; exit 1; fi
    cat "$err"
    grep -q "no parallax" "$err"
    test ! -e "$out/result.yaml"
    ;;
  bad-light)
    # frames.csv line 5 names light 9 of a 4-light scan: the message names file, line and field.
    "$bin/ici-sim" ei-flat "$scan" --quiet --frames 12
    sed -i '5s/^\([0-9]*,[0-9]*\),[0-9]*,/\1,9,/' "$scan/frames.csv"
    if "$bin/ici-recon" "$scan" "$out" --quiet 2>"$err"; then echo "bad scan accepted"; exit 1; fi
    cat "$err"
    grep -q "frames.csv:5" "$err"
    grep -q "light" "$err"
    ;;
  bad-config)
    "$bin/ici-sim" ei-flat "$scan" --quiet --frames 12
    printf 'match:\n  windows: [5, 9]\n  search_pxx: 2\n' >"$work/bad-recon.yaml"
    if "$bin/ici-recon" "$scan" "$out" --config "$work/bad-recon.yaml" --quiet 2>"$err"; then exit 1; fi
    cat "$err"
    grep -q "bad-recon.yaml:3: match.search_pxx: unknown key" "$err"
    ;;
  oversampling)
    # A band the field of view cannot hold at the scan's step: refused with both numbers, no result left.
    "$bin/ici-sim" ei-flat "$scan" --quiet --frames 24
    if "$bin/ici-recon" "$scan" "$out" --quiet --set match.oversampling=64 2>"$err"; then
      echo "oversampling 64 accepted on a 240-row sensor"; exit 1
    fi
    cat "$err"
    grep -q "match.oversampling 64" "$err"
    grep -q "of the field of view's 240 rows" "$err"
    test ! -e "$out/result.yaml"
    ;;
  *) echo "unknown case $case"; exit 2 ;;
esac
echo "1 passed, 0 failed"
