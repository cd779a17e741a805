#!/usr/bin/env bash
# The import arrows of docs/architecture.md, checked by grep on code lines (doc
# comments may link anywhere). Fails listing every offending line.
set -euo pipefail
cd "$(dirname "$0")/../.."
fail=0
# code lines of the given files matching a pattern (comments dropped)
offenders() {
  local pattern=$1; shift
  grep -nHE "$pattern" "$@" 2>/dev/null | grep -vE '^[^:]+:[0-9]+:\s*//' || true
}
check() {
  local what=$1 pattern=$2; shift 2
  local hits
  hits=$(offenders "$pattern" "$@")
  if [ -n "$hits" ]; then
    echo "layering: $what"
    echo "$hits" | sed 's/^/  /'
    fail=1
  fi
}
mapfile -t monitor < <(find src/monitor -name '*.rs')
mapfile -t agent < <(find src/agent -name '*.rs')
mapfile -t nav < <(find src/nav -name '*.rs')
# the codec and the I/O: the only files that may name a mavlink type
codec='^src/link/(telemetry|encode|export|tlog|transport(/[a-z_]+)?|udp|frame|peer|mod)\.rs$'
mapfile -t not_codec < <(find src -name '*.rs' | grep -vE "$codec" | sort)
mavlink='mavlink::|MavMessage|MavHeader|MavlinkVersion|dialect::|link::dialect|\bdialect\b'

check "the pure tick imports no tokio, daemon, config, or link codec/transport" \
  'tokio|crate::daemon|crate::config|crate::cli|crate::link::(telemetry|encode|command|tlog|transport|udp|frame|peer|replay)|mavlink' \
  "${monitor[@]}"
check "no file outside the link's codec and transports names a mavlink type" "$mavlink" "${not_codec[@]}"
check "the navigation filter is pure: no tokio, mavlink, config, daemon, link or eval" \
  'tokio|mavlink|crate::(config|cli|daemon|link|eval)' "${nav[@]}"
# The filter's error-state layout (the offsets IP, IV, IB, IH, IE of src/nav/state.rs)
# and its covariance read by index stay inside nav/: everything else reads P through
# NavState's accessors (pos_sigma_m, axis_pvb_covs, ...), so a change of the layout
# is a change of nav/ alone.
mapfile -t not_nav < <(find src tests benches -name '*.rs' | grep -v '^src/nav/' | sort)
check "no file outside nav/ names the filter's state offsets or indexes its covariance" \
  '\b(IP|IV|IB|IH|IE)\b|\bcov\s*\[|\bcov\s*\.\s*(fixed_)?(view|slice|rows|columns|row|column|index)' \
  "${not_nav[@]}"
check "the runtime agent does not import train/ (or eval/)" 'crate::(train|eval)' "${agent[@]}"
check "the link vocabulary imports nothing of the link or of MAVLink" 'super::super|crate::link|mavlink::' $(find src/link/vocab -name '*.rs')
mapfile -t logs < <(find src/logs -name '*.rs')
check "the flight-log readers import only the link's vocabulary (and each other)" \
  'crate::(link::(telemetry|encode|export|command|tlog|transport|udp|frame|peer|replay)|daemon|monitor|config|cli|eval|nav|agent|detect|train)|mavlink::|tokio|super::super' \
  "${logs[@]}"
check "monitor, daemon and link never import the CLI's config" 'crate::(config|cli)' \
  "${monitor[@]}" $(find src/daemon src/link -name '*.rs')
check "the simulator crate never depends on the companion" 'driftguard::|use driftguard\b' $(find sitl/src -name '*.rs')
if grep -qE '^driftguard\s*=' sitl/Cargo.toml; then
  echo "layering: sitl/Cargo.toml depends on driftguard"; fail=1
fi
if [ "$fail" -ne 0 ]; then
  echo "layering: FAILED (see docs/architecture.md for the allowed arrows)"
  exit 1
fi
echo "layering: ok (monitor and nav pure, the filter's state layout only in nav, mavlink only in link's codec/transports, agent without train, sitl standalone)"
