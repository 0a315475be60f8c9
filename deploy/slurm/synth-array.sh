#!/usr/bin/env bash
# synth on Slurm: an array of SHARDS tasks renders a run of N samples, one shard per task,
# each into its own folder on a shared file system; a requeued or restarted task continues its
# shard with --resume. Submit, then merge once the array has finished:
#
#   jobid=$(sbatch --parsable deploy/slurm/synth-array.sh)
#   sbatch --dependency=afterok:$jobid --wrap "synth merge --link --out $ROOT/merged $ROOT/shard-*"
#
# See docs/cluster.md.
#SBATCH --job-name=synth-chair-1m
#SBATCH --array=0-99%25
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=02:00:00
#SBATCH --requeue
#SBATCH --output=synth-%A_%a.log
set -euo pipefail

N=${N:-1000000}
SEED=${SEED:-1}
CATEGORY=${CATEGORY:-chair}
ROOT=${ROOT:-/shared/synth/chair-1m}
# Further generate flags, e.g. "--size 640x480 --scene /shared/scenes/chair.toml".
EXTRA_ARGS=${EXTRA_ARGS:-}
export NODEVICE_SELECT=1

index=$((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0}))
out="$ROOT/shard-$(printf %04d "$index")"
if [ -f "$out/manifest.json" ]; then
  exec synth generate --resume --out "$out" --quiet
fi
# --shard-from-env reads SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_COUNT.
# shellcheck disable=SC2086 # EXTRA_ARGS is a list of flags
exec synth generate --category "$CATEGORY" --n "$N" --seed "$SEED" --shard-from-env \
  --out "$out" --quiet $EXTRA_ARGS
