#!/usr/bin/env bash
# The README and the docs are tested: every command line of every ```sh block of
# README.md and docs/*.md is run (the ``` blocks without a language are sample output,
# not commands) and the script fails if one of them fails. Run by .ci/run
# (scripts/ci/*.sh); on its own:
#   bash scripts/ci/60-readme.sh
#
# How:
# - `cargo build --release --workspace` once; target/release/driftguard and
#   driftguard-sitl are put on the PATH through a temporary bin directory, and a shell
#   function `cargo` turns `cargo run --release [-p driftguard-sitl] -- ARGS` into the
#   same binary with ARGS (the two spellings of one program).
# - Everything runs in a temporary directory holding copies of fixtures/, examples/ and
#   docs/results/, so the "Regenerating the committed artefacts" commands
#   (docs/reproduction.md) rewrite the copies, never the repository (checked at the end
#   with git status); the directory is removed on exit.
# - On every line: /tmp/driftguard (where the examples write) becomes the temporary
#   directory's tmp/, and port 14550 becomes a free port (other jobs on the machine may
#   hold 14550).
# - The RULES below name the few lines that are run differently, each with its reason:
#   `timeout N` = a server that runs until stopped (runs N s; exit 124 = it was still
#   serving, a pass), `sub CMD` = a smaller size of the same command, `skip` = not run
#   here (hardware, another program, or a step .ci/run runs itself). One table for
#   every file: a rule that matches no line of README.md or docs/*.md fails the script
#   (no stale rules); a line without a rule is run exactly as written.
# - Sample outputs are compared (scripts/ci/readme_samples.py): a ``` block preceded by
#   `<!-- sample: above -->` must be what the last command of the nearest ```sh block
#   above prints on stdout, run in full as written; `| varies: REGEX` in the marker
#   masks what changes run to run (wall times).
# - The two-terminal recipe (the simulator and the monitor together) is run, with its
#   expected lines checked, by scripts/ci/65-newcomer.sh.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$REPO"
export CARGO_TERM_COLOR=never NO_COLOR=1

