#!/usr/bin/env bash
# The main job of bench, from a fresh clone. Until planners land it generates the 100 held-out
# scenes of the embedded urban world and describes them; it will become `bench run --planners all`.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --locked
"${CARGO_TARGET_DIR:-target}"/release/bench scenes stats --set heldout "$@"
