#!/usr/bin/env bash
# Leave one out on the real flights: for each flight of DATA/reallogs, fit a
# vehicle profile on the other flights (`driftguard calibrate --logs`, the natural
# glitch flight excluded as the shipped profile's fit excludes it), then replay the
# left-out flight under that profile, nominal and under the default attacks
# (const-velocity 1, 2, 5 m/s, a 50 m jump at 45 s). Prints one row per flight and
# the totals. A command, not a test: ≈ 1.5 min per flight on two cores.
#
#   bash scripts/experiments/reallogs-loo.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
data="${DRIFTGUARD_DATA:-../shared/data}/reallogs"
[ -d "$data" ] || { echo "skipped: $data absent (set DRIFTGUARD_DATA)"; exit 0; }
out="${1:-target/loo}"
glitch=erle_pxf_copter_26-11-2014_181.BIN
if [ -z "${DRIFTGUARD_BIN:-}" ]; then cargo build --release --quiet --bin driftguard; fi
bin="${DRIFTGUARD_BIN:-target/release/driftguard}"
mkdir -p "$out"
for log in "$data"/*; do
  name=$(basename "$log")
  case "$name" in *.BIN|*.bin|*.ulg) ;; *) continue ;; esac
  fold="$out/$name.d"
  rm -rf "$fold" && mkdir -p "$fold/fit" "$fold/test"
  for other in "$data"/*; do
    o=$(basename "$other")
    case "$o" in *.BIN|*.bin|*.ulg) ;; *) continue ;; esac
    [ "$o" = "$name" ] || [ "$o" = "$glitch" ] || ln -s "$(realpath "$other")" "$fold/fit/$o"
  done
  ln -s "$(realpath "$log")" "$fold/test/$name"
  "$bin" calibrate --logs "$fold/fit" --name "loo-$name" --out "$fold/profile.json" > "$fold/calibrate.txt" 2>/dev/null
  "$bin" replay "$fold/test" --profile "$fold/profile.json" --json "$fold/replay.json" > "$fold/replay.txt" 2>/dev/null
done
python3 - "$out" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
rows = {}
for f in sorted(out.glob("*.d/replay.json")):
    for r in json.loads(f.read_text())["runs"]:
        rows.setdefault(r["attack"], []).append(r)
print(f"{'attack':24} {'flights':>7} {'false alarms':>12} {'detected <=15s':>15} {'ins %':>6}")
for attack, runs in rows.items():
    nominal = attack == "none"
    fa = sum(1 for r in runs if (r["alarm_s"] is not None) if nominal) if nominal else \
         sum(1 for r in runs if r["delay_s"] is not None and r["delay_s"] < 0)
    det = sum(1 for r in runs if r["delay_s"] is not None and 0 <= r["delay_s"] <= 15)
    ticks = sum(r["ticks"] for r in runs); avail = sum(r["ticks_ins_available"] for r in runs)
    d = "-" if nominal else f"{det} ({100*det/len(runs):.0f} %)"
    print(f"{attack:24} {len(runs):>7} {fa:>12} {d:>15} {100*avail/max(ticks,1):>6.0f}")
print("false alarms by flight (nominal):", [r["log"] for r in rows.get("none", []) if r["alarm_s"] is not None])
PY
