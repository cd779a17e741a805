"""Interop: independent MAVLink peers around `driftguard monitor`.

Phase 1 (always): a pymavlink-scripted autopilot (system 1, component 1, MAVLink 2,
the `all` dialect) feeds `driftguard monitor --mode fly` over loopback UDP: it answers
the monitor's commands with COMMAND_ACK, HOME_POSITION on request, streams
GPS_RAW_INT / GLOBAL_POSITION_INT (one fix per monitor tick), jumps the fixes by 50 m
at fix 60, and decodes what the monitor sends: HEARTBEAT (component 191, onboard
controller), SET_MESSAGE_INTERVAL / REQUEST_MESSAGE (the inertial streams of issue 13
are refused as unsupported: the monitor must fall back HIGHRES_IMU -> SCALED_IMU ->
RAW_IMU, tick anyway and say "ins unavailable"), velocity setpoints,
NAMED_VALUE_FLOAT q, GNSS_INTEGRITY, STATUSTEXT (the alarm, if the tick raises one,
and "monitor stopping" after SIGINT).

Phase 2 (with --mavproxy): `mavproxy.py --daemon` between the SITL and the monitor
forwards a working lockstep rehearsal (`driftguard rehearse --sitl-connect ...
--monitor-connect ...`).

Every wait is bounded; exits non-zero on the first failed check."""
import argparse
import os
import signal
import socket
import subprocess
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

DEADLINE_S = 60.0
# HIGHRES_IMU, SCALED_IMU, RAW_IMU, ATTITUDE, SCALED_PRESSURE (issue 13): optional.
INERTIAL_IDS = (105, 26, 27, 30, 29)


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def fail(msg):
    print(f"FAIL: {msg}", flush=True)
    sys.exit(1)


