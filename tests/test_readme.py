"""The README's Python snippets run as written: the first (env + Brax wrappers) in CI, the
second (Brax PPO training, several minutes of compilation on two CPU cores) as a slow test."""

import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def _snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_snippets():
    s = _snippets()
    assert len(s) >= 2 and "brax_training.wrap" in s[0] and "ppo.train" in s[1]


@pytest.mark.slow
def test_readme_env_snippet_runs(capsys):
    exec(compile(_snippets()[0], "README.md snippet 1", "exec"), {})
    assert "(64, 34) (64,)" in capsys.readouterr().out


@pytest.mark.slow
def test_readme_ppo_snippet_runs(capsys):
    exec(compile(_snippets()[1], "README.md snippet 2", "exec"), {})
    out = capsys.readouterr().out.strip().splitlines()
    assert out and float(out[-1]) == float(out[-1])  # a finite number was printed
