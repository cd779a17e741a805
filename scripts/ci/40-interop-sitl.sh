#!/usr/bin/env bash
# Interop: pymavlink, installed into a throw-away virtual environment, talks
# to `driftguard-sitl serve` (scripts/interop/sitl_pymavlink.py: modes,
# commands, the GNSS streams) and decodes its sensor streams
# (scripts/interop/sitl_sensors_pymavlink.py: HIGHRES_IMU, SCALED_IMU,
# RAW_IMU, ATTITUDE, SCALED_PRESSURE in the MAVLink 2 dialect) and decodes it as
# PX4 (scripts/interop/sitl_px4_pymavlink.py: `serve --autopilot px4`, pymavlink's
# own PX4 mode decoder, PX4's default streams, bytewise parameters). Bounded:
# each script is killed after 300 s. Then ODOMETRY as the daemon sends it
# (scripts/interop/odometry_pymavlink.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
python3 -m venv "$TMP/venv"
"$TMP/venv/bin/pip" install --quiet --disable-pip-version-check pymavlink==2.4.50
cargo build --quiet -p driftguard-sitl
timeout 300 "$TMP/venv/bin/python" scripts/interop/sitl_pymavlink.py --sitl target/debug/driftguard-sitl
timeout 300 "$TMP/venv/bin/python" scripts/interop/sitl_sensors_pymavlink.py --sitl target/debug/driftguard-sitl
timeout 300 "$TMP/venv/bin/python" scripts/interop/sitl_px4_pymavlink.py --sitl target/debug/driftguard-sitl
# The daemon's ExternalNav output (issue 14) decoded by pymavlink: the daemon core's
# ODOMETRY and MAV_CMD_EXTERNAL_POSITION_ESTIMATE, recorded to a tlog by the test.
DRIFTGUARD_EXTNAV_TLOG="$TMP/extnav.tlog" cargo test --quiet --test daemon_extnav
timeout 300 "$TMP/venv/bin/python" scripts/interop/odometry_pymavlink.py "$TMP/extnav.tlog"
