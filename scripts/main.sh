#!/usr/bin/env bash
# The main job of bench, from a fresh clone: describe the 100 held-out scenes of the embedded
# urban world, then run every planner that exists over them with 3 seeds. Until the learned
# planners land that is the rule baselines; then it becomes `bench run --planners all`.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --locked
bench="${CARGO_TARGET_DIR:-target}/release/bench"
"$bench" scenes stats --set heldout
"$bench" run --planners baselines --seeds 3 --scenes heldout --out "${BENCH_RUN_DIR:-runs/main}" "$@"
