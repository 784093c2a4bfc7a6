"""What every command module of the CLI shares: the flag types (the registered tasks,
frameworks and skill methods), the ``--set`` pairs and the error a command ends with."""

from __future__ import annotations

from typing import Annotated, Literal

import tyro

from hybrid_assembly import envs  # the registered tasks' names
from hybrid_assembly.imitation.guidance import FRAMEWORKS  # the frameworks table's names
from hybrid_assembly.imitation.relabel import METHODS

Assignments = Annotated[tuple[tuple[str, ...], ...], tyro.conf.UseAppendAction]
"""``--set`` takes FIELD=VALUE pairs and may be repeated: ``--set a=1 b=2 --set c=3``."""
Framework = Literal[FRAMEWORKS]  # type: ignore[valid-type]
Task = Literal[tuple(envs.names())]  # type: ignore[valid-type]
SkillMethod = Literal[METHODS]  # type: ignore[valid-type]
ActionSpace = Literal["P-9", "P-14", "P-19", "P-24"]
Preset = Literal["tiny", "cpu", "paper", "gpu"]


class CommandFailed(Exception):
    """A command that ran and failed (not bad input): the line it leaves on stderr and its exit
    status (``deploy run``: an episode failing on the robot, 1; Ctrl-C, 130)."""

    def __init__(self, line: str, status: int):
        super().__init__(line)
        self.status = status


def assignments(groups) -> dict:
    """The ``--set`` groups as ``{field: JSON value}`` (every pair given, in order)."""
    from hybrid_assembly import configs

    return configs.parse_assignments([item for group in groups for item in group])


def env_overrides(action_space, clearance, friction, extra) -> dict:
    """An env's config overrides from its flags: the action space, ``--clearance``,
    ``--friction`` (when given) and the ``--set`` pairs ``extra``."""
    out = {"action_space": action_space}
    if clearance is not None:
        out["scene.clearance"] = clearance
    if friction is not None:
        out["scene.friction"] = friction
    out.update(assignments(extra))
    return out
