#!/usr/bin/env bash
# The test command of the README: makes (or reuses) the project's virtual environment in .venv,
# installs hilnav with its test extra (and MAVProxy without its GUI dependencies, for the
# ground-station test), then runs lint (ruff), type checking (mypy) and the test suite (pytest):
# every test outside tests/system on all cores (pytest-xdist), then the real-time flights of
# tests/system alone, since their timing checks do not hold beside CPU-bound tests.
# Extra arguments go to one pytest run in this process instead, e.g. `bash tests/run.sh -k nav -x`.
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
if [ "$#" -gt 0 ]; then
    exec "$VPY" -m pytest -q "$@"
fi
rc=0
"$VPY" -m pytest -q -n auto --ignore=tests/system || rc=$?
echo "== pytest tests/system (real time, alone)"
"$VPY" -m pytest -q tests/system || rc=$?
exit "$rc"
