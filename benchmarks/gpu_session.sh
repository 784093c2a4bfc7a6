#!/usr/bin/env bash
# One full GPU session for the env benchmark: install the carried wheels, check, time, write
# results. Run through the device tool from the repo root, with .whl/ carried:
#   HYBRID_ASSEMBLY_GIT_SHA=<sha> bash benchmarks/gpu_session.sh   (write the literal output of
#   `git rev-parse HEAD` from this machine: the device copy has no git metadata)
# Knobs: BATCHES, STEPS, CPU_ROLLOUTS, BENCH_TIMEOUT, SKIP_CHECKS, SKIP_MAIN, SWEEP="field=value ...".
# Results go to $OUT/results.jsonl (append them to benchmarks/results.jsonl here) and the
# log to $OUT/gpu_session.log.
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
LOG="$OUT/gpu_session.log"
exec > >(tee -a "$LOG") 2>&1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
echo "== host"; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc
echo "== install wheels"
python -m pip install --no-index --no-deps .whl/*.whl 2>&1 | tail -4; echo "pip exit ${PIPESTATUS[0]}"
python -c "import tyro, mujoco, mujoco.mjx, brax; print('imports ok', mujoco.__version__)" 2>&1 | grep -v -i warp
python - <<'PY' || export HYBRID_ASSEMBLY_KEEP_XLA_FLAGS=1
import hybrid_assembly, jax, jax.numpy as jnp
print("jax", jax.__version__, jax.devices()); print(float(jnp.ones(3).sum()))
PY
echo "HYBRID_ASSEMBLY_KEEP_XLA_FLAGS=${HYBRID_ASSEMBLY_KEEP_XLA_FLAGS:-0}"
if [ -z "${SKIP_CHECKS:-}" ]; then
echo "== correctness: scripted insertion and straight line on this device"
timeout 150 python -m hybrid_assembly.cli env rollout --out "$OUT/rollout" --no-plot | tail -8
timeout 100 python -m hybrid_assembly.cli env rollout --path straight --out "$OUT/rollout_straight" --no-plot | tail -8
fi
if [ -z "${SKIP_MAIN:-}" ]; then
echo "== benchmark: default solver settings"
timeout ${BENCH_TIMEOUT:-330} python -m hybrid_assembly.cli bench env --batch-sizes ${BATCHES:-256 1024 4096 16384} --steps ${STEPS:-20} \
  --cpu-rollouts ${CPU_ROLLOUTS:-512} --cpu-steps 500 --out "$OUT/results.jsonl" --tag "${TAG:-default}"
fi
for extra in ${SWEEP:-}; do
  echo "== sweep: $extra"
  timeout ${SWEEP_TIMEOUT:-170} python -m hybrid_assembly.cli bench env --batch-sizes ${SWEEP_BATCHES:-4096 16384} --steps ${STEPS:-20} \
    --no-cpu-mujoco --no-physics --out "$OUT/results.jsonl" --tag "sweep" --set $extra
done
echo "== done"
