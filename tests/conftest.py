"""Shared fixtures: everything on the CPU, each env compiled once per session."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402

import envs  # noqa: E402
import hybrid_assembly  # noqa: E402,F401  (XLA flags before JAX starts)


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
    from hybrid_assembly import scripted

    key = jax.random.PRNGKey(0)
    return {"insertion": scripted.run(env, key, kind="insertion"), "straight": scripted.run(env, key, kind="straight")}


@pytest.fixture(scope="session")
def full_run(tmp_path_factory):
    """One tiny combined-learning run (preset 'tiny'), trained once: (parent folder, RunResult)."""
    from hybrid_assembly import runs, train

    d = tmp_path_factory.mktemp("runs")
    res = runs.start(train.make_config("tiny"), d / "full", log=lambda s: None)
    return d, res
