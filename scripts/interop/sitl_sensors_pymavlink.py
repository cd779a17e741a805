#!/usr/bin/env python3
"""Interop: the SITL's sensor streams decode in pymavlink (an independent
MAVLink implementation, MAVLink 2 dialect: MAVLINK20=1).

pymavlink listens on 127.0.0.1:<ephemeral> (udpin, port 0); `driftguard-sitl
serve` (hovering in GUIDED at the scenario's start) sends to it at 5x real
time. The script asks with MAV_CMD_SET_MESSAGE_INTERVAL for GPS_RAW_INT (24)
and SIM_STATE (108, the truth) every 200 ms (one per tick) and for
HIGHRES_IMU (105), SCALED_IMU (26), RAW_IMU (27), ATTITUDE (30) and
SCALED_PRESSURE (29) every 20 ms (every IMU sample at the default
imu_rate_hz = 50), then over INTERVALS whole GPS intervals checks
(docs/sensors.md):

- about 10 of each sensor message per GPS_RAW_INT, every one decoded;
- hover: HIGHRES_IMU zacc ~ -9.81 m/s^2 (body FRD), SCALED_IMU and RAW_IMU
  zacc ~ -1000 mG and RAW_IMU = SCALED_IMU sample by sample; |x/yacc|, the
  gyro rates, |roll| and |pitch| small; yaw in (-pi, pi];
- press_abs (SCALED_PRESSURE, HIGHRES_IMU abs_pressure) within a few hPa of
  the ISA pressure at the scenario's home altitude, and within 0.5 hPa of
  ISA at the true height (SIM_STATE alt); pressure_alt near that height;
  temperatures the ISA ones;
- time stamps strictly increasing per message, the last HIGHRES_IMU before
  a GPS_RAW_INT stamped with the fix's time_usec.

Every wait is bounded; exit status 0 only if every check passed, else one
line starting with FAIL.

Usage: sitl_sensors_pymavlink.py --sitl PATH/TO/driftguard-sitl [--scenario TOML]
"""
import argparse
import math
import os
import sys
import time
import tomllib

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: the v2 dialect
from pymavlink import mavutil  # noqa: E402

from sitl_peer import WAIT_S, Failure, check, command, recv, serving  # noqa: E402

INTERVALS = 20  # GPS intervals checked (4 s of world time)
M = mavutil.mavlink
SENSORS = {
    105: "HIGHRES_IMU",
    26: "SCALED_IMU",
    27: "RAW_IMU",
    30: "ATTITUDE",
    29: "SCALED_PRESSURE",
}
G0 = 9.80665
SAMPLES_PER_GPS = 10  # imu_rate_hz 50 x dt 0.2 s (the paper scenario's)


def isa_hpa(h_m):
    """ISA troposphere pressure (ICAO Doc 7488) at geopotential height h, hPa."""
    return 1013.25 * (1.0 - 2.25577e-5 * h_m) ** 5.25588


def stamp(msg):
    t = msg.get_type()
    return msg.time_usec if t in ("HIGHRES_IMU", "RAW_IMU") else msg.time_boot_ms * 1000


