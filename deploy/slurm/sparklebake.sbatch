#!/bin/bash
# One shard of a sparklebake job array: bakes shard $SLURM_ARRAY_TASK_ID of $SHARDS of the
# scene $SCENE into $SHARD_DIR/s$SLURM_ARRAY_TASK_ID.exr. submit.sh sets the array and the
# variables and queues the merge after it; by hand:
#   sbatch --array=0-15 --export=ALL,SCENE=$PWD/car.toml,SHARDS=16,SHARD_DIR=$PWD/shards sparklebake.sbatch
# The binary is $SPARKLEBAKE, else sparklebake on the PATH. Shards are deterministic, so a
# failed task can be re-run alone (sbatch --array=7 ...) and the merge still gives the bytes of
# a one-machine bake.
#SBATCH --job-name=sparklebake
#SBATCH --cpus-per-task=2
#SBATCH --output=sparklebake-%A_%a.log
set -euo pipefail
exec "${SPARKLEBAKE:-sparklebake}" bake --quiet --scene "$SCENE" \
  --shard "$SLURM_ARRAY_TASK_ID/$SHARDS" --out "$SHARD_DIR/s$SLURM_ARRAY_TASK_ID.exr"
