#!/usr/bin/env bash
# The test command of the README: makes (or reuses) the project's virtual environment in .venv,
# installs hilnav with its test extra (and MAVProxy without its GUI dependencies, for the
# ground-station test), then runs lint (ruff), type checking (mypy) and the test suite (pytest).
# Extra arguments go to pytest, e.g. `bash tests/run.sh -k nav -x`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
VPY=.venv/bin/python
"$VPY" -m pip install -q --disable-pip-version-check --upgrade pip >/dev/null
"$VPY" -m pip install -q --disable-pip-version-check -e '.[test]'
# MAVProxy's wheel would pull vtk/opencv/wxPython otherwise (reference/mavlink.md §5)
"$VPY" -m pip install -q --disable-pip-version-check --no-deps 'MAVProxy>=1.8'
echo "== ruff"
"$VPY" -m ruff check hilnav drivers sim tests
echo "== mypy"
"$VPY" -m mypy
echo "== pytest"
exec "$VPY" -m pytest -q "$@"
