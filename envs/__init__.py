"""Task environments on MuJoCo MJX and their registry.

Every task runs the one insertion env (:mod:`hybrid_assembly.envs.insertion`) on its own cell.
A task is a folder ``envs/<task>/`` whose ``task.py`` holds its :class:`Task`: its scene config
class (:class:`hybrid_assembly.envs.cell.Scene`, tagged in JSON by the task's name), its
default env config and its ``robust`` uncertainty. Adding a task is that folder and one entry
in :data:`TASKS`.

>>> import envs
>>> envs.names()
['condenser', 'hdmi', 'l_insertion']
>>> env = envs.load("l_insertion", config_overrides={"action_space": "P-9"})
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import Any

import hybrid_assembly  # noqa: F401  (sets XLA flags before JAX starts)

UNCERTAINTIES = ("nominal", "robust")
"""The named task distributions every env registers (:func:`get_uncertainty`)."""

TASKS = ("l_insertion", "condenser", "hdmi")
"""The built-in tasks: each is the folder ``envs/<name>/``, whose ``task.py`` defines ``TASK``.
Registered in this order, which is also the order in which a scene dict written without its
task tag (JSON of older versions) is matched against the tasks' scene classes."""


@dataclasses.dataclass(frozen=True)
class Task:
    """One task: what :func:`register` records."""

    name: str
    """The registered name (``envs.load(name)``); also the tag of its scene in JSON, so it must
    equal ``scene.task``."""
    scene: type
    """The scene config class (a frozen dataclass implementing :class:`hybrid_assembly.envs.cell.Scene`)."""
    default_config: Callable[[], Any]
    """The task's env config (:class:`hybrid_assembly.envs.insertion.InsertionConfig`) on the nominal cell."""
    robust: Any = None
    """The task's real-cell uncertainty (:class:`hybrid_assembly.envs.uncertainty.Uncertainty`;
    the nominal cell when ``None``)."""
    make: Callable[..., Any] | None = None
    """``make(config=None, config_overrides=None)`` building the env; default the insertion env
    on ``config or default_config()``."""

    def build(self, config: Any = None, config_overrides: dict[str, Any] | None = None) -> Any:
        """The task's env on ``config`` (default :attr:`default_config`) with ``config_overrides``."""
        if self.make is not None:
            return self.make(config=config, config_overrides=config_overrides)
        from hybrid_assembly.envs import insertion

        return insertion.InsertionEnv(config or self.default_config(), config_overrides)


_REGISTRY: dict[str, tuple[Task, dict[str, Any]]] = {}


def register(task: Task) -> None:
    """Register ``task`` (its env, default config, scene class and named uncertainties)."""
    from hybrid_assembly.envs import uncertainty as unc

    if task.name in _REGISTRY:
        raise ValueError(f"env {task.name!r} is already registered")
    if getattr(task.scene, "task", None) != task.name:
        raise ValueError(f"task {task.name!r}: its scene class {task.scene.__name__} is tagged "
                         f"{getattr(task.scene, 'task', None)!r} (its class attribute task must be the task's name)")
    _REGISTRY[task.name] = (task, {"nominal": unc.NOMINAL, "robust": task.robust or unc.NOMINAL})


def names() -> list[str]:
    """Names of the registered envs."""
    return sorted(_REGISTRY)


def scene_classes() -> dict[str, type]:
    """Task tag -> scene config class of every registered task, in registration order (how a
    scene is read back from JSON: :class:`hybrid_assembly.configs.Tagged`)."""
    return {name: task.scene for name, (task, _) in _REGISTRY.items()}


def _get(name: str) -> tuple[Task, dict[str, Any]]:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown env {name!r}; registered: {names()}") from None


def default_config(name: str, uncertainty: str = "nominal") -> Any:
    """The default config of env ``name`` on its ``uncertainty`` distribution (``nominal``: the
    cell known exactly; ``robust``: the task's real-cell uncertainty, training's default)."""
    return dataclasses.replace(_get(name)[0].default_config(), uncertainty=get_uncertainty(name, uncertainty))


def get_uncertainty(name: str, variant: str = "robust") -> Any:
    """Env ``name``'s named uncertainty (one of :data:`UNCERTAINTIES`)."""
    table = _get(name)[1]
    if variant not in table:
        raise ValueError(f"unknown uncertainty {variant!r}; choose one of {list(table)}")
    return table[variant]


def load(name: str, config: Any = None, config_overrides: dict[str, Any] | None = None) -> Any:
    """Build env ``name`` from ``config`` (default: its ``default_config()``, the nominal cell)
    and overrides. A config names its own task (``config.task``, its scene's): pass that name
    with it (``envs.load(cfg.task, config=cfg)``); another task's config is refused."""
    task = _get(name)[0]
    if config is not None and getattr(config, "task", name) != name:
        raise ValueError(f"env {name!r} was given a config of task {config.task!r}")
    return task.build(config=config, config_overrides=config_overrides)


def _register_builtin() -> None:
    for name in TASKS:
        register(importlib.import_module(f"hybrid_assembly.envs.{name}.task").TASK)


_register_builtin()
