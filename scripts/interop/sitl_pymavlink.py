#!/usr/bin/env python3
"""Interop: pymavlink (an independent MAVLink implementation) flies
`driftguard-sitl serve`.

pymavlink listens on 127.0.0.1:<ephemeral> (udpin, port 0), the SITL sends
to it (udpout) at 5x real time. The script requests streams with
MAV_CMD_SET_MESSAGE_INTERVAL, decodes HEARTBEAT, GPS_RAW_INT (with its
extension fields), ADSB_VEHICLE and SIM_STATE, changes the mode with
MAV_CMD_DO_SET_MODE (once from a MAVLink 1 frame, pymavlink's default
protocol) and sees it in the next HEARTBEAT, switches the EKF source with
MAV_CMD_SET_EKF_SOURCE_SET, streams ODOMETRY (issue 14: ArduPilot's frame
labels) and sees the estimator follow it and say so, then dead-reckon when it
stops, and checks an unknown command is UNSUPPORTED.
Every wait is bounded; exit status 0 only if every check passed.

Usage: sitl_pymavlink.py --sitl PATH/TO/driftguard-sitl
"""
import argparse
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v10 import ardupilotmega as v10

from sitl_peer import WAIT_S, Failure, check, command, recv, serving

M = mavutil.mavlink


def checks(conn):
    hb = recv(conn, "HEARTBEAT")
    check(hb.type == M.MAV_TYPE_QUADROTOR, "HEARTBEAT: MAV_TYPE_QUADROTOR")
    check(hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA, "HEARTBEAT: MAV_AUTOPILOT_ARDUPILOTMEGA")
    check(hb.custom_mode == 4, "HEARTBEAT: starts in GUIDED (4)")
    check(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "HEARTBEAT: armed")

    for msg_id in (24, 246, 108):
        r = command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200000)
        check(r == M.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL({msg_id}) accepted")

    gps = recv(conn, "GPS_RAW_INT")
    check(gps.fix_type == 3, "GPS_RAW_INT: 3D fix")
    check(abs(gps.lat * 1e-7 - 52.07) < 0.01 and abs(gps.lon * 1e-7 + 0.63) < 0.01,
          f"GPS_RAW_INT: position near home ({gps.lat * 1e-7:.5f}, {gps.lon * 1e-7:.5f})")
    check(getattr(gps, "h_acc", 0) > 0, f"GPS_RAW_INT: extension h_acc = {getattr(gps, 'h_acc', None)} mm")
    nvf = recv(conn, "NAMED_VALUE_FLOAT", cond=lambda n: n.name.rstrip("\0") == "GPS_NSAT")
    check(nvf.value >= 4, f"NAMED_VALUE_FLOAT GPS_NSAT = {nvf.value:.0f}")
    adsb = recv(conn, "ADSB_VEHICLE")
    check(adsb.ICAO_address == 0xABC123, f"ADSB_VEHICLE: ICAO {adsb.ICAO_address:06X}")
    sim = recv(conn, "SIM_STATE")
    check(abs(sim.lat - 52.07) < 0.01, f"SIM_STATE: truth lat {sim.lat:.5f}")

    # DO_SET_MODE LOITER (5) in a MAVLink 1 frame.
    mav1 = v10.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav1.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 5, 0, 0, 0, 0, 0).pack(mav1)
    check(frame[0] == 0xFE, "sending DO_SET_MODE as MAVLink 1")
    conn.write(frame)
    ack = recv(conn, "COMMAND_ACK", cond=lambda a: a.command == M.MAV_CMD_DO_SET_MODE)
    check(ack.result == M.MAV_RESULT_ACCEPTED, "DO_SET_MODE(LOITER) accepted")
    check(recv(conn, "HEARTBEAT").custom_mode == 5, "next HEARTBEAT: LOITER (5)")

    r = command(conn, M.MAV_CMD_DO_SET_MODE, 1, 6)
    check(r == M.MAV_RESULT_ACCEPTED, "DO_SET_MODE(RTL) accepted (MAVLink 2)")
    check(recv(conn, "HEARTBEAT").custom_mode == 6, "next HEARTBEAT: RTL (6)")

    r = command(conn, 42007, 2)
    check(r == M.MAV_RESULT_ACCEPTED, "SET_EKF_SOURCE_SET(2) accepted")
    text = recv(conn, "STATUSTEXT")
    check("inertial" in text.text, f"STATUSTEXT: {text.text!r}")

    # Issue 14: ODOMETRY encoded by pymavlink as a companion sends it to ArduPilot
    # (frame_id MAV_FRAME_LOCAL_FRD, child MAV_FRAME_BODY_FRD, identity q, NED about
    # home); source set 2 navigates on it while fresh and says so in EKF3's words.
    r = command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200000)
    check(r == M.MAV_RESULT_ACCEPTED, "SET_MESSAGE_INTERVAL(33) accepted")
    north, east = 300.0, -400.0
    nan = float("nan")
    cov = [0.0] * 21
    cov[0], cov[6], cov[11] = 4.0, 4.0, 9.0
    cov[15] = cov[18] = cov[20] = nan

    def odometry():
        conn.mav.odometry_send(
            int(time.monotonic() * 1e6), M.MAV_FRAME_LOCAL_FRD, M.MAV_FRAME_BODY_FRD,
            north, east, -20.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, nan, nan, nan,
            cov, cov, reset_counter=1)

    said = None
    pos = None
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline and (said is None or pos is None):
        odometry()  # every 20 ms: 0.1 s of simulated time at 5x
        m = conn.recv_match(type=["STATUSTEXT", "GLOBAL_POSITION_INT"], blocking=True,
                            timeout=0.02)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT" and "external nav" in m.text:
            said = m.text
        if m.get_type() == "GLOBAL_POSITION_INT" and said is not None:
            pos = m
    check(said == "EKF3 IMU0 is using external nav data", f"STATUSTEXT: {said!r}")
    check(pos is not None and abs(pos.relative_alt - 20000) < 500,
          f"GLOBAL_POSITION_INT follows the ODOMETRY height ({getattr(pos, 'relative_alt', None)} mm)")
    # Home is at (52.07, -0.63): 300 m north is +0.0027 deg, 400 m west -0.0059 deg.
    check(abs(pos.lat * 1e-7 - (52.07 + 300.0 / 111_250.0)) < 2e-4
          and abs(pos.lon * 1e-7 - (-0.63 - 400.0 / 68_500.0)) < 3e-4,
          f"GLOBAL_POSITION_INT follows the ODOMETRY ({pos.lat * 1e-7:.5f}, {pos.lon * 1e-7:.5f})")
    text = recv(conn, "STATUSTEXT", cond=lambda t: "stopped aiding" in t.text)
    check(text.text == "EKF3 IMU0 stopped aiding", f"stream stopped: STATUSTEXT {text.text!r}")

    r = command(conn, M.MAV_CMD_DO_PARACHUTE, 0)
    check(r == M.MAV_RESULT_UNSUPPORTED, "unknown command: MAV_RESULT_UNSUPPORTED")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sitl", required=True, help="path to driftguard-sitl")
    args = ap.parse_args()

    try:
        with serving(args.sitl) as conn:
            checks(conn)
    except Failure as e:
        print(f"FAIL {e}")
        return 1
    print("sitl_pymavlink: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
