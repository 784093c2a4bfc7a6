#!/usr/bin/env bash
# One GPU call for the env's speed (issue 14), each stage under its own timeout so that the
# whole fits one 600 s device call and every finished stage's rows come back:
#   1. install the carried wheels; the env step on the device (jax, devices);
#   2. bench env: policy steps/s and XLA's memory per env from batch 256 to 65536;
#   3. bench tick: the subtractive per-tick profile at one batch (PROFILE_BATCH, default 16384)
#      for the parts in PARTS (rows appended per batch);
#   4. levers: the full env step with each of LEVERS (FIELD=VALUE env overrides) at LEVER_BATCHES;
#   5. all-core CPU MuJoCo on the same host (the 4x comparison).
# Measured on an H200 at 6dae92d: each bench env batch costs about 25 s of compilation; with
# bare physics and the CPU rows as well, stage 2 got through two batches in 210 s.
# STAGES (default "env tick levers cpu") picks the stages after the install.
# Run from the repo root through the device tool with .whl/ carried:
#   HYBRID_ASSEMBLY_GIT_SHA=$(git rev-parse HEAD) bash benchmarks/gpu_speed_session.sh
# Rows go to $OUT/results.jsonl (append them to benchmarks/results.jsonl here), the log to
# $OUT/gpu_speed_session.log.
set -uo pipefail
OUT="${OUT:-/tmp/out}"; mkdir -p "$OUT"
LOG="$OUT/gpu_speed_session.log"
exec > >(tee -a "$LOG") 2>&1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
# No rendering in a benchmark; an image whose MUJOCO_GL names a GL it lacks (egl) fails at import.
export MUJOCO_GL=disable
export HYBRID_ASSEMBLY_CACHE_DIR="${HYBRID_ASSEMBLY_CACHE_DIR:-/tmp/xla-cache}"
T0=$(date +%s)
stamp() { echo "[$(( $(date +%s) - T0 )) s] $*"; }
stamp "== host"; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc
stamp "== install wheels"
python -m pip install --no-index --no-deps .whl/*.whl 2>&1 | tail -2; echo "pip exit ${PIPESTATUS[0]}"
python -c "import hybrid_assembly, jax, mujoco; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1 | grep -v -i warp
CLI="python -m hybrid_assembly.cli"
STAGES="${STAGES:-env tick levers cpu}"
has() { [[ " $STAGES " == *" $1 "* ]]; }
if has env; then
stamp "== bench env (scaling and memory; no bare-physics or CPU rows, which cost a compile or minutes each)"
timeout ${ENV_TIMEOUT:-240} $CLI bench env --batch-sizes ${BATCHES:-256 1024 4096 16384 32768 65536} --steps ${STEPS:-10} \
  --no-physics --no-cpu-mujoco --out "$OUT/results.jsonl" --tag "${TAG:-scaling}"
echo "bench env exit $?"
fi
if has tick; then
stamp "== bench tick (profile at batch ${PROFILE_BATCH:-16384}: ${PARTS:-measure controller ik_solve failsafe noise})"
timeout ${TICK_TIMEOUT:-180} $CLI bench tick --batch-sizes ${PROFILE_BATCH:-16384} --steps 4 --repeats ${REPEATS:-2} \
  --parts ${PARTS:-measure controller ik_solve failsafe noise} --out "$OUT/results.jsonl" --tag "${TAG:-scaling}"
echo "bench tick exit $?"
fi
has levers && for lever in ${LEVERS:-scene.max_contact_points=8 scene.max_contact_points=12}; do
  stamp "== lever $lever"
  timeout ${LEVER_TIMEOUT:-70} $CLI bench env --batch-sizes ${LEVER_BATCHES:-16384 65536} --steps ${STEPS:-10} \
    --no-cpu-mujoco --no-physics --out "$OUT/results.jsonl" --tag "lever" --set "$lever"
  echo "lever exit $?"
done
if has cpu; then
stamp "== all-core CPU MuJoCo on this host (plus one small MJX batch)"
timeout ${CPU_TIMEOUT:-150} $CLI bench env --batch-sizes 256 --steps ${STEPS:-10} --no-physics --cpu-rollouts ${CPU_ROLLOUTS:-512} \
  --out "$OUT/results.jsonl" --tag "${TAG:-scaling}"
echo "cpu mujoco exit $?"
fi
stamp "== done"
