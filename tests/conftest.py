"""Shared fixtures: everything on the CPU, each env compiled once per session."""

import json
import os
import tempfile

# pytest-xdist's workers inherit the environment this file has already changed: the first
# process (the controller, or the only one with -n 0) keeps the user's for all of them.
if "HYBRID_ASSEMBLY_TEST_USER_ENV" not in os.environ:
    os.environ["HYBRID_ASSEMBLY_TEST_USER_ENV"] = json.dumps(dict(os.environ))
USER_ENV: dict[str, str] = json.loads(os.environ["HYBRID_ASSEMBLY_TEST_USER_ENV"])
"""The environment before this file changes it (the session's cache, the compile-fast flags):
what a test that runs and times a command as a user would (tests/test_slow.py) passes it."""
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One XLA compilation cache for the session (subprocesses inherit it through the environment):
# many tests build the same env and trainer programs with their own jit objects, and a cache hit
# turns a 30 s compilation of the MJX step into a few seconds of tracing. Set
# JAX_COMPILATION_CACHE_DIR yourself to keep the cache between sessions.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="hybrid-assembly-xla-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
# The suite compiles far more than it runs (most tests trace an MJX program, run it for a few
# steps and move on), so LLVM optimises less: about 40 % less compile time for the tiny training
# run's two programs on 2 cores. Results agree with the default to the tests' tolerances; set
# XLA_FLAGS with an --xla_backend_optimization_level yourself to test at another level.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
                               " --xla_llvm_disable_expensive_passes=true").strip()

import jax  # noqa: E402
import pytest  # noqa: E402

import hybrid_assembly  # noqa: E402,F401  (XLA flags before JAX starts)
from hybrid_assembly import envs  # noqa: E402


@pytest.fixture(scope="session")
def env():
    """Default L-insertion env (P-14) with a fixed start and no sensor noise."""
    return envs.load("l_insertion", config_overrides={"start_range": (0.0,) * 6, "ft_noise_std": (0.0, 0.0)})


@pytest.fixture(scope="session")
def jit_env(env):
    """(reset, step) jitted once for the session."""
    return jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope="session")
def scripted_runs(env):
    """The scripted insertion and the straight line, rolled out once for the session."""
    from hybrid_assembly.sim import scripted

    key = jax.random.PRNGKey(0)
    return {"insertion": scripted.run(env, key, kind="insertion"), "straight": scripted.run(env, key, kind="straight")}


@pytest.fixture(scope="session")
def full_run(tmp_path_factory):
    """One tiny combined-learning run (preset 'tiny'), trained once: (parent folder, RunResult)."""
    from hybrid_assembly.learning import runs, train

    d = tmp_path_factory.mktemp("runs")
    res = runs.start(train.make_config("tiny"), d / "full", log=lambda s: None)
    return d, res


def pytest_collection_modifyitems(config, items):
    """With ``pytest -n 2`` (the default, pytest-xdist ``--dist loadgroup``) the tests that share
    a session fixture run in one worker, so each fixture is built once: the tiny training run
    (``full_run``, about 130 s of compiling) in one, the default env's programs in another."""
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        group = "full_run" if "full_run" in names else "env" if names & {"env", "jit_env", "scripted_runs"} else None
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
