"""The package installs as users get it: console script, configs inside the wheel, citation file."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import ROOT


def test_citation_is_valid_cff_and_cites_the_paper():
    exe = Path(sys.executable).with_name("cffconvert")
    r = subprocess.run([str(exe), "--validate", "-i", str(ROOT / "CITATION.cff")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    text = (ROOT / "CITATION.cff").read_text()
    for needle in ("cff-version: 1.2.0", "2111.01865", "Cicek", "Duran", "Saglam", "Mutlu", "Kozat", "ICTAI"):
        assert needle in text


@pytest.mark.slow
def test_wheel_ships_the_configs_and_runs_from_another_directory(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("klperbench-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("klperbench/conf/__init__.py", "klperbench/conf/config.yaml", "klperbench/conf/env/walker2d.yaml"):
        assert f in names, f
    # installed plainly (not editable) into a separate target, it composes its configs from the wheel
    target = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    code = (
        "import klperbench, klperbench.conf, sys; "
        "assert klperbench.__file__.startswith(sys.argv[1]), klperbench.__file__; "
        "from klperbench.cli.compose import compose; c = compose(['env=walker2d', 'agent=ddpg']); "
        "print(c.env.id, c.buffer.n_candidates, c.buffer.sigma)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, str(target)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["Walker2d-v5", "4", "0.1"]
