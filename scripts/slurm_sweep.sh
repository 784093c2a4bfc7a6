#!/usr/bin/env bash
# One sweep over the machines of a SLURM array: each array task runs its share of the sweep's
# programs (`hybrid-assembly sweep FILE --shard I/N`, disjoint shares fixed by the file), all
# writing into one sweep folder on the cluster's shared file system. Finished programs are
# skipped and cut ones resume from their checkpoints, so a resubmitted array continues.
#
#   sbatch --array=0-3 scripts/slurm_sweep.sh experiments/result2_paper_gpu.json runs/result2
#   # once every task has ended (or as a dependent job: sbatch --dependency=afterany:JOBID ...):
#   hybrid-assembly sweep experiments/result2_paper_gpu.json --out runs/result2 --collect
#
# Edit the #SBATCH lines for your cluster (partition, account, time). Each task gets one GPU;
# JOBS programs run at once on it (a program of the paper's 64 envs leaves a GPU mostly idle).
#SBATCH --job-name=ha-sweep
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=8
#SBATCH --mem=32G
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
SPEC="${1:?usage: sbatch --array=0-(N-1) scripts/slurm_sweep.sh SWEEP.json [OUT]}"
OUT="${2:-}"
: "${SLURM_ARRAY_TASK_ID:?submit as an array job: sbatch --array=0-(N-1) ...}"
I="$SLURM_ARRAY_TASK_ID"
# SLURM_ARRAY_TASK_COUNT is set by SLURM >= 18; with --array=0-(N-1) the count is MAX + 1.
N="${SLURM_ARRAY_TASK_COUNT:-$((SLURM_ARRAY_TASK_MAX + 1))}"
JOBS="${JOBS:-2}"
# An environment of the project (`pip install -e .` or a venv on the shared file system).
if [ -n "${VENV:-}" ]; then source "$VENV/bin/activate"; fi
echo "share $I/$N of $SPEC on $(hostname), $(date -u +%FT%TZ)"
hybrid-assembly sweep "$SPEC" ${OUT:+--out "$OUT"} --shard "$I/$N" --jobs "$JOBS"
