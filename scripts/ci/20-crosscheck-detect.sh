#!/usr/bin/env bash
# Cross-check `driftguard detect` against the public Python references
# (hildensia's bayesian-changepoint-detection 0.2.dev1 for BOCPD posteriors,
# River 0.26 for Page-Hinkley alarms) in a throw-away virtual environment.
# Exits non-zero on any mismatch (see scripts/crosscheck_detect.py).
set -euo pipefail
cd "$(dirname "$0")/../.."

tmp="$(mktemp -d "${TMPDIR:-/tmp}/driftguard-xcheck-detect.XXXXXX")"
cleanup() { rm -rf "$tmp"; }
trap cleanup EXIT

python3 -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install --quiet --disable-pip-version-check \
  --pre "bayesian-changepoint-detection==0.2.dev1" "river==0.26.*" numpy scipy

cargo build --quiet --bin driftguard
bin="$(cargo metadata --format-version 1 --no-deps 2>/dev/null \
  | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/debug/driftguard"

"$tmp/venv/bin/python" scripts/crosscheck_detect.py "$bin" "$tmp/work"
