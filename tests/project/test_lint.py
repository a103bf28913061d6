"""The code is clean under the project's ruff configuration (pyproject.toml, [tool.ruff]): the lint
rules and the formatter, over every Python tree of the repository."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TREES = ["klperbench", "tests", "benchmarks", "examples", "hydra_plugins"]


def ruff(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    exe = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(exe).exists():
        pytest.fail("ruff is not installed: pip install -e '.[test]' (it is in the test extra)")
    return subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)


def test_the_code_passes_the_lint_rules():
    r = ruff("check", "--no-cache", *TREES)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_code_is_formatted():
    r = ruff("format", "--check", "--no-cache", *TREES)
    assert r.returncode == 0, "run `ruff format " + " ".join(TREES) + "`:\n" + r.stdout + r.stderr


def test_the_configuration_rejects_what_it_should(tmp_path):
    """The checks above can fail: under the project's configuration an unused import, a line over 140
    columns and an unformatted call are each reported."""
    bad = tmp_path / "bad.py"
    bad.write_text("import os\nx = f'{1}' + '" + "y" * 140 + "'\nprint( x )\n")
    config = str(ROOT / "pyproject.toml")
    check = ruff("check", "--no-cache", "--config", config, "--output-format", "concise", str(bad), cwd=tmp_path)
    assert check.returncode == 1 and "F401" in check.stdout and "E501" in check.stdout, check.stdout
    fmt = ruff("format", "--check", "--no-cache", "--config", config, str(bad), cwd=tmp_path)
    assert fmt.returncode == 1, fmt.stdout
