"""One training program over two processes (jax.distributed, Gloo collectives on the CPU)."""

from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from hybrid_assembly.learning import distributed

SCRIPT = """
import pathlib, sys
from hybrid_assembly.learning import distributed
multi = distributed.initialize()
import jax
from hybrid_assembly.learning import runs, train
out, mode = pathlib.Path(sys.argv[1]), sys.argv[2]
cfg = train.make_config("tiny", {{"skill_path": {skill!r}}})
print("processes", jax.process_count(), "devices", jax.device_count(), "multi", multi, flush=True)
if mode == "start":
    runs.start(cfg, out, max_epochs=int(sys.argv[3]) if len(sys.argv) > 3 else None)
else:
    runs.resume(out)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _launch(script, args, processes: int, devices: int, timeout: float = 1200) -> list[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COORDINATOR", "JAX_NUM_PROC", "JAX_PROCESS"))}
    env.update(JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1",
               XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    port = _free_port()
    procs = []
    for i in range(processes):
        e = dict(env)
        if processes > 1:
            e.update(JAX_COORDINATOR_ADDRESS=f"localhost:{port}", JAX_NUM_PROCESSES=str(processes), JAX_PROCESS_ID=str(i))
        procs.append(subprocess.Popen([sys.executable, str(script), *map(str, args)], env=e, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
    outs = [p.communicate(timeout=timeout)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), "\n\n".join(outs)
    return outs


def _metrics(run_dir) -> list[dict]:
    return list(csv.DictReader(open(run_dir / "metrics.csv")))


def test_a_launch_names_all_three_variables_or_none(monkeypatch):
    for v in (*distributed.ADDRESS_VARS, "SLURM_NTASKS", "SLURM_STEP_ID", "OMPI_COMM_WORLD_SIZE"):
        monkeypatch.delenv(v, raising=False)
    assert distributed.requested() is None and distributed.initialize() is False
    monkeypatch.setenv("SLURM_NTASKS", "4")  # an sbatch allocation, not yet an srun step
    assert distributed.requested() is None
    monkeypatch.setenv("SLURM_STEP_ID", "0")
    assert distributed.requested() == "slurm"
    monkeypatch.delenv("SLURM_NTASKS")
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "localhost:1234")
    with pytest.raises(ValueError, match="JAX_NUM_PROCESSES, JAX_PROCESS_ID not set"):
        distributed.requested()
    monkeypatch.setenv("JAX_NUM_PROCESSES", "2")
    monkeypatch.setenv("JAX_PROCESS_ID", "2")
    assert distributed.requested() == "env"
    with pytest.raises(ValueError, match="must be in 0..JAX_NUM_PROCESSES-1"):
        distributed.initialize()


@pytest.mark.slow  # three launches of the tiny program (about 6 minutes on 2 cores)
def test_two_processes_train_as_one_process_with_two_devices_and_resume(tmp_path, full_run):
    """2 processes x 1 CPU device reach the metrics of 1 process x 2 devices (the same env
    batch split the same way, collectives through Gloo); a run of 2 processes stopped after
    its second epoch's checkpoint and resumed by 2 new processes ends where the uninterrupted
    one does. Only the first process writes the run's files."""
    run_dir, _ = full_run
    script = tmp_path / "train_one.py"
    script.write_text(SCRIPT.format(skill=str(run_dir / "full" / "skill")))
    one = _launch(script, [tmp_path / "one", "start"], processes=1, devices=2)
    assert "processes 1 devices 2 multi False" in one[0]
    two = _launch(script, [tmp_path / "two", "start", 2], processes=2, devices=1)
    assert all("processes 2 devices 2 multi True" in o for o in two)
    assert "epoch    2/3" in two[0] and "epoch" not in two[1].split("multi True", 1)[1]  # process 1 prints nothing
    assert [int(r["epoch"]) for r in _metrics(tmp_path / "two")][-1] == 2
    _launch(script, [tmp_path / "two", "resume"], processes=2, devices=1)
    a, b = _metrics(tmp_path / "one"), _metrics(tmp_path / "two")
    assert [r["epoch"] for r in a] == [r["epoch"] for r in b] == ["0", "1", "2", "3"]
    skip = {"wall_s", "env_steps_per_s"}
    for ra, rb in zip(a, b):
        for k in ra:
            if k in skip:
                continue
            x, y = float(ra[k]), float(rb[k])
            np.testing.assert_allclose(y, x, rtol=1e-4, atol=1e-5, equal_nan=True, err_msg=f"epoch {ra['epoch']} {k}")
    assert (tmp_path / "two" / "final.json").exists() and sorted(p.name for p in (tmp_path / "two" / "policies").glob("*.msgpack"))
