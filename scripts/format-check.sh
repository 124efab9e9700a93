#!/usr/bin/env bash
# Checks that the C++ lines a change touches follow .clang-format (clang-format 14, Debian 12's
# `clang-format`, which install-deps.sh installs). Only changed lines are judged (git clang-format), so
# code that nobody touches is not reformatted wholesale.
# Usage: scripts/format-check.sh [BASE]    BASE: the commit the change starts from; default the merge base
#        with origin/main when that differs from HEAD, else HEAD~1 (a clean clone of main: its last commit).
#        scripts/format-check.sh --fix [BASE]   formats those lines in place instead.
set -euo pipefail
cd "$(dirname "$0")/.."
fix=0
if [[ "${1:-}" == --fix ]]; then fix=1; shift; fi
base="${1:-}"
if [[ -z "$base" ]]; then
  if mb=$(git merge-base HEAD origin/main 2>/dev/null) && [[ "$mb" != "$(git rev-parse HEAD)" ]]; then
    base=$mb
  elif git rev-parse -q --verify HEAD~1 >/dev/null; then
    base=HEAD~1
  else
    echo "format-check: no earlier commit to compare with; nothing to check"
    exit 0
  fi
fi
command -v git-clang-format >/dev/null || { echo "format-check: git-clang-format missing (apt install clang-format)" >&2; exit 2; }
exts=c,cc,cpp,h,hpp
if [[ $fix == 1 ]]; then
  git clang-format --extensions "$exts" --force "$base" || true
  exit 0
fi
# `git clang-format --diff` compares the working tree; on a clean checkout that is HEAD.
out=$(git clang-format --extensions "$exts" --diff "$base" 2>&1 || true)
if [[ -z "$out" || "$out" == *"no modified files to format"* || "$out" == *"clang-format did not modify any files"* ]]; then
  echo "format-check: the C++ lines changed since $(git rev-parse --short "$base") follow .clang-format"
  exit 0
fi
echo "$out"
echo "format-check: the lines above do not follow .clang-format; scripts/format-check.sh --fix $base formats them" >&2
exit 1
