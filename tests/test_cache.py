"""JAX's persistent compilation cache, which every CLI command turns on."""

import os
import subprocess
import sys
import textwrap

import pytest

from hybrid_assembly import _xla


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
