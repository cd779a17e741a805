#!/usr/bin/env bash
# Cross-check the flight-log readers' record counts (`driftguard replay FILE
# --import-counts`) against pymavlink 2.4.50's DFReader (DataFlash .bin) and
# pyulog 1.3.0 (ULog .ulg) on the third-party logs in ../shared/data/reallogs
# (read in place, never copied), in a throw-away virtual environment. Exits
# non-zero on any mismatch (see scripts/logs_crosscheck.py); skips when the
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
