#!/usr/bin/env bash
# Checks the Python package for own planners (python/, `bench-planner`): installs it into a fresh
# virtual environment, runs its unit tests, and, where BENCH_BIN names a bench executable, runs
# the two example planners of examples/python/ through `bench run` end to end.
#   bash scripts/check-python.sh
#   BENCH_BIN=target/release/bench bash scripts/check-python.sh
# PYTHON picks the interpreter (python3 by default). The package and msgpack come from PyPI.
set -euo pipefail

bench_bin=""
if [ -n "${BENCH_BIN:-}" ]; then
    if ! bench_bin="$(command -v -- "$BENCH_BIN")" || [ ! -x "$bench_bin" ] || [ -d "$bench_bin" ]; then
        echo "check-python: BENCH_BIN=$BENCH_BIN is not an executable" >&2
        exit 1
    fi
    case "$bench_bin" in
        /*) ;;
        *) bench_bin="$PWD/$bench_bin" ;;
    esac
fi
cd "$(dirname "$0")/.."

tmp="$(mktemp -d "${TMPDIR:-/tmp}/check-python.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
venv="$tmp/venv"
export PYTHONDONTWRITEBYTECODE=1

if ! "${PYTHON:-python3}" -m venv "$venv"; then
    echo "check-python: cannot create a virtual environment with ${PYTHON:-python3} -m venv" >&2
    exit 1
fi
# setuptools builds in the source tree; a build/ left from before could bring back removed files.
rm -rf python/build python/bench_planner.egg-info
"$venv/bin/pip" install --quiet ./python
"$venv/bin/python" -m unittest discover -s python/tests

if [ -z "$bench_bin" ]; then
    echo "check-python: package and unit tests pass (set BENCH_BIN to a bench executable for the end-to-end run)"
    exit 0
fi
status=0
"$bench_bin" run \
    --planners "exec:$venv/bin/bench-planner examples/python/cruise.py" \
    --planners "exec:$venv/bin/bench-planner examples/python/stopper.py" \
    --seeds 1 --count 2 --out "$tmp/run" || status=$?
if [ -f "$tmp/run/tables.md" ]; then
    cat "$tmp/run/tables.md"
fi
if [ "$status" -ne 0 ]; then
    echo "check-python: $bench_bin run with the example planners exited with status $status" >&2
    exit 1
fi
# Each planner is tabulated under the name it gives in its handshake.
for name in python-cruise python-lane-idm; do
    if ! grep -q "^| $name |" "$tmp/run/tables.md"; then
        echo "check-python: tables.md has no row named $name (its handshake name)" >&2
        exit 1
    fi
done
echo "check-python: package, unit tests and the end-to-end run with $bench_bin pass"
