"""The one place that knows where packaged assets live.

Every asset lookup in the code base goes through :data:`ASSETS_DIR`. In the source tree the
assets live in the top-level ``assets/`` folder; ``pyproject.toml`` maps that folder to the
``hybrid_assembly.assets`` package so that an installed copy finds the same files.
"""

from __future__ import annotations

import importlib.util
import pathlib

_REPO_ASSETS = pathlib.Path(__file__).resolve().parent.parent / "assets"


def _find_assets() -> pathlib.Path:
    spec = importlib.util.find_spec("hybrid_assembly.assets")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            p = pathlib.Path(loc)
            if p.is_dir():
                return p
    return _REPO_ASSETS


ASSETS_DIR: pathlib.Path = _find_assets()
"""Folder holding the MJCF models and demonstration data."""
