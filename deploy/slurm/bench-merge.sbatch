#!/usr/bin/env bash
# Merges the shards of a run into RUN_ROOT/merged and writes its report (tables, plots).
#SBATCH --job-name=bench-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
#SBATCH --time=00:30:00
#SBATCH --output=bench-merge-%j.log
set -euo pipefail

: "${RUN_ROOT:?set RUN_ROOT to the folder the shards wrote}"
BENCH=${BENCH:-bench}

shopt -s nullglob
shards=("$RUN_ROOT"/shard-*)
if [ "${#shards[@]}" -eq 0 ]; then
    echo "no shard directories under $RUN_ROOT" >&2
    exit 1
fi
"$BENCH" merge "${shards[@]}" --out "$RUN_ROOT/merged"
