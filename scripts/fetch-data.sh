#!/usr/bin/env bash
# Fetch the licensed third-party data that the tests and examples read from
# ../shared/data (or $DRIFTGUARD_DATA), for a clone that has no such folder beside it.
# Optional: every test that needs a file says so in one line and skips when it is absent.
#
#   bash scripts/fetch-data.sh            # download into $DRIFTGUARD_DATA, else ../shared/data
#   bash scripts/fetch-data.sh --check    # verify the files present there, download nothing
#
# Only files whose source states a licence are fetched, each from its public source at a
# fixed commit (or crate version), and kept only when its SHA-256 is the one below (the
# bytes the project's tests were written against). The real flight logs without a stated
# licence (erlerobot/logs, TA2024, log_0036: see ../shared/data/reallogs/README.md) are
# not fetched: the tests that use them skip.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${DRIFTGUARD_DATA:-$PWD/../shared/data}"
CHECK=""
[ "${1-}" = --check ] && CHECK=1

# destination | SHA-256 | source (URL; `crate:NAME-VERSION:PATH` = a file of a crates.io package) | licence
MANIFEST=$(cat <<'EOF'
rinex/30400920.05o|732ba88d70412b6a70c145494a8030f79b844e99bd5225d0e7b7d982d2e2b540|https://github.com/tomojitakasu/RTKLIB/raw/71db0ffa/test/data/rinex/30400920.05o|BSD-2-Clause (RTKLIB)
rinex/30400920.05n|ff1e2a3190c99a77b1b8bf2cd37d813a536bcd27498998c40a50fcca2f806d77|https://github.com/tomojitakasu/RTKLIB/raw/71db0ffa/test/data/rinex/30400920.05n|BSD-2-Clause (RTKLIB)
tlogs/dronekit-flight-replay.tlog|434c0492f77c3afe99bcfe05c03bd09a65e2125cb0c4407ba9e32577b161adce|https://github.com/dronekit/dronekit-python/raw/243ce0a/examples/flight_replay/flight.tlog|Apache-2.0
tlogs/ardusub-small.tlog|eff77a4cf881aa46316c15695b9d59d848ebc72d5edef9622230e5378dc0e1a7|https://github.com/clydemcqueen/ardusub_log_tools/raw/2b7c8b1/testing/small.tlog|MIT
tlogs/rust-mavlink-log.tlog|986faae1874e24617bfd8d84c8a87658dfdb696452fa98d36c04fdec61ba7468|crate:mavlink-0.21.0:tests/log.tlog|MIT OR Apache-2.0
reallogs/DeLorean_00000001.BIN|e2d94b9b57c71cb88780ff66935e970f58d2c7e023f6065fda88dd7e5e349a07|https://github.com/DependableSystemsLab/DeLorean/raw/1095d1684b8f8b3934368cf91f14736fe04556bf/data/00000001.BIN|MIT
reallogs/6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg|0cad4d2957461bafc0ec9f958e342434dde66b22bd9a640f443b992820b1241d|https://github.com/Auterion/px4-ulog-rs/raw/a11df05aef8b1ff0b442165951909751557d7dc4/tests/fixtures/6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg|BSD-3-Clause
reallogs/sample_px4_events.ulg|4b43a23a7b7f649004facba5c7835d800bbc8cc13e71cbc96678d971451e3d7e|https://github.com/PX4/pyulog/raw/3cf17793f14709713ab297d3743314c658874068/test/sample_px4_events.ulg|BSD-3-Clause
EOF
)

sha() { sha256sum "$1" | cut -d' ' -f1; }

# fetch SOURCE OUT: the source's bytes into OUT.
fetch() {
  local src="$1" out="$2"
  if [[ "$src" == crate:* ]]; then
    local rest="${src#crate:}"
    local pkg="${rest%%:*}" path="${rest#*:}"
    local name="${pkg%-*}" tmp
    tmp="$(mktemp -d)"
    curl -fsSL "https://static.crates.io/crates/$name/$pkg.crate" -o "$tmp/p.crate"
    tar -xzf "$tmp/p.crate" -C "$tmp" "$pkg/$path"
    mv "$tmp/$pkg/$path" "$out"
    rm -rf "$tmp"
  else
    curl -fsSL "$src" -o "$out"
  fi
}

ok=0 bad=0 missing=0
while IFS='|' read -r dest want src licence; do
  [ -n "$dest" ] || continue
  file="$DATA/$dest"
  if [ -f "$file" ]; then
    if [ "$(sha "$file")" = "$want" ]; then
      ok=$((ok + 1))
    else
      echo "fetch-data: $file is not the expected file (SHA-256 differs): left as it is"
      bad=$((bad + 1))
    fi
    continue
  fi
  if [ -n "$CHECK" ]; then
    echo "fetch-data: $file absent"
    missing=$((missing + 1))
    continue
  fi
  mkdir -p "$(dirname "$file")"
  if ! fetch "$src" "$file.part" 2>/dev/null; then
    echo "fetch-data: $dest: cannot download $src"
    rm -f "$file.part"
    missing=$((missing + 1))
    continue
  fi
  if [ "$(sha "$file.part")" != "$want" ]; then
    echo "fetch-data: $dest: the download from $src is not the expected file (SHA-256 differs): discarded"
    rm -f "$file.part"
    bad=$((bad + 1))
    continue
  fi
  mv "$file.part" "$file"
  echo "fetch-data: $dest ($licence) from $src"
  ok=$((ok + 1))
done <<<"$MANIFEST"
echo "fetch-data: $ok of $(grep -c . <<<"$MANIFEST") licensed files in $DATA, $bad wrong, $missing missing"
[ "$bad" = 0 ] && [ "$missing" = 0 ]
