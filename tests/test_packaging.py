"""Packaging: everything installs under the hybrid_assembly namespace (no generic top-level
``envs`` or ``experiments`` package in the user's environment)."""

import pathlib

import pytest

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_only_the_project_namespace_is_installed():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert all(p == "hybrid_assembly" or p.startswith("hybrid_assembly.") for p in cfg["packages"]), cfg["packages"]
    assert cfg["package-dir"]["hybrid_assembly.envs"] == "envs"
    assert cfg["package-dir"]["hybrid_assembly.experiments"] == "experiments"


def test_envs_and_experiments_import_under_the_namespace():
    from hybrid_assembly.envs import insertion as env_lib
    from hybrid_assembly.experiments import baselines

    from hybrid_assembly import envs

    assert envs.names() == ["condenser", "hdmi", "l_insertion"]
    assert env_lib.__name__ == "hybrid_assembly.envs.insertion"
    assert pathlib.Path(baselines.__file__).resolve().parent == ROOT / "experiments"
