#!/usr/bin/env bash
# Interop: MAVSDK 4.1.0 (PyPI `mavsdk`, the native binding of the Dronecode C++
# library, API under mavsdk.asyncio) connects to the release `driftguard-sitl serve`
# as a ground station (scripts/interop/mavsdk_check.py): asks for each telemetry
# topic with set_rate_* as MAVSDK's users do with ArduPilot, then 11 subscriptions
# (position, home, gps_info, raw_gps, velocity_ned, attitude_euler, in_air, armed,
# flight_mode, battery, health) must each yield within 5 s with sensible values,
# AUTOPILOT_VERSION and the parameter protocol answer, and action.hold() / arm are
# acknowledged. Then the same check against `serve --autopilot px4` without any rate
# request (PX4 streams to a ground station unasked; PX4's modes, AUTOPILOT_VERSION
# 1.x, EKF2_* parameters in PX4's bytewise encoding). Then the ArduPilot script
# without the rate requests must FAIL on a subscription timeout: the check can
# fail. The virtual environment lives under the
# target directory (reused while it holds mavsdk 4.1.0). Each run is bounded by
# `timeout 120`; a pass takes a few seconds.
set -euo pipefail
cd "$(dirname "$0")/../.."
target="$(cargo metadata --format-version 1 --no-deps 2>/dev/null \
  | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')"
venv="$target/ci-venv/mavsdk-4.1.0"
if ! "$venv/bin/python" -c 'import sys, mavsdk; sys.exit(mavsdk.__version__ != "4.1.0")' 2>/dev/null; then
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check "mavsdk==4.1.0"
fi

cargo build --quiet --release -p driftguard-sitl
sitl="$target/release/driftguard-sitl"

tmp="$(mktemp -d "${TMPDIR:-/tmp}/driftguard-mavsdk.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

# MAVSDK logs to stderr; shown only when a run goes wrong.
if ! timeout 120 "$venv/bin/python" scripts/interop/mavsdk_check.py --sitl "$sitl" 2>"$tmp/mavsdk.err"; then
  cat "$tmp/mavsdk.err" >&2
  exit 1
fi

# PX4 streams unasked: the same check passes without set_rate_*.
if ! timeout 120 "$venv/bin/python" scripts/interop/mavsdk_check.py --sitl "$sitl" \
  --autopilot px4 --no-set-rate 2>"$tmp/mavsdk-px4.err"; then
  cat "$tmp/mavsdk-px4.err" >&2
  exit 1
fi

# A client that never asks for streams gets none (ArduCopter's SRn_* rates are 0):
# the check must fail, on a subscription that times out.
if timeout 120 "$venv/bin/python" scripts/interop/mavsdk_check.py --sitl "$sitl" --no-set-rate \
  >"$tmp/negative.out" 2>"$tmp/negative.err"; then
  cat "$tmp/negative.out"
  echo "FAIL 47-mavsdk: mavsdk_check.py passed without asking for the streams"
  exit 1
fi
if ! grep -q '^FAIL subscription .* (timed out)$' "$tmp/negative.out"; then
  cat "$tmp/negative.out" "$tmp/negative.err"
  echo "FAIL 47-mavsdk: the run without rate requests failed, but not on a subscription timeout"
  exit 1
fi
echo "ok   47-mavsdk: without set_rate_* the check fails as it must: $(grep -c '^FAIL subscription' "$tmp/negative.out") subscriptions time out"
