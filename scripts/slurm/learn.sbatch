#!/bin/bash
#SBATCH --job-name=moirl-learn
#SBATCH --cpus-per-task=4
#SBATCH --output=moirl-learn-%A_%a.out
# One shard of a moirl run per task of a Slurm job array:
#   sbatch --array=1-N learn.sbatch N LEARN_OPTIONS...
# N is the number of shards (the array's size); keep it when resubmitting some of the tasks
# (sbatch --array=3,7 learn.sbatch N ...): task i runs shard i/N, and --jobs follows the
# task's CPUs (--cpus-per-task).
set -euo pipefail
shards=${1:?usage: sbatch --array=1-N learn.sbatch N LEARN_OPTIONS...}
shift
: "${SLURM_ARRAY_TASK_ID:?not an array task: submit with sbatch --array=1-$shards}"
exec moirl learn "$@" --shard "${SLURM_ARRAY_TASK_ID}/${shards}" --jobs "${SLURM_CPUS_PER_TASK:-1}"
