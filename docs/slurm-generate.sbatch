#!/bin/bash
# A sweep as a Slurm job array: each array task runs one shard; `generate` reads its shard
# from SLURM_ARRAY_TASK_ID (counted from SLURM_ARRAY_TASK_MIN) and SLURM_ARRAY_TASK_COUNT.
# All shards write into one dataset directory on a shared file system (one that honours
# flock); the last shard to finish leaves the LeRobot files covering every finished unit.
# A shard that was preempted or timed out is rerun with the same command: --resume skips the
# units it finished and continues the interrupted search from its checkpoint.
#
#   sbatch --array=0-15 docs/slurm-generate.sbatch
#
#SBATCH --job-name=motiondisco
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=12:00:00
#SBATCH --output=logs/%x-%A_%a.out
#SBATCH --requeue

set -euo pipefail
OUT=${OUT:-/shared/datasets/motiondisco-benchmark}
CONFIG=${CONFIG:-sweeps/benchmark.toml}
mkdir -p logs "$OUT"
# --resume: a requeued task continues; a first run with nothing to resume starts afresh.
srun motiondisco generate --config "$CONFIG" --out "$OUT" --resume
