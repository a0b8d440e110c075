#!/usr/bin/env bash
# Create .venv when it is missing and install the project (editable) with its test extra.
# Sourced by the README commands; safe to run again (it only reinstalls when pyproject changes).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="${PYTHON:-python3}"
if [ ! -x "$root/.venv/bin/python" ]; then
    echo "bootstrap: creating $root/.venv" >&2
    "$py" -m venv "$root/.venv"
fi
# the stamp covers what the install builds from: the project file, setup.py and the C sources
# of every compiled fast path (an edited .c file is rebuilt by the next bootstrap)
hash="$(cd "$root" && { cat pyproject.toml setup.py $(find sitl autopilot -name '*.c' | sort) 2>/dev/null || true; } \
    | sha1sum | cut -c1-12)"
stamp="$root/.venv/.installed-$hash"
if [ ! -f "$stamp" ]; then
    echo "bootstrap: installing the project into .venv" >&2
    "$root/.venv/bin/python" -m pip install --quiet --upgrade pip
    "$root/.venv/bin/python" -m pip install --quiet -e "$root[test]"
    rm -f "$root"/.venv/.installed-*
    touch "$stamp"
fi
