#!/usr/bin/env bash
# The whole test suite of bench, from a fresh clone: unit tests, integration tests, doc tests.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo test --workspace --locked "$@"
bash scripts/check-deploy.sh
