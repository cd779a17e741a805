#!/usr/bin/env python3
"""Interop: MAVSDK (the Dronecode C++ MAVLink library, PyPI `mavsdk` 4.x, API under
`mavsdk.asyncio`) connects to `driftguard-sitl serve` as a ground station.

MAVSDK listens on udpin://127.0.0.1:<free port>; the SITL sends to it (udpout) in
real time, as ArduCopter (--autopilot ardupilot, the default) or as PX4
(--autopilot px4). As MAVSDK's users do with ArduPilot (whose stream rates default
to 0), the script first asks for each telemetry topic with `set_rate_*` (MAVSDK
sends MAV_CMD_SET_MESSAGE_INTERVAL); PX4 streams to a ground station unasked, so
47-mavsdk.sh runs the PX4 check with --no-set-rate. Then it subscribes to 11 topics
at once: position, home, gps_info, raw_gps, velocity_ned, attitude_euler, in_air,
armed, flight_mode, battery, health. Each must yield a value within --timeout (5 s).
Then: the values make sense (near home, a 3-D fix, armed, MAVSDK's OFFBOARD —
ArduCopter's GUIDED, PX4's OFFBOARD —, in the air, 16 V, health's local / global /
home position OK and armable), AUTOPILOT_VERSION says ArduPilot 4.x or PX4 1.x, the
parameter protocol answers (ArduPilot EK3_SRC2_POSXY = 6, PX4 EKF2_EV_CTRL = 5: set
to 0 and read back, set back; a float parameter), and a mode change (action.hold():
ArduCopter LOITER, PX4 AUTO.LOITER, MAVSDK's HOLD both) and an arm command are
acknowledged and seen in the telemetry.

Exit status 0 only if every check passed; each failure is one line starting with
"FAIL". --no-set-rate skips the rate requests (what a client that never asks gets:
against ArduPilot the topics that need a stream time out and the script fails —
47-mavsdk.sh runs it so to show the check can fail).

Usage: mavsdk_check.py --sitl PATH/TO/driftguard-sitl [--autopilot ardupilot|px4]
                       [--timeout 5] [--no-set-rate]
"""
import argparse
import asyncio
import socket
import subprocess
import sys
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode

TOPICS = [
    "position", "home", "gps_info", "raw_gps", "velocity_ned", "attitude_euler",
    "in_air", "armed", "flight_mode", "battery", "health",
]
# Topics that come with HEARTBEAT: no rate to set.
NO_RATE = {"armed", "flight_mode"}
RATE_HZ = 2.0
CALL_S = 10.0  # bound on every other MAVSDK call
# Per autopilot: the flight software's major version, an integer parameter with its
# value as the SITL starts, and a float parameter with its value.
AUTOPILOTS = {
    "ardupilot": {"major": 4, "int": ("EK3_SRC2_POSXY", 6), "float": ("VISO_POS_M_NSE", 0.2),
                  "start": "GUIDED", "hold": "LOITER"},
    "px4": {"major": 1, "int": ("EKF2_EV_CTRL", 5), "float": ("EKF2_EVP_NOISE", 0.1),
            "start": "OFFBOARD", "hold": "AUTO.LOITER"},
}


class Checks:
    def __init__(self):
        self.failures = []

    def check(self, cond, what):
        if cond:
            print(f"ok   {what}", flush=True)
        else:
            print(f"FAIL {what}", flush=True)
            self.failures.append(what)
        return cond


async def bounded(coro, what, timeout=CALL_S):
    """`coro`'s result, or (None, reason) when it fails or times out."""
    try:
        return await asyncio.wait_for(coro, timeout), None
    except asyncio.TimeoutError:
        return None, f"{what}: no answer within {timeout:g} s"
    except Exception as e:  # MAVSDK raises its own error types per plugin
        return None, f"{what}: {e!r}"


