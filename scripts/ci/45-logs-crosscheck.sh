#!/usr/bin/env bash
# Cross-check the flight-log readers' record counts (`driftguard replay FILE
# --import-counts`) against pymavlink 2.4.50's DFReader (DataFlash .bin) and
# pyulog 1.3.0 (ULog .ulg) on the third-party logs in ../shared/data/reallogs
# (read in place, never copied), in a throw-away virtual environment. Exits
# non-zero on any mismatch (see scripts/logs_crosscheck.py); then pymavlink decodes
# the tlog export of three logs (scripts/interop/export_pymavlink.py). Skips when the
# logs are absent.
set -euo pipefail
cd "$(dirname "$0")/../.."
repo="$(pwd)"
data="${DRIFTGUARD_DATA:-$repo/../shared/data}"
if [ ! -d "$data/reallogs" ]; then
  echo "45-logs-crosscheck: ${DRIFTGUARD_DATA:-../shared/data}/reallogs absent, skipped"
  exit 0
fi

tmp="$(mktemp -d "${TMPDIR:-/tmp}/driftguard-xcheck-logs.XXXXXX")"
cleanup() { rm -rf "$tmp"; }
trap cleanup EXIT

python3 -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install --quiet --disable-pip-version-check \
  "pymavlink==2.4.50" "pyulog==1.3.0"

cargo build --quiet --bin driftguard
bin="$(cargo metadata --format-version 1 --no-deps 2>/dev/null \
  | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/debug/driftguard"

"$tmp/venv/bin/python" scripts/logs_crosscheck.py "$bin" "$data"

# The tlog export of a DataFlash and a ULog log, decoded by pymavlink.
"$tmp/venv/bin/python" scripts/interop/export_pymavlink.py "$bin" "$tmp/export" \
  "$data/reallogs/erle_pxf_copter_10-11-2014_104.BIN" \
  "$data/reallogs/log_0036_mechanical_failure.bin" \
  "$data/reallogs/sample_px4_events.ulg"
