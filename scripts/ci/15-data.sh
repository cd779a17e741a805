#!/usr/bin/env bash
# The third-party data's manifest (scripts/fetch-data.sh) names the very bytes the tests
# read from ../shared/data (or $DRIFTGUARD_DATA): its SHA-256 of every licensed file is
# checked against the files there, so the optional download for a clone elsewhere fetches
# what the tests were written against. Skips in one line where the folder is absent.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${DRIFTGUARD_DATA:-$PWD/../shared/data}"
if [ ! -d "$DATA" ]; then
  echo "15-data: $DATA absent: the manifest is not checked"
  exit 0
fi
bash scripts/fetch-data.sh --check
