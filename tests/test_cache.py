"""JAX's persistent compilation cache, which every CLI command turns on."""

import os
import subprocess
import sys
import textwrap

import flax.struct
import jax
import pytest

from hybrid_assembly import _xla


@flax.struct.dataclass
class S:
    """A named pytree (the stored output structure must name an importable type)."""

    x: jax.Array
    n: dict


def test_cache_folder_and_opt_out(monkeypatch, tmp_path):
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv("HYBRID_ASSEMBLY_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert _xla.cache_dir() == str(tmp_path / "hybrid-assembly" / "xla")
    monkeypatch.setenv("HYBRID_ASSEMBLY_CACHE_DIR", str(tmp_path / "mine"))
    assert _xla.cache_dir() == str(tmp_path / "mine")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))  # JAX's own variable wins
    assert _xla.cache_dir() == str(tmp_path / "jax")
    monkeypatch.setenv("HYBRID_ASSEMBLY_COMPILATION_CACHE", "0")
    assert _xla.cache_dir() is None and _xla.enable_compilation_cache() is None


@pytest.mark.slow
def test_second_process_loads_the_env_step_from_the_cache(tmp_path):
    """The env step compiled in one process is loaded, not recompiled, by the next."""
    script = textwrap.dedent(f"""
        import time, jax, jax.numpy as jnp
        import hybrid_assembly
        hybrid_assembly.enable_compilation_cache({str(tmp_path / "cache")!r})
        from hybrid_assembly import envs
        env = envs.load("l_insertion")
        s = jax.jit(env.reset)(jax.random.PRNGKey(0))
        t = time.perf_counter()
        jax.jit(env.step).lower(s, jnp.zeros(env.action_size)).compile()
        print("COMPILE", time.perf_counter() - t)
    """)
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    times = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, env=env)
        assert out.returncode == 0, out.stderr[-2000:]
        times.append(float(out.stdout.split("COMPILE")[1]))
    print(f"env step: compiled in {times[0]:.1f} s, loaded from the cache in {times[1]:.1f} s")
    assert any((tmp_path / "cache").iterdir())
    assert times[1] < 0.3 * times[0]


def test_stored_program_is_loaded_not_traced(tmp_path, monkeypatch):
    """A program goes through its exported module: stored on the first compile, loaded (no
    tracing) on the next with the same key, the same outputs either way; a new key or a damaged
    file exports again; without a cache folder it is traced as before."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from hybrid_assembly.learning import programs

    traces = []

    @jax.jit
    def f(s: S, k):
        traces.append(1)
        y = jnp.tanh(s.x @ s.x.T + k)
        return S(x=y, n={"count": s.n["count"] + 1}), {"sum": jnp.sum(y)}

    monkeypatch.setenv("HYBRID_ASSEMBLY_PROGRAM_DIR", str(tmp_path / "programs"))
    assert programs.folder() == tmp_path / "programs"
    args = (S(x=jnp.arange(12.0).reshape(3, 4) / 10, n={"count": jnp.int32(0)}), jnp.float32(0.5))
    want = f(*args)
    lines = []
    run1, how1 = programs.compile("f", f, args, "k1", log=lines.append)
    n_traced = len(traces)
    run2, how2 = programs.compile("f", f, args, "k1", log=lines.append)
    assert (how1, how2) == ("exported", "loaded") and len(traces) == n_traced, lines  # loading traced nothing
    for run in (run1, run2):
        got = run(*args)
        assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
        for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6)
    assert programs.compile("f", f, args, "k2")[1] == "exported"  # another key, another module
    stored = sorted((tmp_path / "programs").glob("f-*.jaxexport"))
    assert len(stored) == 2
    stored[0].write_bytes(b"not a program")
    hows = sorted(programs.compile("f", f, args, k, log=lines.append)[1] for k in ("k1", "k2"))
    assert hows == ["exported", "loaded"] and any("unreadable" in s for s in lines)
    donated, _ = programs.compile("f", f, args, "k1", donate=True)
    fresh = jax.tree_util.tree_map(jnp.array, args)
    out = donated(*fresh)
    assert float(out[1]["sum"]) == float(want[1]["sum"])
    monkeypatch.setenv("HYBRID_ASSEMBLY_PROGRAM_CACHE", "0")
    assert programs.folder() is None and programs.compile("f", f, args, "k1")[1] == "traced"


def test_the_cli_makes_one_cpu_device_per_core_and_training_shards_over_them():
    """The CLI's commands see one CPU device per core (``_xla.apply(host_devices=True)``), a
    plain import of the package keeps JAX's one, a user's own count wins, and the training mesh
    takes the most devices its env batch splits over."""
    script = """
import os, sys, jax
import hybrid_assembly.cli
from hybrid_assembly import _xla
from hybrid_assembly.learning import train
print("RESULT", len(jax.devices()), _xla.host_cores(), train.make_mesh(6).devices.size, train.make_mesh(16).devices.size)
"""
    def run(xla_flags=None):
        env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "HYBRID_ASSEMBLY_KEEP_XLA_FLAGS")}
        env["JAX_PLATFORMS"] = "cpu"
        if xla_flags is not None:
            env["XLA_FLAGS"] = xla_flags
        p = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        return [int(x) for x in p.stdout.split("RESULT")[1].split()]

    devices, cores, m6, m16 = run()
    assert devices == cores >= 1
    assert m6 == max(d for d in range(1, cores + 1) if 6 % d == 0)
    assert m16 == max(d for d in range(1, cores + 1) if 16 % d == 0)
    if "device_count" not in os.environ.get("XLA_FLAGS", ""):
        assert len(jax.devices("cpu")) == 1  # this process imported the package, not the CLI
    assert run("--xla_force_host_platform_device_count=4")[:4:2] == [4, 3]  # the user's count; 6 envs on 3
