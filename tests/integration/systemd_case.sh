#!/usr/bin/env bash
# Checks the installed systemd files (tests/integration/systemd.cmake):
#   1. `cmake --install --component systemd` into a staging DESTDIR puts the unit and the sysusers file
#      where systemd looks for them, and the unit's ExecStart names the installed icid and config;
#   2. `systemd-analyze verify` reports nothing at all on the installed unit (any output fails);
#   3. `systemd-sysusers --dry-run` accepts the sysusers file;
#   4. `systemd-analyze security --offline=yes` prints the exposure score, which must stay ≤ the limit.
#
# verify insists that ExecStart's binary exists, and icid is installed to a path that does not exist on
# this machine. So the test stages one: the real icid when the build has it, otherwise a stand-in
# (/bin/true) under the unit's name, and verifies a copy of the installed unit whose ExecStart differs
# from it only by the DESTDIR prefix of the binary. Every other line is the installed one.
#
#   systemd_case.sh BUILD_DIR BIN_DIR WORK_DIR INSTALL_PREFIX FULL_BINDIR FULL_SYSCONFDIR MAX_EXPOSURE_X10
set -euo pipefail
build="$1" bin="$2" work="$3" prefix="$4" bindir="$5" sysconfdir="$6" maxExposure="$7"

if ! command -v systemd-analyze >/dev/null; then
  echo "systemd-analyze not installed: skipped"
  exit 77
fi
fail() {
  echo "FAIL: $*" >&2
  exit 1
}

rm -rf "$work"
mkdir -p "$work"
stage="$work/stage"
# DESTDIR always: this must never write into the real system.
DESTDIR="$stage" cmake --install "$build" --component systemd >"$work/install.log" 2>&1 ||
  { cat "$work/install.log"; fail "cmake --install --component systemd"; }

unit="$stage$prefix/lib/systemd/system/icid.service"
sysusers="$stage$prefix/lib/sysusers.d/icid.conf"
[[ -f "$unit" ]] || fail "unit not installed at ${unit#"$stage"}"
[[ -f "$sysusers" ]] || fail "sysusers file not installed at ${sysusers#"$stage"}"
grep -q '@[A-Z_]*@' "$unit" && fail "unconfigured @VARIABLE@ left in the installed unit"
expected="ExecStart=$bindir/icid --config $sysconfdir/icid/icid.yaml --set control.socket=%t/icid/icid.sock"
grep -qxF "$expected" "$unit" || fail "installed unit lacks '$expected'"

# The binary verify looks for.
mkdir -p "$stage$bindir"
if [[ -x "$bin/icid" ]]; then
  cp "$bin/icid" "$stage$bindir/icid"
  echo "staged the real icid"
else
  cp /bin/true "$stage$bindir/icid"
  echo "staged a stand-in for icid (not built yet)"
fi
mkdir -p "$work/verify"
verifyUnit="$work/verify/icid.service" # same file name: verify derives the unit name from it
sed "s|^ExecStart=$bindir/icid |ExecStart=$stage$bindir/icid |" "$unit" >"$verifyUnit"
grep -q "^ExecStart=$stage$bindir/icid " "$verifyUnit" || fail "could not point ExecStart at the staged binary"

echo "== systemd-analyze verify"
set +e
out="$(systemd-analyze verify "$verifyUnit" 2>&1)"
rc=$?
set -e
[[ -n "$out" ]] && echo "$out"
[[ $rc -eq 0 ]] || fail "systemd-analyze verify exited $rc"
[[ -z "$out" ]] && echo "no warnings" || fail "systemd-analyze verify printed warnings"

# ici-web.service (docs/web.md) the same way: verify silent, exposure within the limit.
webUnit="$stage$prefix/lib/systemd/system/ici-web.service"
[[ -f "$webUnit" ]] || fail "unit not installed at ${webUnit#"$stage"}"
[[ -f "$stage$sysconfdir/icid/ici-web.yaml" ]] || fail "ici-web.yaml not installed"
grep -qxF "ExecStart=$bindir/ici-web --config $sysconfdir/icid/ici-web.yaml" "$webUnit" ||
  fail "ici-web.service lacks its ExecStart"
if [[ -x "$bin/ici-web" ]]; then cp "$bin/ici-web" "$stage$bindir/ici-web"; else cp /bin/true "$stage$bindir/ici-web"; fi
sed "s|^ExecStart=$bindir/ici-web |ExecStart=$stage$bindir/ici-web |" "$webUnit" >"$work/verify/ici-web.service"
echo "== systemd-analyze verify ici-web.service"
set +e
out="$(systemd-analyze verify "$work/verify/ici-web.service" 2>&1)"
rc=$?
set -e
[[ -n "$out" ]] && echo "$out"
[[ $rc -eq 0 && -z "$out" ]] || fail "systemd-analyze verify of ici-web.service: exit $rc, printed the above"
echo "no warnings"
set +e
security="$(systemd-analyze security --offline=yes --threshold="$maxExposure" "$webUnit" 2>&1)"
rc=$?
set -e
echo "ici-web.service: $(echo "$security" | grep 'Overall exposure level')"
[[ $rc -eq 0 ]] || { echo "$security" | grep '✗'; fail "ici-web.service exposure above the limit"; }

echo "== systemd-sysusers --dry-run"
mkdir -p "$work/sysusers-root"
systemd-sysusers --dry-run --root="$work/sysusers-root" "$sysusers" || fail "systemd-sysusers rejects ${sysusers#"$stage"}"

echo "== systemd-analyze security --offline=yes"
set +e
security="$(systemd-analyze security --offline=yes --threshold="$maxExposure" "$unit" 2>&1)"
rc=$?
set -e
echo "$security" | grep '✗' || true # what still counts against the unit
score="$(echo "$security" | grep 'Overall exposure level' || true)"
[[ -n "$score" ]] || { echo "$security"; fail "no exposure score in the output"; }
echo "$score"
[[ $rc -eq 0 ]] || fail "exposure above $(awk "BEGIN { print $maxExposure / 10 }") (systemd-analyze security exited $rc)"
echo "PASS"
