#!/usr/bin/env bash
# The README's main job: three X-Cells fly the source's four-step formation mission
# (groundstation/missions/source_four_step.toml) over Zenoh, with the router embedded in
# xcell-fleet, in lockstep as fast as the machine allows; the report (PNG plots and
# summary.json) goes to var/fleet/report and its path is printed at the end.
# Extra arguments go to xcell-fleet (e.g. --speedup 1, --transport udp, --report DIR).
# The trim and natural-mode report of the model is `.venv/bin/xcell-report`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
exec "$root/.venv/bin/xcell-fleet" --count 3 --mission groundstation/missions/source_four_step.toml \
    --transport zenoh --speedup 0 --log-dir var/fleet/logs --report var/fleet/report "$@"
