#!/usr/bin/env bash
# The layout rules of docs/architecture.md, checked on the tree: nothing in core/, sim/, drivers/ or
# daemon/ includes tools/; no source file there is over 900 lines (a file that grows past it is split
# where its parts' names say, as the matcher's kernels and the daemon's stages are).
set -euo pipefail
cd "$1"
fail=0
if hits=$(grep -rn --include='*.h' --include='*.cpp' '#include "tools/' core sim drivers daemon); then
  echo "includes of tools/ outside tools/:"; echo "$hits"; fail=1
fi
while read -r n f; do
  [[ "$f" == total ]] && continue
  if (( n > 900 )); then echo "$f: $n lines (over 900)"; fail=1; fi
done < <(find core sim drivers daemon \( -name '*.h' -o -name '*.cpp' \) -print0 | xargs -0 wc -l)
[[ $fail == 0 ]] && echo "layout ok: no tools/ includes; every source file in core/ sim/ drivers/ daemon/ at most 900 lines"
exit $fail
