#!/usr/bin/env bash
# A newcomer's first half hour, automated: the README's "On your vehicle" config check and
# its two-terminal recipe (the simulator in one terminal, the monitor in the other), run
# as written (the port made free) and checked against the lines the README says to
# expect. Run by .ci/run (scripts/ci/*.sh, after 60-readme.sh, whose release build it
# reuses); on its own:
#   bash scripts/ci/65-newcomer.sh
#
# How:
# - the binaries are target/release/{driftguard,driftguard-sitl}: `cargo build --release
#   --workspace` (a no-op after 60-readme.sh), or README_BIN_DIR=DIR to use binaries
#   already built there (no cargo at all);
# - the two recipe commands are read from README.md's section "The simulator and the
#   monitor, in two terminals" (its two ```sh blocks), so the README cannot drift from
#   what is run here; 14550 becomes a free port;
# - terminal 1 (the simulator) runs in the background, terminal 2 (the monitor) under a
#   timeout that ends it with SIGINT (Ctrl-C) once the expected lines are there, or after
#   RECIPE_S seconds at most; then the simulator is stopped the same way;
# - each EXPECT pattern below must match a line of the README's expected-output block
#   AND a line the monitor printed (so the README shows what the monitor really says);
# - everything runs in a temporary directory (XDG_STATE_HOME too), removed on exit.
# Bounded: ≈ 30 s, 90 s at most.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$REPO"
export CARGO_TERM_COLOR=never NO_COLOR=1
started=$(date +%s)
RECIPE_S=60

# What the monitor must say (extended regular expressions, one per line), in order.
EXPECT=$(cat <<'EOF'
driftguard monitor starting .*mode="watch".*profile=sitl
autopilot connected system_id=1
home \(local origin\)
ins check available
GNSS spoofing alarm
companion filter rolled back
response command finished command=SET_EKF_SOURCE_SET\(2\) outcome="accepted"
ExternalNav stream started
monitor stopped \(Shutdown\):.*alarm true
EOF
)

fail() { echo "65-newcomer: FAIL: $*" >&2; exit 1; }

BINS="${README_BIN_DIR:-$REPO/target/release}"
if [ -z "${README_BIN_DIR:-}" ]; then
  echo "65-newcomer: cargo build --release --workspace (a no-op after 60-readme.sh)"
  cargo build --release --workspace --quiet
fi
for b in driftguard driftguard-sitl; do
  [ -x "$BINS/$b" ] || fail "$BINS/$b is missing (cargo build --release --workspace)"
done

WORK="$(mktemp -d "${TMPDIR:-/tmp}/driftguard-newcomer.XXXXXX")"
SERVE_PID=""
cleanup() {
  if [ -n "$SERVE_PID" ] && kill -0 "$SERVE_PID" 2>/dev/null; then
    kill "$SERVE_PID" 2>/dev/null || true
    wait "$SERVE_PID" 2>/dev/null || true
  fi
  rm -rf "$WORK"
}
trap cleanup EXIT
mkdir -p "$WORK/bin" "$WORK/state"
ln -s "$BINS/driftguard" "$WORK/bin/driftguard"
ln -s "$BINS/driftguard-sitl" "$WORK/bin/driftguard-sitl"
export PATH="$WORK/bin:$PATH"
export XDG_STATE_HOME="$WORK/state"
PORT=$(python3 -c 'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')

# 1. The shipped example configuration loads (the README's check line).
echo "65-newcomer: driftguard monitor --config examples/monitor.toml --bench 100"
if ! driftguard monitor --config examples/monitor.toml --bench 100 >"$WORK/config.log" 2>&1; then
  tail -n 20 "$WORK/config.log"
  fail "examples/monitor.toml does not load"
fi
grep -q 'tick latency over 100 fixes' "$WORK/config.log" \
  || { tail -n 20 "$WORK/config.log"; fail "monitor --config examples/monitor.toml --bench 100 printed no latency line"; }

# 2. The recipe's commands and expected output, from the README.
python3 - "$REPO/README.md" "$WORK" <<'PY'
import sys
lines = open(sys.argv[1], encoding="utf-8").read().split("\n")
work = sys.argv[2]
title = "## The simulator and the monitor, in two terminals"
try:
    start = lines.index(title)
except ValueError:
    sys.exit(f"65-newcomer: README.md has no section {title!r}")
end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
blocks, cur, kind = [], None, None
for line in lines[start:end]:
    s = line.strip()
    if cur is None and s.startswith("```"):
        cur, kind = [], s[3:]
    elif cur is not None and s.startswith("```"):
        blocks.append((kind, cur))
        cur = None
    elif cur is not None:
        cur.append(line)
sh = [[l for l in b if l.strip() and not l.strip().startswith("#")] for k, b in blocks if k == "sh"]
out = [b for k, b in blocks if k == ""]
if len(sh) != 2 or any(len(b) != 1 for b in sh) or len(out) != 1:
    sys.exit("65-newcomer: the README's recipe must be two ```sh blocks of one command each "
             f"(terminal 1, terminal 2) and one output block; found {len(sh)} sh, {len(out)} output")
