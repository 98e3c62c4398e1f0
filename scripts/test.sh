#!/usr/bin/env bash
# The whole test suite of bench, from a fresh clone: unit tests, integration tests, doc tests, the
# Python package for own planners (in a fresh venv, then two of its planners through `bench run`),
# and the deploy checks.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
# The exec planner tests drive the examples through the bench-planner package (python/): it goes
# into the project's .venv (the one scripts/setup.sh makes for libtorch, or a new one).
[ -x .venv/bin/pip ] || python3 -m venv .venv
.venv/bin/pip install --quiet --disable-pip-version-check ./python
cargo test --workspace --locked "$@"
BENCH_BIN="${CARGO_TARGET_DIR:-target}/debug/bench" bash scripts/check-python.sh
bash scripts/check-deploy.sh
