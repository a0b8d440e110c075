#!/usr/bin/env bash
# The README's main command. Until the fleet exists it prints the X-Cell trim and natural-mode
# report (physical and thesis profiles at 0, 10 and 20 m/s). Extra arguments go to xcell-report.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
exec "$root/.venv/bin/xcell-report" "$@"
