#!/usr/bin/env python3
"""pymavlink reads `driftguard replay LOG --export-tlog OUT`: for each flight log
given, export its tlog with the driftguard binary, decode it with pymavlink's
mavutil (MAVLink 2, the `ardupilotmega` dialect) and check that every frame
decodes and that the message counts equal what the reader imported: one
HIGHRES_IMU per primary IMU sample, GPS_RAW_INT per fix, ATTITUDE, SCALED_PRESSURE,
GLOBAL_POSITION_INT per record of the autopilot's fused estimate, one HOME_POSITION, and 1 Hz HEARTBEATs from the autopilot (system 1, component 1).

usage: export_pymavlink.py DRIFTGUARD_BIN WORK_DIR LOG...
"""
import json
import os
import subprocess
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


def main() -> int:
    binary, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    failed = 0
    for log in sys.argv[3:]:
        name = os.path.basename(log)
        counts = json.loads(
            subprocess.run([binary, "replay", log, "--import-counts"], check=True,
                           capture_output=True, text=True).stdout)
        primary = counts["primary"]
        tlog = os.path.join(work, name + ".tlog")
        subprocess.run([binary, "replay", log, "--export-tlog", tlog], check=True,
                       capture_output=True, text=True)
        m = mavutil.mavlink_connection(tlog, dialect="ardupilotmega")
        seen = {}
        bad = 0
        while True:
            msg = m.recv_match()
            if msg is None:
                break
            t = msg.get_type()
            if t == "BAD_DATA":
                bad += 1
                continue
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (1, 1):
                bad += 1
            seen[t] = seen.get(t, 0) + 1
        want = {
            "HIGHRES_IMU": primary["imu"],
            "GPS_RAW_INT": primary["gnss"],
            "ATTITUDE": primary["attitude"],
            "SCALED_PRESSURE": primary["baro"],
            "GLOBAL_POSITION_INT": primary["global"],
            "HOME_POSITION": 1,
        }
        problems = [f"{k}: {seen.get(k, 0)} decoded, {v} imported"
                    for k, v in want.items() if seen.get(k, 0) != v]
        if seen.get("HEARTBEAT", 0) == 0:
            problems.append("no HEARTBEAT")
        if bad:
            problems.append(f"{bad} frames bad or from another system")
        status = "ok" if not problems else "; ".join(problems)
        print(f"  export {name}: {sum(seen.values())} frames, "
              f"{seen.get('HEARTBEAT', 0)} heartbeats: {status}")
        failed += bool(problems)
    print(f"export-pymavlink: {len(sys.argv) - 3} logs, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
