"""Task environments on MuJoCo MJX and their registry.

>>> import envs
>>> envs.names()
['condenser', 'hdmi', 'l_insertion']
>>> env = envs.load("l_insertion", config_overrides={"action_space": "P-9"})
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import hybrid_assembly  # noqa: F401  (sets XLA flags before JAX starts)

_REGISTRY: dict[str, tuple[Callable[..., Any], Callable[[], Any]]] = {}


def register(name: str, make: Callable[..., Any], default_config: Callable[[], Any]) -> None:
    """Register an env constructor ``make(config=None, config_overrides=None)``."""
    if name in _REGISTRY:
        raise ValueError(f"env {name!r} is already registered")
    _REGISTRY[name] = (make, default_config)


def names() -> list[str]:
    """Names of the registered envs."""
    return sorted(_REGISTRY)


def _get(name: str):
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown env {name!r}; registered: {names()}") from None


def default_config(name: str) -> Any:
    """The default config of env ``name``."""
    return _get(name)[1]()


def load(name: str, config: Any = None, config_overrides: dict[str, Any] | None = None) -> Any:
    """Build env ``name`` from ``config`` (default: its ``default_config()``) and overrides."""
    make, _ = _get(name)
    return make(config=config, config_overrides=config_overrides)


def _register_builtin() -> None:
    from hybrid_assembly.envs import l_insertion
    from hybrid_assembly.envs.condenser import task as condenser
    from hybrid_assembly.envs.hdmi import task as hdmi

    register("l_insertion", l_insertion.LInsertion, l_insertion.default_config)
    register("condenser", condenser.make, condenser.default_config)
    register("hdmi", hdmi.make, hdmi.default_config)


_register_builtin()
