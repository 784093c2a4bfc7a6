"""The action spaces of the paper's Table I and their mapping onto controller parameters.

An action is a vector in ``[-1, 1]^n`` laid out as ``[a_p (6), K_p^p (n_pd), K_p^f (n_pi), S (n_s)]``:

============  ======  =====  =====  =====
model          a_p     PD     PI     S
============  ======  =====  =====  =====
P-9             6       1      1      1
P-14            6       1      1      6
P-19            6       6      6      1
P-24            6       6      6      6
============  ======  =====  =====  =====

A "1" column is one value shared by all six axes. The mapping (defaults in
:class:`GainRanges`):

* ``a_p = a * pose_scale``: an extra twist (m/s, rad/s) added to the PD output.
* ``K_p^p = pd_base * pd_range ** a`` (multiplicative around the base, so ``a = 0`` gives the
  base gain and ``a = +-1`` the base times or divided by the range); ``K_d^p = 2 sqrt(K_p^p)``.
* ``K_p^f = pi_base * pi_range ** a``; ``K_i^f = 0.01 K_p^f``.
* ``s = (a + 1) / 2`` in ``[0, 1]`` (1: pure position control on that axis, 0: pure force).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from flax import struct


@dataclasses.dataclass(frozen=True)
class ActionSpace:
    """Which controller parameters the policy sets (Table I)."""

    name: str
    n_pd: int
    n_pi: int
    n_s: int

    @property
    def size(self) -> int:
        return 6 + self.n_pd + self.n_pi + self.n_s


ACTION_SPACES = {
    "P-9": ActionSpace("P-9", 1, 1, 1),
    "P-14": ActionSpace("P-14", 1, 1, 6),
    "P-19": ActionSpace("P-19", 6, 6, 1),
    "P-24": ActionSpace("P-24", 6, 6, 6),
}


def get_action_space(name: str) -> ActionSpace:
    """Look up an action space by name (``P-9``, ``P-14``, ``P-19``, ``P-24``)."""
    try:
        return ACTION_SPACES[name]
    except KeyError:
        raise ValueError(f"unknown action space {name!r}; choose one of {sorted(ACTION_SPACES)}") from None


@dataclasses.dataclass(frozen=True)
class GainRanges:
    """Ranges that actions in [-1, 1] are mapped onto (per axis: x, y, z, phi, theta, psi)."""

    pose_scale: tuple[float, ...] = (0.01, 0.01, 0.01, 0.1, 0.1, 0.1)
    """Twist added by ``a_p = +-1`` [m/s, rad/s]."""
    pd_base: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0, 10.0, 10.0)
    """PD proportional gain K_p^p at action 0 [1/s]."""
    pd_range: float = 4.0
    """K_p^p spans pd_base / pd_range .. pd_base * pd_range."""
    pi_base: tuple[float, ...] = (0.002, 0.002, 0.002, 0.02, 0.02, 0.02)
    """PI proportional gain K_p^f at action 0 [(m/s)/N, (rad/s)/(N m)]."""
    pi_range: float = 5.0
    """K_p^f spans pi_base / pi_range .. pi_base * pi_range."""


@struct.dataclass
class ControllerGains:
    """Controller parameters for one env, as the controller consumes them (all shape (6,))."""

    a_p: jnp.ndarray
    kp_pos: jnp.ndarray
    kp_force: jnp.ndarray
    s: jnp.ndarray

    @property
    def kd_pos(self) -> jnp.ndarray:
        """``K_d^p = 2 sqrt(K_p^p)`` (critical damping, paper Sec. V-B)."""
        return 2.0 * jnp.sqrt(self.kp_pos)

    @property
    def ki_force(self) -> jnp.ndarray:
        """``K_i^f = 0.01 K_p^f`` (paper Sec. V-B)."""
        return 0.01 * self.kp_force


def _expand(x, n):
    return jnp.broadcast_to(x, (6,)) if n == 1 else x


def split_action(space: ActionSpace, action: jnp.ndarray):
    """Split an action into ``(a_p, pd, pi, s)`` blocks, each broadcast to 6 axes."""
    if action.shape[-1] != space.size:
        raise ValueError(f"{space.name} takes actions of size {space.size}, got shape {action.shape}")
    i = 6
    a_p = action[:6]
    pd = action[i:i + space.n_pd]; i += space.n_pd
    pi = action[i:i + space.n_pi]; i += space.n_pi
    s = action[i:i + space.n_s]
    return a_p, _expand(pd, space.n_pd), _expand(pi, space.n_pi), _expand(s, space.n_s)


def action_to_gains(space: ActionSpace, ranges: GainRanges, action: jnp.ndarray) -> ControllerGains:
    """Map one action in ``[-1, 1]^n`` to controller gains (actions are clipped first)."""
    action = jnp.clip(action, -1.0, 1.0)
    a_p, pd, pi, s = split_action(space, action)
    return ControllerGains(
        a_p=a_p * jnp.asarray(ranges.pose_scale),
        kp_pos=jnp.asarray(ranges.pd_base) * ranges.pd_range ** pd,
        kp_force=jnp.asarray(ranges.pi_base) * ranges.pi_range ** pi,
        s=(s + 1.0) * 0.5,
    )


def nominal_action(space: ActionSpace, s=1.0, pd: float = 0.0, pi: float = 0.0) -> jnp.ndarray:
    """An action with no extra twist, the given gain exponents and selection ``s``: one value
    for every axis, or one per selection entry of the space (``space.n_s``: x, y, z, phi,
    theta, psi where it has six)."""
    s_arr = np.broadcast_to(np.asarray(s, np.float64), (space.n_s,)) if np.ndim(s) == 0 else np.asarray(s, np.float64)
    if s_arr.shape != (space.n_s,):
        raise ValueError(f"s takes one value or {space.n_s} (the selection entries of {space.name}), got {len(s_arr)}")
    if not np.all((0.0 <= s_arr) & (s_arr <= 1.0)):
        raise ValueError(f"s must be in [0, 1], got {s}")
    return jnp.concatenate([
        jnp.zeros(6), jnp.full(space.n_pd, pd), jnp.full(space.n_pi, pi), jnp.asarray(2.0 * s_arr - 1.0, jnp.float32)
    ])
