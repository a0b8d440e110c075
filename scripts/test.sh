#!/usr/bin/env bash
# The README's test command: bootstrap .venv, lint, run the test suite.
# Extra arguments go to pytest (e.g. `scripts/test.sh -k trim`, `scripts/test.sh --runslow`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
.venv/bin/python -m ruff check sitl autopilot groundstation tests scripts
.venv/bin/python scripts/gen_param_doc.py --check
# Two worker processes (pytest-xdist) by default: most process tests are a lockstep SITL +
# autopilot pair, serial by nature, so two of them at once fill a 2-core machine. Every test
# picks free instance numbers and ports through the harness' lock file, so workers never share
# one. XCELL_TEST_WORKERS=0 runs in one process; a later `-n K` argument overrides it.
workers="${XCELL_TEST_WORKERS:-2}"
exec .venv/bin/python -m pytest -n "$workers" "$@"
