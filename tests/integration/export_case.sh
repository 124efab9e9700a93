#!/usr/bin/env bash
# ici-export and preview.png on a real result: ici-sim renders a small scan, ici-recon reconstructs it,
# check_export.py exports it to PLY, PCD and CSV and reads each back with numpy (not icid's code),
# checks preview.png's layout and black unknown cells, and that a failed or partial result is refused.
# usage: export_case.sh BIN_DIR WORK_DIR
set -euo pipefail
bin="$1" work="$2"
mkdir -p "$work"
scan="$work/export-scan" out="$work/export-result"
rm -rf "$scan" "$out"
"$bin/ici-sim" ei-pyramid "$scan" --quiet --frames 48 --seed 3
"$bin/ici-recon" "$scan" "$out" --quiet
test -s "$out/preview.png"
"$bin/ici-export" --help | grep -q "min-confidence"
/usr/bin/python3 "$(dirname "$0")/check_export.py" "$bin" "$out" "$work"
