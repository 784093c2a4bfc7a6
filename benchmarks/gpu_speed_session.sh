#!/usr/bin/env bash
# One GPU call for the env's speed (issue 14), each stage under its own timeout so that the
# whole fits one 600 s device call and every finished stage's rows come back:
#   1. install the carried wheels; the env step on the device (jax, devices);
#   2. bench env: policy steps/s, bare mjx.step and XLA's memory per env from batch 256 to
#      65536, and all-core CPU MuJoCo on the same host (with the scripted insertion / straight
#      line checks on this device);
#   3. bench tick: the subtractive per-tick profile at one batch (PROFILE_BATCH, default 16384);
#   4. levers: the full env step with each of LEVERS (FIELD=VALUE env overrides) at LEVER_BATCHES.
# Run from the repo root through the device tool with .whl/ carried:
#   HYBRID_ASSEMBLY_GIT_SHA=$(git rev-parse HEAD) bash benchmarks/gpu_speed_session.sh
# Rows go to $OUT/results.jsonl (append them to benchmarks/results.jsonl here), the log to
# $OUT/gpu_speed_session.log.
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
LOG="$OUT/gpu_speed_session.log"
exec > >(tee -a "$LOG") 2>&1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
export HYBRID_ASSEMBLY_CACHE_DIR="${HYBRID_ASSEMBLY_CACHE_DIR:-/tmp/xla-cache}"
T0=$(date +%s)
stamp() { echo "[$(( $(date +%s) - T0 )) s] $*"; }
stamp "== host"; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc
stamp "== install wheels"
python -m pip install --no-index --no-deps .whl/*.whl 2>&1 | tail -2; echo "pip exit ${PIPESTATUS[0]}"
python -c "import hybrid_assembly, jax, mujoco; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1 | grep -v -i warp
CLI="python -m hybrid_assembly.cli"
stamp "== bench env (scaling, memory, CPU MuJoCo)"
timeout ${ENV_TIMEOUT:-210} $CLI bench env --batch-sizes ${BATCHES:-256 1024 4096 16384 32768 65536} --steps ${STEPS:-10} \
  --cpu-rollouts ${CPU_ROLLOUTS:-512} --out "$OUT/results.jsonl" --tag "${TAG:-scaling}"
echo "bench env exit $?"
stamp "== bench tick (profile at batch ${PROFILE_BATCH:-16384})"
timeout ${TICK_TIMEOUT:-180} $CLI bench tick --batch-sizes ${PROFILE_BATCH:-16384} --steps 4 --repeats 3 \
  --out "$OUT/results.jsonl" --tag "${TAG:-scaling}"
echo "bench tick exit $?"
for lever in ${LEVERS:-ik_solver=cholesky scene.max_contact_points=4}; do
  stamp "== lever $lever"
  timeout ${LEVER_TIMEOUT:-70} $CLI bench env --batch-sizes ${LEVER_BATCHES:-16384 65536} --steps ${STEPS:-10} \
    --no-cpu-mujoco --no-physics --out "$OUT/results.jsonl" --tag "lever" --set "$lever"
  echo "lever exit $?"
done
stamp "== done"