def phase_pymavlink(bin_path, workdir):
    port = free_port()
    log = os.path.join(workdir, "decisions.jsonl")
    mon = subprocess.Popen(
        [bin_path, "monitor", "--connect", f"udpin:127.0.0.1:{port}", "--mode", "fly",
         "--response", "ekf-source", "--decision-log", log, "--log", "warn"])
    try:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                          source_component=1, dialect="all")
        m = conn.mav
        home = (52.07, -0.63, 110.0)
        seen = {"hb191": False, "gps_interval": False, "home_request": False,
                "setpoint": 0, "q": 0, "integrity": set(), "texts": [], "ekf_cmd": False,
                "inertial_asked": set()}
        fixes = 0
        streaming = False
        waiting_tick = False
        last_hb = 0.0
        t_end = time.time() + DEADLINE_S

        def heartbeat():
            m.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR,
                             mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                             mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                             | mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 4,
                             mavutil.mavlink.MAV_STATE_ACTIVE)

        def send_fix(i):
            north_m = 1.0 * i
            east_m = 50.0 if i >= 60 else 0.0
            lat = home[0] + north_m / 111_320.0
            lon = home[1] + east_m / (111_320.0 * 0.6154)
            t_us = 1_000_000 + i * 200_000
            m.global_position_int_send(t_us // 1000, int(lat * 1e7), int(lon * 1e7),
                                       int((home[2] + 20) * 1000), 20_000, 500, 0, 0, 0)
            m.gps_raw_int_send(t_us, 3, int(lat * 1e7), int(lon * 1e7),
                               int((home[2] + 20) * 1000), 80, 120, 500, 0, 10,
                               0, 500, 800, 100, 0, 0)

        # Run until 150 fixes are ticked and the 1 Hz messages were seen, a verdict
        # among them: GNSS_INTEGRITY is 1 Hz and the fixes go at the monitor's pace, so
        # the first one can be the UNKNOWN sent before the first tick (the monitor keeps
        # its verdict for a heartbeat timeout after the last tick; t_end bounds it).
        while time.time() < t_end and (fixes < 150 or not seen["hb191"]
                                       or not seen["integrity"] & {1, 3}):
            if time.time() - last_hb > 0.5:
                heartbeat()
                last_hb = time.time()
            msg = conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            if msg.get_srcComponent() != 191:
                continue
            t = msg.get_type()
            if t == "HEARTBEAT":
                if msg.type != mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER or \
                        msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                    fail(f"companion heartbeat {msg}")
                if msg.get_srcSystem() != 1:
                    fail("the monitor must use the vehicle's system id")
                seen["hb191"] = True
            elif t == "COMMAND_LONG":
                if msg.command == 511 and int(msg.param1) in INERTIAL_IDS:
                    # This autopilot has no inertial streams: the monitor must tick anyway.
                    seen["inertial_asked"].add(int(msg.param1))
                    m.command_ack_send(msg.command, mavutil.mavlink.MAV_RESULT_UNSUPPORTED,
                                       0, 0, 1, 191)
                    continue
                m.command_ack_send(msg.command, mavutil.mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)
                if msg.command == 511 and int(msg.param1) == 24:
                    seen["gps_interval"] = True
                    streaming = True
                    send_fix(fixes)
                    fixes += 1
                    waiting_tick = True
                elif msg.command == 512 and int(msg.param1) == 242:
                    seen["home_request"] = True
                    m.home_position_send(int(home[0] * 1e7), int(home[1] * 1e7),
                                         int(home[2] * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)
                elif msg.command == 42007:
                    seen["ekf_cmd"] = True
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                seen["setpoint"] += 1
            elif t == "NAMED_VALUE_FLOAT":
                if msg.name == "q":
                    seen["q"] += 1
                if msg.name == "tick" and streaming and waiting_tick and fixes < 150:
                    send_fix(fixes)
                    fixes += 1
            elif t == "GNSS_INTEGRITY":
                seen["integrity"].add(msg.spoofing_state)
            elif t == "STATUSTEXT":
                seen["texts"].append(msg.text)
        # Designed shutdown: SIGINT, then the last words.
        mon.send_signal(signal.SIGINT)
        t_end = time.time() + 10
        while time.time() < t_end:
            msg = conn.recv_match(type=["STATUSTEXT", "GNSS_INTEGRITY"], blocking=True, timeout=0.5)
            if msg is not None and msg.get_type() == "GNSS_INTEGRITY":
                seen["integrity"].add(msg.spoofing_state)
            if msg is not None and msg.get_type() == "STATUSTEXT":
                seen["texts"].append(msg.text)
                if "stopping" in msg.text:
                    break
        rc = mon.wait(timeout=10)
    finally:
        if mon.poll() is None:
            mon.kill()
    print(f"pymavlink autopilot saw: {seen}", flush=True)
    for key in ("hb191", "gps_interval", "home_request"):
        if not seen[key]:
            fail(f"missing {key}")
    if fixes < 100 or seen["setpoint"] < 100 or seen["q"] < 100:
        fail(f"too few ticks: fixes {fixes}, setpoints {seen['setpoint']}, q {seen['q']}")
    if not seen["integrity"] & {1, 3}:
        fail(f"GNSS_INTEGRITY never OK/DETECTED: {seen['integrity']}")
    if seen["inertial_asked"] != set(INERTIAL_IDS):
        fail(f"inertial streams asked for (refused: SCALED_IMU then RAW_IMU follow "
             f"HIGHRES_IMU): {sorted(seen['inertial_asked'])}")
    if not any(x.startswith("driftguard: ins unavailable") for x in seen["texts"]):
        fail(f"no 'ins unavailable' STATUSTEXT: {seen['texts']}")
    if not any("monitor stopping" in x for x in seen["texts"]):
        fail(f"no shutdown STATUSTEXT: {seen['texts']}")
    if rc != 0:
        fail(f"monitor exited {rc}")
    lines = open(log).read().splitlines()
    if not (lines[0].startswith('{"event":"started"') and lines[-1].startswith('{"event":"shutdown"')):
        fail("decision log must start with started and end with shutdown")
    alarm = any("spoofing" in x.lower() or "alarm" in x.lower() for x in seen["texts"])
    print(f"phase 1 ok: {fixes} fixes ticked, alarm STATUSTEXT {alarm}, "
          f"EKF source command {seen['ekf_cmd']}, decision log {len(lines)} lines", flush=True)


def phase_mavproxy(bin_path, mavproxy, workdir):
    a, b = free_port(), free_port()
    proxy = subprocess.Popen(
        [mavproxy, f"--master=udpin:127.0.0.1:{a}", f"--out=udpout:127.0.0.1:{b}",
         "--daemon", "--non-interactive", "--nowait", f"--state-basedir={workdir}"],
        stdout=open(os.path.join(workdir, "mavproxy.log"), "w"), stderr=subprocess.STDOUT)
    try:
        out = subprocess.run(
            [bin_path, "rehearse", "--json", "--attacked-only", "--attack", "jump",
             "--sitl-connect", f"udpout:127.0.0.1:{a}",
             "--monitor-connect", f"udpin:127.0.0.1:{b}", "--log", "warn"],
            capture_output=True, text=True, timeout=240)
    finally:
        proxy.terminate()
        try:
            proxy.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proxy.kill()
    if out.returncode != 0:
        fail(f"rehearse through MAVProxy exited {out.returncode}: {out.stderr[-2000:]}")
    import json
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"through MAVProxy: {r}", flush=True)
    if r["ticks"] < 100 or r["outcome"] == "none":
        fail("the rehearsal through MAVProxy did not fly")
    if r.get("response_outcome") != "accepted":
        fail("the response command was not acknowledged through MAVProxy")
    print("phase 2 ok: MAVProxy forwarded a working rehearsal", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--workdir", required=True)
    ap.add_argument("--mavproxy", default=None)
    a = ap.parse_args()
    os.makedirs(a.workdir, exist_ok=True)
    phase_pymavlink(a.bin, a.workdir)
    if a.mavproxy:
        phase_mavproxy(a.bin, a.mavproxy, a.workdir)
    print("interop monitor: all checks passed", flush=True)


if __name__ == "__main__":
    main()