# Rules: one per line, `command as written (comment stripped) ||| action`.
RULES=$(cat <<'EOF'
cargo install --locked --path . ||| sub cargo install --locked --offline --path "$REPO" --root "$WORK/install" && test -x "$WORK/install/bin/driftguard"
cargo install --locked --path sitl ||| sub cargo install --locked --offline --path "$REPO/sitl" --root "$WORK/install" && test -x "$WORK/install/bin/driftguard-sitl"
cargo build --release --workspace ||| skip: done once at the start of this script
cargo test --workspace ||| skip: .ci/run runs it as its own step (≈ 14 min on 2 cores)
bash scripts/ci/60-readme.sh ||| skip: this script
bash scripts/ci/20-crosscheck-detect.sh ||| skip: .ci/run runs scripts/ci/*.sh itself
bash scripts/ci/30-model.sh ||| skip: .ci/run runs scripts/ci/*.sh itself
cargo bench --bench bocpd ||| sub cargo bench --offline --manifest-path "$REPO/Cargo.toml" --bench bocpd -- --test
driftguard-sitl serve --attack drift --seed 3 ||| timeout 3
driftguard-sitl serve --attack drift ||| timeout 3
driftguard monitor --profile sitl --no-state-file ||| timeout 3
sudo install -D -m 0644 examples/monitor.toml /etc/driftguard/monitor.toml ||| skip: root and a companion computer's /etc (the file is loaded by the line before it)
driftguard monitor --config /etc/driftguard/monitor.toml ||| skip: the serial port of examples/monitor.toml (scripts/ci/65-newcomer.sh loads the file too)
mavproxy.py --master udpin:127.0.0.1:14550 ||| skip: MAVProxy, an interactive ground station (scripts/ci/40-interop-sitl.sh drives MAVProxy against the SITL)
driftguard-sitl serve --connect udpout:127.0.0.1:14550 --speedup 10 --signing-key driftguard.key ||| timeout 3
driftguard-sitl serve --connect udpout:127.0.0.1:14550 --lockstep --exit-on-outcome --attack drift ||| timeout 3
driftguard-sitl serve --lockstep --tick-message NAMED_VALUE_FLOAT:q ||| timeout 3
driftguard-sitl serve --autopilot px4 --connect udpout:127.0.0.1:14550 ||| timeout 3
driftguard-sitl serve --autopilot px4 --param EKF2_EV_CTRL=0 ||| timeout 3
driftguard monitor --connect udpin:0.0.0.0:14550 --mode watch --response ekf-source --decision-log decisions.jsonl --record flight.tlog ||| timeout 3
driftguard monitor --connect serial:/dev/ttyAMA0:921600 --config /etc/driftguard/monitor.toml ||| skip: a serial port and a companion computer's /etc
driftguard monitor --bench 100000 ||| sub driftguard monitor --bench 2000
cargo run --release -- eval --out /tmp/driftguard/eval ||| sub driftguard eval $TINY --out /tmp/driftguard/eval
cargo run --release -- eval --episodes 20 --nominal-flights 20 --sweep-episodes 40 --calibration-flights 50 --calibration-attacked 20 --lstm-model docs/results/lstm_ae.safetensors --out /tmp/driftguard/paper-scale ||| sub driftguard eval --episodes 2 --nominal-flights 2 --sweep-episodes 0 --calibration-flights 4 --calibration-attacked 2 --lstm-model docs/results/lstm_ae.safetensors --quiet --out /tmp/driftguard/paper-scale
cargo run --release -- eval --out docs/results ||| sub driftguard eval $TINY --out docs/results
cargo run --release -- fly --episodes 200 --json ||| sub driftguard fly --episodes 20 --json
cargo run --release -- train --out /tmp/driftguard/model --quiet ||| sub driftguard train --out /tmp/driftguard/model --quiet --episodes 12 --random-episodes 4 --calibration-episodes 4
cargo run --release -- calibrate --model /tmp/driftguard/model ||| sub driftguard calibrate --model /tmp/driftguard/model --calibration-flights 4 --calibration-attacked 2 --ins-false-alarm-flights 8
cargo run --release -- detect --detector lstm-ae --train-lstm-ae /tmp/driftguard/lstm_ae.safetensors ||| sub driftguard detect --detector lstm-ae --train-lstm-ae /tmp/driftguard/lstm_ae.safetensors --episodes 4 --epochs 2
cargo run --release -- train --out fixtures/model --quiet ||| sub driftguard train --out fixtures/model --quiet --episodes 12 --random-episodes 4 --calibration-episodes 4
cargo run --release -- calibrate --model fixtures/model ||| sub driftguard calibrate --model fixtures/model --calibration-flights 4 --calibration-attacked 2 --ins-false-alarm-flights 8
cargo run --release -- fly --attack drift --episodes 50 --figures fixtures/model/figures ||| sub driftguard fly --attack drift --episodes 5 --figures fixtures/model/figures
cargo run --release -- calibrate --logs ../shared/data/reallogs --exclude erle_pxf_copter_26-11-2014_181.BIN --name real-default --out fixtures/profiles/real.json ||| sub driftguard calibrate --logs ../shared/data/reallogs --exclude erle_pxf_copter_26-11-2014_181.BIN --name real-default --grid small --out fixtures/profiles/real.json
cargo run --release -- detect --detector lstm-ae --train-lstm-ae fixtures/lstm_ae/lstm_ae.safetensors ||| sub driftguard detect --detector lstm-ae --train-lstm-ae fixtures/lstm_ae/lstm_ae.safetensors --episodes 4 --epochs 2
driftguard calibrate --logs ../shared/data/reallogs --exclude erle_pxf_copter_26-11-2014_181.BIN --name real-default --out fixtures/profiles/real.json ||| sub driftguard calibrate --logs ../shared/data/reallogs --exclude erle_pxf_copter_26-11-2014_181.BIN --name real-default --grid small --out fixtures/profiles/real.json
cargo bench --bench bocpd -- nomatch ||| sub cargo bench --offline --manifest-path "$REPO/Cargo.toml" --bench bocpd -- nomatch
python3 -m venv /tmp/venv && /tmp/venv/bin/pip install pymavlink ||| skip: a manual cross-check against pymavlink from PyPI (scripts/ci/45-logs-crosscheck.sh and 50-interop-monitor.sh run CI's pymavlink checks)
/tmp/venv/bin/python tests/support/pymavlink_crosscheck.py target/debug/driftguard ../shared/data/tlogs/*.tlog ||| skip: the manual cross-check above (a debug binary and its virtual environment)
bash scripts/fetch-data.sh --check ||| sub bash "$REPO/scripts/ci/15-data.sh"
cargo test --test restart --test signing_keys ||| skip: .ci/run's cargo test --workspace runs them
driftguard monitor --clear-alarm --state-file /var/lib/driftguard/state.json ||| sub driftguard monitor --clear-alarm --state-file /tmp/driftguard/state.json
EOF
)
# The smallest eval that still runs every stage (calibration, sweeps off, no LSTM-AE).
TINY="--episodes 2 --nominal-flights 2 --sweep-episodes 0 --calibration-flights 4 --calibration-attacked 2 --no-lstm-ae --quiet"

started=$(date +%s)
before=$(git status --porcelain)
# README_DRY_RUN=1: print what would run, run nothing (checks the rules against the files).
DRY="${README_DRY_RUN:-}"
# README_BIN_DIR=DIR: a quick local trial with binaries already built there (no build;
# the lines that call cargo itself are not run). CI never sets it.
BINS="${README_BIN_DIR:-$REPO/target/release}"
if [ -z "$DRY" ] && [ -z "${README_BIN_DIR:-}" ]; then
  echo "60-readme: cargo build --release --workspace"
  cargo build --release --workspace --quiet
fi

WORK="$(mktemp -d "${TMPDIR:-/tmp}/driftguard-readme.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/bin" "$WORK/tmp" "$WORK/docs"
ln -s "$BINS/driftguard" "$WORK/bin/driftguard"
ln -s "$BINS/driftguard-sitl" "$WORK/bin/driftguard-sitl"
cp -r "$REPO/fixtures" "$WORK/fixtures"
cp -r "$REPO/examples" "$WORK/examples"
cp -r "$REPO/docs/results" "$WORK/docs/results"
PORT=$(python3 -c 'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
DATA="${DRIFTGUARD_DATA:-$REPO/../shared/data}"
# `driftguard monitor` keeps its state file under XDG_STATE_HOME by default: the
# documented monitor lines write it here, never into the user's home.
export XDG_STATE_HOME="$WORK/state"
export REPO WORK TINY PORT DATA
export PATH="$WORK/bin:$PATH"
export CARGO_TARGET_DIR="$REPO/target"

# The commands, one per line: `FILE:LINENO<TAB>COMMAND` (continuations joined), README.md
# first, then docs/*.md in name order.
DOCS=(README.md)
for f in docs/*.md; do DOCS+=("$f"); done
commands=$(python3 - "${DOCS[@]}" <<'EOF'
import sys
for path in sys.argv[1:]:
    lines = open(path, encoding="utf-8").read().split("\n")
    in_sh = False
    pending, start = "", 0
    for n, line in enumerate(lines, 1):
        s = line.strip()
        if not in_sh:
            in_sh = s == "```sh"
            continue
        if s.startswith("```"):
            in_sh = False
            continue
        if not pending:
            start = n
        if s.endswith("\\"):
            pending += s[:-1].strip() + " "
            continue
        cmd = (pending + s).strip()
        pending = ""
        if cmd and not cmd.startswith("#"):
            print(f"{path}:{start}\t{cmd}")
EOF
)

# `cargo run --release [-p driftguard-sitl] -- ARGS`: the binary just built.
cargo() {
  if [ "${1-}" = run ] && [ "${2-}" = --release ]; then
    shift 2
    local bin=driftguard
    if [ "${1-}" = -p ]; then bin="$2"; shift 2; fi
    [ "${1-}" = -- ] && shift
    "$bin" "$@"
  else
    command cargo "$@"
  fi
}
export -f cargo

strip() { sed -E 's/[[:space:]]+#[[:space:]].*$//; s/[[:space:]]+/ /g; s/ $//' <<<"$1"; }

used=""
failed=0
count=0
skipped=""
while IFS=$'\t' read -r where cmd; do
  [ -n "$where" ] || continue
  key=$(strip "$cmd")
  action=$(awk -v k="$key" -F ' \\|\\|\\| ' '$1 == k { print $2; exit }' <<<"$RULES")
  [ -n "$action" ] && used+="$key"$'\n'
  run="$cmd"
  limit=""
  case "$action" in
    skip*) skipped+="  $where $key (${action#skip: })"$'\n'; continue ;;
    timeout*) limit="${action#timeout }" ;;
    sub*) run="${action#sub }" ;;
  esac
  run="${run//\/tmp\/driftguard/$WORK/tmp}"
  # The third-party data is read where it lives (DRIFTGUARD_DATA, else beside the clone).
  if [[ "$run" == *../shared/data* ]]; then
    if [ ! -d "$DATA" ]; then
      skipped+="  $where $key ($DATA absent)"$'\n'
      continue
    fi
    run="${run//..\/shared\/data/$DATA}"
  fi
  run="${run//14550/$PORT}"
  count=$((count + 1))
  log="$WORK/cmd-$count.log"
  if [ -n "${README_BIN_DIR:-}" ] && [[ "$run" == cargo\ install* || "$run" == cargo\ bench* ]]; then
    echo "60-readme: $where not run with README_BIN_DIR: $run"
    continue
  fi
  if [ -n "$DRY" ]; then
    printf '60-readme: %-26s %s%s\n' "$where" "${limit:+timeout $limit: }" "$run"
    continue
  fi
  t0=$(date +%s)
  set +e
  if [ -n "$limit" ]; then
    (cd "$WORK" && timeout "$limit" bash -o pipefail -c "$run") >"$log" 2>&1
    rc=$?
    [ "$rc" = 124 ] && rc=0
  else
    (cd "$WORK" && bash -o pipefail -c "$run") >"$log" 2>&1
    rc=$?
  fi
  set -e
  printf '60-readme: %-26s %3ss rc=%s  %s\n' "$where" "$(( $(date +%s) - t0 ))" "$rc" "$key"
  if [ "$rc" != 0 ]; then
    failed=$((failed + 1))
    echo "---- $where failed (ran: $run):"
    tail -n 20 "$log"
    echo "----"
  fi
done <<<"$commands"

# The README is the front door, read in one sitting: at most 350 lines (the rest is in docs/).
readme_lines=$(wc -l <README.md)
if [ "$readme_lines" -gt 350 ]; then
  echo "60-readme: README.md has $readme_lines lines, more than 350: move a topic to docs/"
  failed=$((failed + 1))
fi

# The sample outputs, each against what its command prints now.
if [ -z "$DRY" ] && ! python3 "$REPO/scripts/ci/readme_samples.py" "${DOCS[@]}"; then
  failed=$((failed + 1))
fi

# Every rule must have matched a line of README.md or docs/*.md.
while IFS= read -r rule; do
  k="${rule%% ||| *}"
  [ -n "$k" ] || continue
  if ! grep -qxF -- "$k" <<<"$used"; then
    echo "60-readme: stale rule, no line of README.md or docs/*.md is: $k"
    failed=$((failed + 1))
  fi
done <<<"$RULES"

# The committed example series is what its documented command writes.
if [ -f "$WORK/fixtures/series/q.csv" ] && ! cmp -s "$WORK/fixtures/series/q.csv" "$REPO/fixtures/series/q.csv"; then
  echo "60-readme: fixtures/series/q.csv differs from what its command wrote"
  failed=$((failed + 1))
fi

if [ "$(git status --porcelain)" != "$before" ]; then
  echo "60-readme: the documented commands modified the repository:"
  git status --porcelain
  failed=$((failed + 1))
fi
printf '60-readme: skipped, with the reason:\n%s' "$skipped"
echo "60-readme: $count commands run, $failed failures, $(( $(date +%s) - started )) s"
[ "$failed" = 0 ]
