#!/usr/bin/env python3
"""Interop: pymavlink (an independent MAVLink implementation) decodes
`driftguard-sitl serve --autopilot px4`.

pymavlink listens on 127.0.0.1:<ephemeral> (udpin, port 0), the SITL sends to it
(udpout) at 5x real time as PX4. The script asks for nothing and checks that
HEARTBEAT says MAV_AUTOPILOT_PX4 and pymavlink's own PX4 decoder
(`mavutil.mode_string_v10`) names the mode OFFBOARD; that PX4's default streams
arrive unasked (GPS_RAW_INT, GLOBAL_POSITION_INT, ATTITUDE, ESTIMATOR_STATUS,
ALTITUDE); that DO_SET_MODE in PX4's encoding (param2 main mode, param3 sub mode) is
acknowledged and decoded as LOITER, RTL and back to OFFBOARD; and that the parameter
protocol answers EKF2_GPS_CTRL as an INT32 whose bytes carry 7 (PX4's bytewise
encoding). Every wait is bounded; exit status 0 only if every check passed.

Usage: sitl_px4_pymavlink.py --sitl PATH/TO/driftguard-sitl
"""
import argparse
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"  # before pymavlink's first import: the MAVLink 2 dialect

from sitl_peer import Failure, check, command, recv, serving  # noqa: E402


def checks(conn, mavutil):
    m = mavutil.mavlink
    hb = recv(conn, "HEARTBEAT")
    check(hb.autopilot == m.MAV_AUTOPILOT_PX4, "HEARTBEAT: MAV_AUTOPILOT_PX4")
    check(hb.type == m.MAV_TYPE_QUADROTOR, "HEARTBEAT: MAV_TYPE_QUADROTOR")
    check(mavutil.mode_string_v10(hb) == "OFFBOARD",
          f"pymavlink decodes the PX4 mode: {mavutil.mode_string_v10(hb)} (want OFFBOARD)")
    check(hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, "HEARTBEAT: armed")

    for name in ("GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE", "ESTIMATOR_STATUS", "ALTITUDE"):
        recv(conn, name)
        check(True, f"{name} streams without being asked")

    for main, sub, want in ((4, 3, "LOITER"), (4, 5, "RTL"), (6, 0, "OFFBOARD")):
        r = command(conn, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        check(r == m.MAV_RESULT_ACCEPTED, f"DO_SET_MODE({main}, {sub}) accepted")
        hb = recv(conn, "HEARTBEAT", cond=lambda h: mavutil.mode_string_v10(h) == want)
        check(True, f"next HEARTBEAT decoded by pymavlink as {want} (custom_mode {hb.custom_mode})")
    r = command(conn, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 0)
    check(r == m.MAV_RESULT_TEMPORARILY_REJECTED, "DO_SET_MODE(MANUAL) temporarily rejected (no RC)")

    conn.mav.param_request_read_send(1, 1, b"EKF2_GPS_CTRL", -1)
    pv = recv(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "EKF2_GPS_CTRL")
    check(pv.param_type == m.MAV_PARAM_TYPE_INT32, "EKF2_GPS_CTRL is an INT32")
    value = struct.unpack("<i", struct.pack("<f", pv.param_value))[0]
    check(value == 7, f"EKF2_GPS_CTRL bytewise = {value} (7: lon/lat, altitude, velocity)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sitl", required=True, help="path to driftguard-sitl")
    args = ap.parse_args()
    try:
        with serving(args.sitl, ["--autopilot", "px4"]) as conn:
            from pymavlink import mavutil

            checks(conn, mavutil)
    except Failure as e:
        print(f"FAIL {e}")
        sys.exit(1)
    print("ok   sitl_px4_pymavlink: every check passed")


if __name__ == "__main__":
    main()