async def first_value(gen, timeout):
    """(value, seconds) of the first item of async generator `gen`, or (None, None)."""
    t0 = time.monotonic()

    async def first():
        async for v in gen:
            return v

    try:
        v = await asyncio.wait_for(first(), timeout)
        return v, time.monotonic() - t0
    except asyncio.TimeoutError:
        return None, None


async def wait_for_value(gen, cond, timeout):
    """The first item of `gen` satisfying `cond` within `timeout`, else None."""
    async def find():
        async for v in gen:
            if cond(v):
                return v

    try:
        return await asyncio.wait_for(find(), timeout)
    except asyncio.TimeoutError:
        return None


async def set_rates(c, tel):
    for topic in TOPICS:
        if topic in NO_RATE:
            continue
        _, err = await bounded(getattr(tel, f"set_rate_{topic}")(RATE_HZ), f"set_rate_{topic}")
        c.check(err is None, f"set_rate_{topic}({RATE_HZ:g} Hz) acknowledged" + (f" ({err})" if err else ""))


async def subscriptions(c, tel, timeout):
    gens = [getattr(tel, f"subscribe_{t}")() for t in TOPICS]
    results = await asyncio.gather(*[first_value(g, timeout) for g in gens])
    values = {}
    for topic, (v, dt) in zip(TOPICS, results):
        if c.check(v is not None, f"subscription {topic}: a value within {timeout:g} s"
                   + (f" ({dt:.2f} s)" if dt is not None else " (timed out)")):
            values[topic] = v
    answered = len(values)
    c.check(answered >= 10, f"{answered} of {len(TOPICS)} subscriptions answered (want >= 10)")
    return values


def check_values(c, v, ap):
    if "position" in v:
        p = v["position"]
        c.check(abs(p.latitude_deg - 52.07) < 0.01 and abs(p.longitude_deg + 0.63) < 0.01,
                f"position near home ({p.latitude_deg:.5f}, {p.longitude_deg:.5f}), "
                f"{p.relative_altitude_m:.1f} m above it")
    if "home" in v:
        h = v["home"]
        c.check(abs(h.latitude_deg - 52.07) < 1e-6 and abs(h.longitude_deg + 0.63) < 1e-6,
                f"home ({h.latitude_deg:.5f}, {h.longitude_deg:.5f})")
    if "gps_info" in v:
        g = v["gps_info"]
        c.check(int(g.fix_type) == 3 and g.num_satellites >= 4,
                f"gps_info: fix type {int(g.fix_type)} (3 = 3-D), {g.num_satellites} satellites")
    if "raw_gps" in v:
        r = v["raw_gps"]
        c.check(r.hdop > 0 and r.horizontal_uncertainty_m > 0,
                f"raw_gps: hdop {r.hdop:.2f}, h_acc {r.horizontal_uncertainty_m:.2f} m")
    if "armed" in v:
        c.check(v["armed"] is True, "armed (the episode starts armed)")
    if "flight_mode" in v:
        m = v["flight_mode"]
        c.check(m == FlightMode.OFFBOARD,
                f"flight mode {FlightMode(m).name} ({ap['start']} is MAVSDK's OFFBOARD)")
    if "in_air" in v:
        c.check(v["in_air"] is True, "in air (hovering at the start)")
    if "battery" in v:
        b = v["battery"]
        c.check(abs(b.voltage_v - 16.0) < 0.01, f"battery {b.voltage_v:.2f} V")
    if "health" in v:
        h = v["health"]
        c.check(h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok
                and h.is_armable,
                f"health: local position {h.is_local_position_ok}, global position "
                f"{h.is_global_position_ok}, home position {h.is_home_position_ok}, "
                f"armable {h.is_armable}")


async def check_version(c, system, ap):
    version, err = await bounded(InfoAsync(system).get_version(), "info.get_version")
    if c.check(err is None, "AUTOPILOT_VERSION answered" + (f" ({err})" if err else "")):
        c.check(version.flight_sw_major == ap["major"],
                f"flight software {version.flight_sw_major}.{version.flight_sw_minor}."
                f"{version.flight_sw_patch} (want {ap['major']}.x)")


