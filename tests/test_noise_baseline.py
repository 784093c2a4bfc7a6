"""The exploration-noise baseline's AR(1) noise (experiments/noise_baseline.py): its law, not an env."""

import jax
import numpy as np
import pytest

from hybrid_assembly.experiments import noise_baseline as nb


@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_ar1_noise_has_a_standard_normal_marginal_and_the_asked_correlation(rho):
    e = np.asarray(nb.ar1_noise(jax.random.PRNGKey(0), 400, (256,), rho))
    assert e.shape == (400, 256)
    assert abs(e.mean()) < 0.05 and abs(e.std() - 1.0) < 0.05
    lag1 = np.mean(e[1:] * e[:-1]) / np.mean(e * e)
    assert abs(lag1 - rho) < 0.03
    assert abs(e[0].std() - 1.0) < 0.15  # started in its stationary law, not at zero


def test_ar1_noise_refuses_a_correlation_outside_zero_one():
    with pytest.raises(ValueError, match="rho"):
        nb.ar1_noise(jax.random.PRNGKey(0), 10, (2,), 1.0)
