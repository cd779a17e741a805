#!/usr/bin/env bash
# Interop: independent peers around `driftguard monitor` in a throw-away virtual
# environment (scripts/interop/monitor_pymavlink.py): a pymavlink-scripted autopilot
# feeds the monitor and decodes its STATUSTEXT, GNSS_INTEGRITY and commands; then
# MAVProxy (`--daemon`, installed with only what it needs headless: pymavlink,
# pyserial, numpy, defusedxml, pynmeagps; no GUI/map extras) sits between the SITL
# and the monitor and forwards a lockstep rehearsal. Bounded: 600 s in all.
set -euo pipefail
cd "$(dirname "$0")/../.."
TMP="$(mktemp -d "${TMPDIR:-/tmp}/driftguard-interop-monitor.XXXXXX")"
trap 'rm -rf "$TMP"' EXIT
# `driftguard monitor` keeps its state file under XDG_STATE_HOME by default: here,
# never in the user's home.
export XDG_STATE_HOME="$TMP/state"
python3 -m venv "$TMP/venv"
PIP=("$TMP/venv/bin/pip" install --quiet --disable-pip-version-check)
"${PIP[@]}" pymavlink==2.4.50 pyserial numpy defusedxml pynmeagps
"${PIP[@]}" --no-deps MAVProxy==1.8.75
cargo build --quiet --bin driftguard
bin="$(cargo metadata --format-version 1 --no-deps 2>/dev/null \
  | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/debug/driftguard"
timeout 600 "$TMP/venv/bin/python" scripts/interop/monitor_pymavlink.py \
  --bin "$bin" --workdir "$TMP/work" --mavproxy "$TMP/venv/bin/mavproxy.py"