async def check_params(c, system, ap):
    param = ParamAsync(system)
    name, start = ap["int"]
    v, err = await bounded(param.get_param_int(name), f"get_param_int({name})")
    c.check(err is None and v == start, f"{name} = {v} (want {start})" + (f" ({err})" if err else ""))
    _, err = await bounded(param.set_param_int(name, 0), f"set_param_int({name}, 0)")
    c.check(err is None, f"PARAM_SET {name} = 0 confirmed" + (f" ({err})" if err else ""))
    v, err = await bounded(param.get_param_int(name), f"get_param_int({name})")
    c.check(err is None and v == 0, f"{name} read back = {v} (kept)")
    _, err = await bounded(param.set_param_int(name, start), f"set_param_int({name}, {start})")
    c.check(err is None, f"{name} set back to {start}")
    name, want = ap["float"]
    f, err = await bounded(param.get_param_float(name), f"get_param_float({name})")
    c.check(err is None and f is not None and abs(f - want) < 1e-6, f"{name} = {f} (a float parameter)")


async def check_mode_change(c, tel, system, timeout, ap):
    action = ActionAsync(system)
    _, err = await bounded(action.hold(), "action.hold()")
    c.check(err is None, f"action.hold() acknowledged (DO_SET_MODE {ap['hold']})" + (f" ({err})" if err else ""))
    m = await wait_for_value(tel.subscribe_flight_mode(), lambda x: x == FlightMode.HOLD, timeout)
    c.check(m is not None, f"flight mode HOLD ({ap['hold']}) seen within {timeout:g} s")
    _, err = await bounded(action.arm(), "action.arm()")
    c.check(err is None, "action.arm() acknowledged" + (f" ({err})" if err else ""))
    a = await wait_for_value(tel.subscribe_armed(), lambda x: x is True, timeout)
    c.check(a is True, "still armed after the arm command")


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def run(args, c):
    port = free_udp_port()
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        sitl = subprocess.Popen(
            [args.sitl, "serve", "--connect", f"udpout:127.0.0.1:{port}", "--seed", "4",
             "--autopilot", args.autopilot],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            if not c.check(system is not None, "MAVSDK discovered the SITL's autopilot"):
                return
            tel = TelemetryAsync(system)
            if not args.no_set_rate:
                await set_rates(c, tel)
            values = await subscriptions(c, tel, args.timeout)
            ap = AUTOPILOTS[args.autopilot]
            check_values(c, values, ap)
            await check_version(c, system, ap)
            await check_params(c, system, ap)
            await check_mode_change(c, tel, system, args.timeout, ap)
        finally:
            sitl.terminate()
            try:
                _, err = sitl.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                sitl.kill()
                _, err = sitl.communicate(timeout=10)
            if sitl.returncode not in (0, -15) and err:
                sys.stderr.write(err.decode(errors="replace"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sitl", required=True, help="path to driftguard-sitl")
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds a subscription may take")
    ap.add_argument("--no-set-rate", action="store_true", help="do not ask for the streams")
    ap.add_argument("--autopilot", choices=sorted(AUTOPILOTS), default="ardupilot",
                    help="what the SITL presents itself as")
    args = ap.parse_args()
    c = Checks()
    t0 = time.monotonic()
    asyncio.run(run(args, c))
    dt = time.monotonic() - t0
    if c.failures:
        print(f"FAIL mavsdk_check ({args.autopilot}): {len(c.failures)} check(s) failed, "
              f"first: {c.failures[0]} ({dt:.0f} s)")
        sys.exit(1)
    print(f"ok   mavsdk_check ({args.autopilot}): every check passed ({dt:.0f} s)")


if __name__ == "__main__":
    main()
