#!/usr/bin/env bash
# One training program over several GPUs and hosts: SLURM starts one task per GPU, JAX's
# runtime finds its coordinator, count and index from SLURM's variables (jax.distributed),
# and the env batch is sharded over all the tasks' GPUs (docs/scaling.md). The run folder must
# be on a file system every node sees; only task 0 writes its files, every task its share of
# each checkpoint. A job cut by its time limit resumes: resubmit with `--resume RUN` as ARGS.
#
#   sbatch --nodes=2 --ntasks-per-node=4 --gpus-per-task=1 scripts/slurm_train.sh \
#       --preset paper --num-envs 1024 --out runs/l_2x4
#   sbatch --nodes=2 --ntasks-per-node=4 --gpus-per-task=1 scripts/slurm_train.sh --resume runs/l_2x4
#
# --num-envs must be a multiple of the number of GPUs. Edit the #SBATCH lines for your cluster.
#SBATCH --job-name=ha-train
#SBATCH --cpus-per-task=8
#SBATCH --mem-per-gpu=32G
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%j.out
set -euo pipefail
[ "$#" -gt 0 ] || { echo "usage: sbatch [SLURM options] scripts/slurm_train.sh TRAIN_ARGS..." >&2; exit 2; }
if [ -n "${VENV:-}" ]; then source "$VENV/bin/activate"; fi
echo "train on ${SLURM_JOB_NUM_NODES:-1} node(s), ${SLURM_NTASKS:-1} task(s): $*"
srun hybrid-assembly train "$@"
