"""The README's two commands are the ones CI and users run."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```bash\n(.+?)\n```", text, flags=re.S)[:2]


def test_readme_starts_with_install_run_and_test_commands():
    """The first command installs and runs the main job, the second installs and runs the tests."""
    run, test = _commands()
    assert "pip install ." in run and "warpwear " in run
    assert 'pip install ".[test]"' in test and "pytest" in test


def test_ci_runs_the_readme_test_command():
    """.ci/run ends with the README's test command (after its own fresh virtual environment)."""
    _, test = _commands()
    readme_cmd = test.split("&& ", 2)[-1]
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == readme_cmd


def test_every_subpackage_is_installed():
    """pyproject's explicit package list names every folder of warpwear/ with an __init__.py (a missing
    one installs without it and fails on a clean machine only)."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "warpwear").rglob("__init__.py")}
    assert found <= listed, sorted(found - listed)
    assert "warpwear.kernels" in listed
