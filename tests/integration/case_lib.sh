# Sourced by the integration cases (daemon_case.sh, encoder_case.sh, dds_case.sh, ...) after they set
# `bin` and `dir`: a fresh working directory for the case, background processes killed on exit, and
# the helpers every case uses.
#   pids+=($!)      a background process to kill when the case ends, however it ends
#   ctl ARGS        ici-ctl on the case's control socket ($dir/icid.sock)
#   json EXPR       evaluates a Python expression over the JSON document on stdin (as d)
#   $scan_wait      seconds a case waits for a scan to end (or a subscriber for its scans) before it
#                   calls it hung: a hang guard only, below the cases' 300 s ctest TIMEOUT so that a
#                   hang fails with the case's own message. Under AddressSanitizer, beside other
#                   cases, a 48-frame scan of dds.identical has taken over 120 s.
rm -rf "$dir"
mkdir -p "$dir"
cd "$dir"
pids=()
cleanup() { for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done; }
trap cleanup EXIT
ctl() { "$bin/ici-ctl" --socket "$dir/icid.sock" "$@"; }
scan_wait=240
json() { /usr/bin/python3 -c "import json,sys; d=json.load(sys.stdin); print(eval(sys.argv[1]))" "$1"; }
