#!/usr/bin/env bash
# One shard of a bench run per array task. Submit through submit.sh, which sets the array size
# to SHARDS and queues the merge after every shard succeeded.
#SBATCH --job-name=bench-shard
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --output=bench-shard-%A_%a.log
set -euo pipefail

: "${RUN_ROOT:?set RUN_ROOT to a folder on storage every node sees}"
: "${SHARDS:?set SHARDS to the number of array tasks}"
BENCH=${BENCH:-bench}
PLANNERS=${PLANNERS:-baselines}
SEEDS=${SEEDS:-3}
SCENES=${SCENES:-heldout}

# bench reads the shard index from SLURM_ARRAY_TASK_ID; a rerun of a task resumes its shard.
"$BENCH" --threads "${SLURM_CPUS_PER_TASK:-1}" run \
    --planners "$PLANNERS" --seeds "$SEEDS" --scenes "$SCENES" \
    --shards "$SHARDS" --out "$RUN_ROOT/shard-${SLURM_ARRAY_TASK_ID}"
