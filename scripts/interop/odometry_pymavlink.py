#!/usr/bin/env python3
"""Interop: pymavlink (an independent MAVLink stack) decodes the daemon's ExternalNav
output (issue 14): ODOMETRY and MAV_CMD_EXTERNAL_POSITION_ESTIMATE as the daemon core
queued them in tests/daemon_extnav.rs, written to a tlog by that test.

    DRIFTGUARD_EXTNAV_TLOG=/tmp/extnav.tlog cargo test --test daemon_extnav
    python3 scripts/interop/odometry_pymavlink.py /tmp/extnav.tlog

Checks: 7 ODOMETRY from system 1 / component 191, frame_id MAV_FRAME_LOCAL_FRD (20) and
child_frame_id MAV_FRAME_BODY_FRD (12) (ArduPilot's), identity quaternion, NED position
(200, 100 + tick, -30), the covariance diagonal (16, 9, 25) at 0 / 6 / 11 and NaN at
15 / 18 / 20, reset_counter 1 then 2; two COMMAND_INT 43003 in MAV_FRAME_GLOBAL with a
NaN altitude. Exit status 0 only if every check passed."""
import math
import os
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    conn = mavutil.mavlink_connection(sys.argv[1], dialect="all")
    odo, cmds, fails = [], [], []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        if m.get_type() == "ODOMETRY":
            odo.append(m)
        elif m.get_type() == "COMMAND_INT" and m.command == 43003:
            cmds.append(m)

    def check(cond, what):
        print(("ok   " if cond else "FAIL ") + what)
        if not cond:
            fails.append(what)

    check(len(odo) == 7, f"{len(odo)} ODOMETRY decoded")
    ticks = [3, 4, 5, 6, 7, 10, 11]
    for o, tick in zip(odo, ticks):
        src = (o.get_srcSystem(), o.get_srcComponent())
        check(src == (1, 191), f"tick {tick}: from {src}")
        check((o.frame_id, o.child_frame_id) == (20, 12), f"tick {tick}: frames {o.frame_id}/{o.child_frame_id}")
        check(list(o.q) == [1.0, 0.0, 0.0, 0.0], f"tick {tick}: q {list(o.q)}")
        check((o.x, o.y, o.z) == (200.0, 100.0 + tick, -30.0), f"tick {tick}: NED {(o.x, o.y, o.z)}")
        c = o.pose_covariance
        check((c[0], c[6], c[11]) == (16.0, 9.0, 25.0) and all(math.isnan(c[i]) for i in (15, 18, 20)),
              f"tick {tick}: pose covariance diagonal {[c[i] for i in (0, 6, 11, 15, 18, 20)]}")
        check(o.reset_counter == (1 if tick < 10 else 2), f"tick {tick}: reset_counter {o.reset_counter}")
        check(o.time_usec == 1_000_000 + tick * 200_000, f"tick {tick}: time_usec {o.time_usec}")
    check(len(cmds) == 2, f"{len(cmds)} EXTERNAL_POSITION_ESTIMATE decoded")
    for c in cmds:
        check(c.frame == 0 and math.isnan(c.z) and c.param3 == 4.0,
              f"EXTERNAL_POSITION_ESTIMATE frame {c.frame}, z {c.z}, accuracy {c.param3}, lat {c.x}, lon {c.y}")
    if fails:
        print(f"odometry_pymavlink: {len(fails)} checks failed")
        return 1
    print("odometry_pymavlink: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
