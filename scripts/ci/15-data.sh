#!/usr/bin/env bash
# Third-party data stays out of the repository, and the optional download fetches the
# files the tests read:
# - no file tracked by git has the bytes (SHA-256) of a file of ../shared/data (or
#   $DRIFTGUARD_DATA), and none under fixtures/ is a flight log, tlog or RINEX file by
#   its name: fixtures/ holds only what the project makes itself (and a font whose
#   licence travels with it);
# - scripts/fetch-data.sh's manifest names the very bytes of ../shared/data's licensed
#   files (its --check), so a clone elsewhere downloads what the tests were written
#   against.
# Skips the data checks in one line where the folder is absent.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${DRIFTGUARD_DATA:-$PWD/../shared/data}"
failed=0

named=$(git ls-files fixtures | grep -Ei '\.(tlog|bin|ulg|[0-9][0-9][onpg])$' || true)
if [ -n "$named" ]; then
  echo "15-data: third-party formats committed under fixtures/:"
  echo "$named"
  failed=1
fi

if [ ! -d "$DATA" ]; then
  echo "15-data: $DATA absent: the copies and the manifest are not checked"
  exit "$failed"
fi
theirs=$(find "$DATA" -type f ! -name 'README*' -exec sha256sum {} + | sort)
ours=$(git ls-files -z | xargs -0 sha256sum | sort)
copies=$(join <(cut -d' ' -f1 <<<"$theirs" | sort -u) <(cut -d' ' -f1 <<<"$ours" | sort -u) || true)
if [ -n "$copies" ]; then
  echo "15-data: files of $DATA committed into the repository:"
  grep -F -f <(echo "$copies") <<<"$ours"
  failed=1
else
  echo "15-data: none of the $(grep -c . <<<"$theirs") files of $DATA is committed ($(grep -c . <<<"$ours") tracked files checked)"
fi
bash scripts/fetch-data.sh --check || failed=1
exit "$failed"
