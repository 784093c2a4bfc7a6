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

_REGISTRY: dict[str, tuple[Callable[..., Any], Callable[[], Any], dict[str, Any]]] = {}

UNCERTAINTIES = ("nominal", "robust")
"""The named task distributions every env registers (:func:`uncertainty`)."""


def register(name: str, make: Callable[..., Any], default_config: Callable[[], Any],
             robust: Any = None) -> None:
    """Register an env constructor ``make(config=None, config_overrides=None)``, its default
    config and its ``robust`` uncertainty (:class:`hybrid_assembly.envs.uncertainty.Uncertainty`;
    the nominal cell when none)."""
    from hybrid_assembly.envs import uncertainty as unc

    if name in _REGISTRY:
        raise ValueError(f"env {name!r} is already registered")
    _REGISTRY[name] = (make, default_config, {"nominal": unc.NOMINAL, "robust": robust or unc.NOMINAL})


def names() -> list[str]:
    """Names of the registered envs."""
    return sorted(_REGISTRY)


def _get(name: str):
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown env {name!r}; registered: {names()}") from None


def default_config(name: str, uncertainty: str = "nominal") -> Any:
    """The default config of env ``name`` on its ``uncertainty`` distribution (``nominal``: the
    cell known exactly; ``robust``: the task's real-cell uncertainty, training's default)."""
    import dataclasses

    return dataclasses.replace(_get(name)[1](), uncertainty=get_uncertainty(name, uncertainty))


def get_uncertainty(name: str, variant: str = "robust") -> Any:
    """Env ``name``'s named uncertainty (one of :data:`UNCERTAINTIES`)."""
    table = _get(name)[2]
    if variant not in table:
        raise ValueError(f"unknown uncertainty {variant!r}; choose one of {list(table)}")
    return table[variant]


def load(name: str, config: Any = None, config_overrides: dict[str, Any] | None = None) -> Any:
    """Build env ``name`` from ``config`` (default: its ``default_config()``, the nominal cell)
    and overrides."""
    make = _get(name)[0]
    return make(config=config, config_overrides=config_overrides)


def _register_builtin() -> None:
    from hybrid_assembly.envs import l_insertion
    from hybrid_assembly.envs.condenser import task as condenser
    from hybrid_assembly.envs.hdmi import task as hdmi

    register("l_insertion", l_insertion.LInsertion, l_insertion.default_config, l_insertion.ROBUST)
    register("condenser", condenser.make, condenser.default_config, condenser.ROBUST)
    register("hdmi", hdmi.make, hdmi.default_config, hdmi.ROBUST)


_register_builtin()
