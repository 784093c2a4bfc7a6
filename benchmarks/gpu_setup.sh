# Sourced by the GPU session scripts after they set OUT and their log: the clock, the host
# line, the carried wheels installed (.whl/, from scripts/fetch_gpu_wheels.sh) and the import
# check. Defines stamp "message" (seconds since the start, then the message).
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=disable PYTHONUNBUFFERED=1
T0=$(date +%s)
stamp() { echo "[$(( $(date +%s) - T0 )) s] $*"; }
stamp "== host"; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc
stamp "== install wheels"
python -m pip install -q --no-index --no-deps .whl/*.whl 2>&1 | tail -2
python -c "import hybrid_assembly, jax, mujoco; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1 | grep -v -i warp
# What every session script runs its programs with: no preallocation (several processes share
# the GPU), the XLA cache and stored programs in /tmp, run folders under $RUNS; unpack NAME
# unpacks what earlier calls brought back (gpu_results/NAME.tar.gz, carried), so finished
# programs are skipped.
export XLA_PYTHON_CLIENT_PREALLOCATE="${XLA_PYTHON_CLIENT_PREALLOCATE:-false}"
export HYBRID_ASSEMBLY_CACHE_DIR="${HYBRID_ASSEMBLY_CACHE_DIR:-/tmp/xla-cache}"
RUNS=/tmp/runs; mkdir -p "$RUNS"
CLI="python -m hybrid_assembly.cli"
unpack() {
  if [ -f "gpu_results/$1.tar.gz" ]; then
    tar xzf "gpu_results/$1.tar.gz" -C "$RUNS" && stamp "unpacked $(ls "$RUNS/$1" | wc -l) entries from earlier calls"
  fi
}
