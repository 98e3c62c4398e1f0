#!/usr/bin/env bash
# The main job of bench, from a fresh clone: describe the 100 held-out scenes of the embedded
# urban world, then run every planner over them with 3 seeds: the rule baselines and the six
# learned planners of the SoftCTRL paper (BC-perturb, BPTT, PPO, SAC, SAC-ExKL, SAC-ImKL).
# Checkpoints of the cpu profile that are missing from models/ are trained first (about 62 minutes
# on 2 cores), then reused. The report ends with compare.md and claims.md.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --release --locked
bench="${CARGO_TARGET_DIR:-target}/release/bench"
"$bench" scenes stats --set heldout
"$bench" run --planners baselines,all --profile cpu --models "${BENCH_MODELS:-models}" --seeds 3 --scenes heldout --out "${BENCH_RUN_DIR:-runs/main}" "$@"
