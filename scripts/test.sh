#!/usr/bin/env bash
# The README's test command: bootstrap .venv, lint, run the test suite.
# Extra arguments go to pytest (e.g. `scripts/test.sh -k trim`, `scripts/test.sh --runslow`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
.venv/bin/python -m ruff check sitl autopilot groundstation tests scripts
.venv/bin/python scripts/gen_param_doc.py --check
exec .venv/bin/python -m pytest "$@"
