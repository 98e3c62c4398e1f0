#!/usr/bin/env bash
# Submits a bench run as a Slurm job array of SHARDS tasks plus a merge job that runs after all
# of them succeeded. Usage:
#   RUN_ROOT=/shared/bench/run1 SHARDS=8 PLANNERS=baselines SEEDS=3 bash deploy/slurm/submit.sh
# Extra arguments go to both sbatch calls (e.g. --partition=gpu --gres=gpu:1 on a GPU node).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
: "${RUN_ROOT:?set RUN_ROOT to a folder on storage every node sees}"
: "${SHARDS:?set SHARDS to the number of shards}"
export RUN_ROOT SHARDS
mkdir -p "$RUN_ROOT"
array_job=$(sbatch --parsable --export=ALL --array="0-$((SHARDS - 1))" "$@" "$here/bench-shard.sbatch")
merge_job=$(sbatch --parsable --export=ALL --dependency="afterok:${array_job}" "$@" "$here/bench-merge.sbatch")
echo "submitted shards as job ${array_job} (array 0-$((SHARDS - 1))), merge as job ${merge_job}"
