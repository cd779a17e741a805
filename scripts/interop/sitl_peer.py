"""What the pymavlink interop checks of `driftguard-sitl serve` share: the
bounded waits, the check line, the command round trip, and serving the SITL
to a pymavlink udpin on an ephemeral port (stopped and its stderr shown at
the end, whatever happened).

pymavlink is imported inside `serving`, not here, so a caller can set
MAVLINK20=1 before the first import (the dialect is chosen then).
"""
import contextlib
import subprocess
import sys
import time

WAIT_S = 10.0


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)
    print(f"ok   {what}")


def recv(conn, types, timeout=WAIT_S, cond=None):
    """The next message of `types` (satisfying `cond`) from 1/1 within `timeout`."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise Failure(f"no {types} within {timeout} s")
        msg = conn.recv_match(type=types, blocking=True, timeout=left)
        if msg is None:
            continue
        if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            continue
        if cond is None or cond(msg):
            return msg


def command(conn, cmd, *params):
    """COMMAND_LONG to 1/1 and the result of its COMMAND_ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", cond=lambda a: a.command == cmd).result


@contextlib.contextmanager
def serving(sitl_path, extra_args=()):
    """pymavlink listening on 127.0.0.1:<ephemeral> as 255/190, and
    `driftguard-sitl serve` (seed 4, 5x real time, `extra_args`) sending to it."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="ardupilotmega"
    )
    port = conn.port.getsockname()[1]
    sitl = subprocess.Popen(
        [sitl_path, "serve", *extra_args, "--connect", f"udpout:127.0.0.1:{port}",
         "--speedup", "5", "--seed", "4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        yield conn
    finally:
        sitl.terminate()
        try:
            _, err = sitl.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            sitl.kill()
            _, err = sitl.communicate(timeout=10)
        if err:
            sys.stderr.write(err.decode(errors="replace"))