def checks(conn, home_alt_m):
    recv(conn, "HEARTBEAT")
    check(M.WIRE_PROTOCOL_VERSION == "2.0", "pymavlink uses the MAVLink 2 dialect")
    for msg_id, name in ((24, "GPS_RAW_INT"), (108, "SIM_STATE")):
        r = command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200000)
        check(r == M.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL({name} {msg_id}, 200 ms) accepted")
    for msg_id, name in SENSORS.items():
        r = command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20000)
        check(r == M.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL({name} {msg_id}, 20 ms) accepted")
    sim = recv(conn, "SIM_STATE")
    true_alt_m = sim.alt
    check(abs(true_alt_m - home_alt_m) < 60.0,
          f"SIM_STATE: true height {true_alt_m:.1f} m (home {home_alt_m:.1f} m)")

    # Start at a GPS_RAW_INT, then take INTERVALS whole intervals.
    recv(conn, "GPS_RAW_INT")
    recv(conn, "GPS_RAW_INT")
    types = list(SENSORS.values()) + ["GPS_RAW_INT"]
    per_interval = []  # {name: count} between consecutive fixes
    counts = {n: 0 for n in SENSORS.values()}
    seen = {n: [] for n in SENSORS.values()}
    last_highres_us = None
    fixes_stamped = 0
    deadline = time.monotonic() + WAIT_S * 3
    while len(per_interval) < INTERVALS:
        left = deadline - time.monotonic()
        if left <= 0:
            raise Failure(f"only {len(per_interval)} of {INTERVALS} GPS intervals within {WAIT_S * 3} s")
        msg = recv(conn, types, timeout=left)
        t = msg.get_type()
        if t == "GPS_RAW_INT":
            per_interval.append(counts)
            counts = {n: 0 for n in SENSORS.values()}
            if last_highres_us == msg.time_usec:
                fixes_stamped += 1
            last_highres_us = None
            continue
        counts[t] += 1
        seen[t].append(msg)
        if t == "HIGHRES_IMU":
            last_highres_us = msg.time_usec

    for name in SENSORS.values():
        n = [c[name] for c in per_interval]
        mean = sum(n) / len(n)
        check(abs(mean - SAMPLES_PER_GPS) <= 0.5 and min(n) >= SAMPLES_PER_GPS - 2,
              f"{name}: {mean:.2f} per GPS_RAW_INT (min {min(n)}, max {max(n)}) over {len(n)} fixes")
        st = [stamp(m) for m in seen[name]]
        check(all(b > a for a, b in zip(st, st[1:])),
              f"{name}: {len(st)} stamps strictly increasing")
    check(fixes_stamped >= INTERVALS - 2,
          f"last HIGHRES_IMU before a fix has its time_usec: {fixes_stamped}/{INTERVALS}")

    hr = seen["HIGHRES_IMU"]
    worst = max(abs(m.zacc + G0) for m in hr)
    check(worst < 0.5, f"HIGHRES_IMU: zacc ~ -9.81 m/s^2 (worst |zacc + g| {worst:.3f})")
    worst = max(max(abs(m.xacc), abs(m.yacc)) for m in hr)
    check(worst < 0.5, f"HIGHRES_IMU: |xacc|, |yacc| small (worst {worst:.3f} m/s^2)")
    worst = max(max(abs(m.xgyro), abs(m.ygyro), abs(m.zgyro)) for m in hr)
    check(worst < 0.1, f"HIGHRES_IMU: gyro rates small (worst {worst:.4f} rad/s)")
    check(all(m.fields_updated & 0x1A3F == 0x1A3F for m in hr),
          "HIGHRES_IMU: fields_updated flags acc, gyro, abs_pressure, pressure_alt, temperature")
    isa_home = isa_hpa(home_alt_m)
    isa_true = isa_hpa(true_alt_m)
    worst = max(abs(m.abs_pressure - isa_true) for m in hr)
    check(worst < 0.5 and all(abs(m.abs_pressure - isa_home) < 5.0 for m in hr),
          f"HIGHRES_IMU: abs_pressure {hr[-1].abs_pressure:.2f} hPa (ISA {isa_home:.2f} at home "
          f"{home_alt_m:.0f} m, {isa_true:.2f} at {true_alt_m:.1f} m; worst {worst:.3f})")
    worst = max(abs(m.pressure_alt - true_alt_m) for m in hr)
    check(worst < 5.0, f"HIGHRES_IMU: pressure_alt {hr[-1].pressure_alt:.1f} m (worst off {worst:.2f} m)")
    t_isa = 15.0 - 6.5e-3 * true_alt_m
    check(all(abs(m.temperature - t_isa) < 0.5 for m in hr),
          f"HIGHRES_IMU: temperature {hr[-1].temperature:.2f} degC (ISA {t_isa:.2f})")

    sc = seen["SCALED_IMU"]
    worst = max(abs(m.zacc + 1000) for m in sc)
    check(worst < 50, f"SCALED_IMU: zacc ~ -1000 mG (worst off {worst} mG)")
    check(all(abs(m.xacc) < 50 and abs(m.yacc) < 50 for m in sc), "SCALED_IMU: |xacc|, |yacc| < 50 mG")
    by_ms = {m.time_boot_ms: (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro) for m in sc}
    raw = seen["RAW_IMU"]
    pairs = [(by_ms.get(m.time_usec // 1000), (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro))
             for m in raw]
    matched = [p for p in pairs if p[0] is not None]
    check(len(matched) >= len(raw) - 2 and all(a == b for a, b in matched),
          f"RAW_IMU = SCALED_IMU sample by sample ({len(matched)} matched)")

    at = seen["ATTITUDE"]
    worst = max(max(abs(m.roll), abs(m.pitch)) for m in at)
    check(worst < 0.02, f"ATTITUDE: |roll|, |pitch| small (worst {math.degrees(worst):.3f} deg)")
    check(all(-math.pi - 1e-6 <= m.yaw <= math.pi + 1e-6 for m in at), "ATTITUDE: yaw in (-pi, pi]")

    sp = seen["SCALED_PRESSURE"]
    worst = max(abs(m.press_abs - isa_true) for m in sp)
    check(worst < 0.5 and all(abs(m.press_abs - isa_home) < 5.0 for m in sp),
          f"SCALED_PRESSURE: press_abs {sp[-1].press_abs:.2f} hPa (ISA {isa_home:.2f} at home, "
          f"{isa_true:.2f} at the true height; worst {worst:.3f})")
    check(all(m.press_diff == 0.0 for m in sp), "SCALED_PRESSURE: press_diff 0")
    check(all(abs(m.temperature - 100 * t_isa) < 50 for m in sp),
          f"SCALED_PRESSURE: temperature {sp[-1].temperature} cdegC")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sitl", required=True, help="path to driftguard-sitl")
    ap.add_argument("--scenario", default="fixtures/scenarios/paper.toml",
                    help="scenario TOML (its [home] alt_m gives the expected pressure)")
    args = ap.parse_args()
    with open(args.scenario, "rb") as f:
        home_alt_m = tomllib.load(f)["home"]["alt_m"]

    try:
        with serving(args.sitl, ("--scenario", args.scenario)) as conn:
            checks(conn, home_alt_m)
    except Failure as e:
        print(f"FAIL sitl_sensors_pymavlink: {e}")
        return 1
    print("sitl_sensors_pymavlink: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
