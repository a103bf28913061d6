"""The package's layering (pyproject.toml, [tool.importlinter]) holds, and the check can fail."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

LINT = Path(sys.executable).with_name("lint-imports")


def lint(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(LINT), "--no-cache"], cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_layers_contract_is_kept():
    r = lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:]
    assert "Contracts: 1 kept, 0 broken." in r.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    """A copy of the package where the schema imports the command line, inside a function (the kind of
    import that hid the old cycles): the check names it."""
    shutil.copytree(ROOT / "klperbench", tmp_path / "klperbench", ignore=shutil.ignore_patterns("__pycache__", "conf"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    config = tmp_path / "klperbench" / "config.py"
    config.write_text(config.read_text() + "\n\ndef _upward():\n    from klperbench import cli  # noqa: F401\n")
    r = lint(tmp_path)
    assert r.returncode == 1
    assert "1 broken" in r.stdout and "klperbench.config -> klperbench.cli" in r.stdout, r.stdout[-3000:]
