#!/usr/bin/env bash
# Bakes a scene on Slurm: a job array of N shards, then a merge job that runs when all of them
# succeeded (--dependency=afterok), writing OUT.exr (and its .glb, .png, .json) byte for byte as
# a one-machine bake would. Prints both job ids.
#   deploy/slurm/submit.sh SCENE.toml N OUT.exr
# Extra sbatch options (partition, account, time) go in SBATCH_* variables, which sbatch reads.
set -euo pipefail
if [[ $# -ne 3 ]] || ! [[ $2 =~ ^[1-9][0-9]*$ ]]; then
  echo "usage: $0 SCENE.toml N OUT.exr   (N: the number of shards, 1 or more)" >&2
  exit 2
fi
here=$(cd "$(dirname "$0")" && pwd)
abs() { (cd "$(dirname "$1")" && echo "$(pwd)/$(basename "$1")"); }
[[ -f $1 ]] || { echo "submit.sh: $1: no such scene file" >&2; exit 2; }
scene=$(abs "$1")
shards=$2
mkdir -p "$(dirname "$3")"
out=$(abs "$3")
shard_dir="${out%.exr}.shards"
mkdir -p "$shard_dir"
bin=${SPARKLEBAKE:-sparklebake}
array=$(sbatch --parsable --array="0-$((shards - 1))" --chdir="$shard_dir" \
  --export="ALL,SCENE=$scene,SHARDS=$shards,SHARD_DIR=$shard_dir,SPARKLEBAKE=$bin" "$here/sparklebake.sbatch")
array=${array%%;*}
merge=$(sbatch --parsable --dependency="afterok:$array" --job-name=sparklebake-merge --chdir="$shard_dir" \
  --output="$shard_dir/merge-%j.log" --wrap="'$bin' merge --out '$out' '$shard_dir'/s*.exr")
merge=${merge%%;*}
echo "array job $array ($shards shards into $shard_dir)"
echo "merge job $merge (afterok:$array, writes $out)"
