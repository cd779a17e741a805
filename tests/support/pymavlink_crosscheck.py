"""Cross-check `driftguard replay` against pymavlink, an independent MAVLink stack.

For each tlog given, decode it with pymavlink (dialect `all`) and compare the count of
every message type with the "decoded messages by type" section of `driftguard replay`;
frames pymavlink calls BAD_DATA must be the ones driftguard reports as skipped.
Exit status 1 on any difference.

Usage (pymavlink in a throw-away virtual environment; results in docs/measurements.md):
    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install pymavlink
    /tmp/venv/bin/python tests/support/pymavlink_crosscheck.py target/debug/driftguard ../shared/data/tlogs/*.tlog
"""
import re
import subprocess
import sys

from pymavlink import mavutil


def pymavlink_counts(path):
    conn = mavutil.mavlink_connection(path, dialect="all")
    counts = {}
    while True:
        msg = conn.recv_match()
        if msg is None:
            return counts
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1


def driftguard_counts(binary, path):
    out = subprocess.run([binary, "replay", path], capture_output=True, text=True, check=True).stdout
    section = out.split("decoded messages by type:")[1].split("telemetry for the tick:")[0]
    counts = {k: int(v) for k, v in re.findall(r"^\s+(\S+)\s+(\d+)$", section, re.M)}
    skipped = out.split("skipped by the tlog reader:")[1]
    frames = sum(
        int(n)
        for reason, n in re.findall(r"^\s+(\S+)\s+(\d+)$", skipped, re.M)
        if reason in ("bad_crc", "unknown_id", "invalid_enum", "parse_error")
    )
    return counts, frames


def main():
    binary, paths = sys.argv[1], sys.argv[2:]
    failed = False
    for path in paths:
        theirs = pymavlink_counts(path)
        bad = theirs.pop("BAD_DATA", 0)
        ours, skipped = driftguard_counts(binary, path)
        diff = {k: (ours.get(k), theirs.get(k)) for k in sorted(set(ours) | set(theirs)) if ours.get(k) != theirs.get(k)}
        ok = not diff and bad == skipped
        failed |= not ok
        print(f"{path}: {'same' if ok else 'DIFFERENT'}; {sum(ours.values())} messages; "
              f"skipped {skipped} (pymavlink BAD_DATA {bad}); differences (ours, pymavlink): {diff}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
