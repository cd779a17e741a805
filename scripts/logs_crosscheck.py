#!/usr/bin/env python3
"""Cross-check the record counts of driftguard's flight-log readers against the
public Python readers.

- ArduPilot DataFlash (.bin/.BIN): pymavlink 2.4.50 `DFReader.DFReader_binary`,
  messages read one after another with `recv_msg()` and counted by name:
  imu = IMU + IMU2 + IMU3, gnss = GPS + GPS2, attitude = ATT,
  baro = BARO + BAR2 + BAR3 (a message with an `I` column counts every instance).
- PX4 ULog (.ulg): pyulog 1.3.0 `ULog(file)`, every multi_id of a topic,
  count = len(timestamp): imu = sensor_combined, gnss = vehicle_gps_position
  (sensor_gps when the log has no vehicle_gps_position), attitude =
  vehicle_attitude, baro = vehicle_air_data.

Ours: `DRIFTGUARD_BINARY replay FILE --import-counts`, which prints one JSON
object on stdout: {"file", "format", "records": {"imu", "gnss", "attitude",
"baro", ...}, "instances", "skipped_bytes", "unknown_type", "bad_records",
"rejected_values", "truncated", ...}; keys beyond these are ignored.

`records` counts every record the reader framed, before it checks the values:
a record the reader then drops (a NaN sample, a time going backwards; counted
in rejected_values / bad_records) is one that DFReader and pyulog still return,
so the counts compare exactly.

DFReader's sequential reader, not its offset index, is the reference: the index
counts a record cut by the end of the file, which `recv_msg()` does not return
and driftguard reports as `truncated`.

Usage: logs_crosscheck.py DRIFTGUARD_BINARY DATA_DIR [--only dataflash|ulog]
Reads DATA_DIR/reallogs/. Prints a table (file, channel, ours, reference) and
exits 1 on any mismatch or failed read. Run by scripts/ci/45-logs-crosscheck.sh.
"""

import argparse
import contextlib
import json
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

CHANNELS = ("imu", "gnss", "attitude", "baro")

DATAFLASH_MESSAGES = {
    "imu": ("IMU", "IMU2", "IMU3"),
    "gnss": ("GPS", "GPS2"),
    "attitude": ("ATT",),
    "baro": ("BARO", "BAR2", "BAR3"),
}

# Per channel, the topics in order of preference: the first one the log has.
ULOG_TOPICS = {
    "imu": ("sensor_combined",),
    "gnss": ("vehicle_gps_position", "sensor_gps"),
    "attitude": ("vehicle_attitude",),
    "baro": ("vehicle_air_data",),
}


def log_format(path):
    """'dataflash', 'ulog' or None, from the file name."""
    suffix = path.suffix.lower()
    if suffix == ".bin":
        return "dataflash"
    if suffix == ".ulg":
        return "ulog"
    return None


def dataflash_reference(path):
    from pymavlink import DFReader

    # DFReader prints its parse warnings on stdout: keep them off the table.
    with contextlib.redirect_stdout(sys.stderr):
        log = DFReader.DFReader_binary(str(path))
        by_name = Counter()
        while True:
            m = log.recv_msg()
            if m is None:
                break
            by_name[m.get_type()] += 1
    return {ch: sum(by_name[n] for n in names) for ch, names in DATAFLASH_MESSAGES.items()}


def ulog_reference(path):
    from pyulog import ULog

    ulog = ULog(str(path))
    present = {d.name for d in ulog.data_list}
    counts = {}
    for ch, topics in ULOG_TOPICS.items():
        topic = next((t for t in topics if t in present), None)
        counts[ch] = sum(
            len(d.data["timestamp"]) for d in ulog.data_list if d.name == topic
        )
    return counts


def ours(binary, path):
    """The JSON object `replay FILE --import-counts` prints, or raise."""
    proc = subprocess.run(
        [binary, "replay", str(path), "--import-counts"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        err = proc.stderr.strip().splitlines()
        raise RuntimeError(f"exit {proc.returncode}: {err[-1][:160] if err else ''}")
    text = proc.stdout.strip()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    # Tolerate other lines around the object: take the last line that parses.
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
    raise RuntimeError(f"no JSON object on stdout: {text[:200]!r}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("binary")
    ap.add_argument("data_dir")
    ap.add_argument("--only", choices=("dataflash", "ulog"))
    args = ap.parse_args()

    logs_dir = Path(args.data_dir) / "reallogs"
    files = sorted(
        p for p in logs_dir.iterdir() if p.is_file() and log_format(p) is not None
    )
    if args.only:
        files = [p for p in files if log_format(p) == args.only]
    if not files:
        print(f"logs-crosscheck: no .bin/.ulg files in {logs_dir}")
        return 1

    rows = []
    failures = 0
    notes = []
    for path in files:
        fmt = log_format(path)
        t0 = time.monotonic()
        try:
            ref = dataflash_reference(path) if fmt == "dataflash" else ulog_reference(path)
        except Exception as e:  # the reference cannot read it: report, fail
            failures += 1
            rows.append((path.name, "-", "-", "error", "FAIL"))
            notes.append(f"  {path.name}: reference failed: {e}")
            continue
        t_ref = time.monotonic() - t0
        try:
            got = ours(args.binary, path)
        except Exception as e:
            failures += 1
            rows.append((path.name, "-", "error", "-", "FAIL"))
            notes.append(f"  {path.name}: ours failed: {e}")
            continue
        if got.get("format") not in (None, fmt):
            failures += 1
            rows.append((path.name, "format", str(got.get("format")), fmt, "FAIL"))
        records = got.get("records", {})
        for ch in CHANNELS:
            n_ours = records.get(ch, 0)
            ok = n_ours == ref[ch]
            failures += not ok
            rows.append((path.name, ch, str(n_ours), str(ref[ch]), "ok" if ok else "MISMATCH"))
        extras = {
            k: got[k]
            for k in ("skipped_bytes", "unknown_type", "bad_records", "rejected_values", "truncated")
            if k in got and got[k]
        }
        notes.append(f"  {path.name}: reference {t_ref:.1f} s" + (f"; {extras}" if extras else ""))

    widths = [max(len(r[i]) for r in rows + [("file", "channel", "ours", "reference", "")]) for i in range(5)]
    header = ("file", "channel", "ours", "reference", "")
    for r in [header] + rows:
        print("  ".join(c.ljust(w) if i < 2 or i == 4 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
    print("\n".join(notes))
    checked = sum(1 for r in rows if r[1] in CHANNELS)
    print(f"logs-crosscheck: {len(files)} files, {checked} counts compared, {failures} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