open(f"{work}/terminal1.sh", "w").write(sh[0][0].split(" # ")[0].strip() + "\n")
open(f"{work}/terminal2.sh", "w").write(sh[1][0].split(" # ")[0].strip() + "\n")
open(f"{work}/expected.txt", "w").write("\n".join(out[0]) + "\n")
PY
T1=$(sed "s/14550/$PORT/g" "$WORK/terminal1.sh")
T2=$(sed "s/14550/$PORT/g" "$WORK/terminal2.sh")
[[ "$T1" == driftguard-sitl\ serve* ]] || fail "terminal 1 of the README's recipe is not driftguard-sitl serve: $T1"
[[ "$T2" == driftguard\ monitor* ]] || fail "terminal 2 of the README's recipe is not driftguard monitor: $T2"
# Both listen and send on the README's 14550 by default; here on a free port.
[[ "$T1" == *--connect* ]] || T1="$T1 --connect udpout:127.0.0.1:$PORT"
[[ "$T2" == *--connect* ]] || T2="$T2 --connect udpin:127.0.0.1:$PORT"

while IFS= read -r pat; do
  [ -n "$pat" ] || continue
  grep -Eq -- "$pat" "$WORK/expected.txt" \
    || fail "the README's expected output (two-terminal recipe) shows no line matching /$pat/"
done <<<"$EXPECT"

# 3. Terminal 1, then terminal 2.
echo "65-newcomer: terminal 1: $T1"
(cd "$WORK" && exec bash -c "exec $T1") >"$WORK/terminal1.log" 2>&1 &
SERVE_PID=$!
sleep 1
kill -0 "$SERVE_PID" 2>/dev/null || { cat "$WORK/terminal1.log"; fail "terminal 1 exited at once"; }
echo "65-newcomer: terminal 2: $T2"
(cd "$WORK" && exec bash -c "exec $T2") >"$WORK/terminal2.log" 2>&1 &
MON_PID=$!
# Ctrl-C for the monitor once it has said everything but its summary (or at RECIPE_S).
last=$(grep -v '^$' <<<"$EXPECT" | tail -n 1)
t0=$(date +%s)
while kill -0 "$MON_PID" 2>/dev/null; do
  missing=0
  while IFS= read -r pat; do
    [ -n "$pat" ] && [ "$pat" != "$last" ] || continue
    grep -Eq -- "$pat" "$WORK/terminal2.log" || { missing=1; break; }
  done <<<"$EXPECT"
  if [ "$missing" = 0 ] || [ $(( $(date +%s) - t0 )) -ge "$RECIPE_S" ]; then
    sleep 2 # a few more ticks after the response
    kill -INT "$MON_PID" 2>/dev/null || true
    break
  fi
  sleep 1
done
for _ in $(seq 1 10); do kill -0 "$MON_PID" 2>/dev/null || break; sleep 1; done
if kill -0 "$MON_PID" 2>/dev/null; then
  kill -KILL "$MON_PID" 2>/dev/null || true
  fail "the monitor did not stop within 10 s of Ctrl-C (SIGINT)"
fi
mon_rc=0
wait "$MON_PID" || mon_rc=$?
kill -INT "$SERVE_PID" 2>/dev/null || true
for _ in $(seq 1 10); do kill -0 "$SERVE_PID" 2>/dev/null || break; sleep 1; done
serve_alive=0
kill -0 "$SERVE_PID" 2>/dev/null && serve_alive=1

# 4. The expected lines.
failed=0
while IFS= read -r pat; do
  [ -n "$pat" ] || continue
  if ! grep -Eq -- "$pat" "$WORK/terminal2.log"; then
    echo "65-newcomer: the monitor printed no line matching /$pat/ (the README's expected output says it does)"
    failed=$((failed + 1))
  fi
done <<<"$EXPECT"
[ "$mon_rc" = 0 ] || { echo "65-newcomer: the monitor exited with status $mon_rc after Ctrl-C (0 expected)"; failed=$((failed + 1)); }
[ "$serve_alive" = 0 ] || { echo "65-newcomer: the simulator did not stop within 10 s of Ctrl-C"; failed=$((failed + 1)); }
if [ "$failed" != 0 ]; then
  echo "---- terminal 1 ($T1), last lines:"; tail -n 15 "$WORK/terminal1.log"
  echo "---- terminal 2 ($T2), last lines:"; tail -n 40 "$WORK/terminal2.log"
  fail "$failed check(s) of the two-terminal recipe failed ($(( $(date +%s) - started )) s)"
fi
echo "65-newcomer: the config loads; the recipe printed every expected line ($(grep -c . "$WORK/terminal2.log") lines from the monitor); $(( $(date +%s) - started )) s"
