"""The tests' command servers (tests/cli_zygote.py, behind conftest.console_script and klperbench_cli) give
what the console script in a new interpreter gives: exit status, output, files."""

import os
import subprocess
import sys
from pathlib import Path

import conftest
from conftest import TINY, assert_same_run, console_script, klperbench_cli

COMMANDS = [
    ["buffer=nope"],  # refused by the registry: exit 2, one line naming the valid choices
    ["env=gymnasium", "env.id=CartPole-v1"],  # refused by the task family
    ["--help"],
    ["--version"],
    ["-m", "buffer=per", "--cfg", "job"],  # refused by the flag checks
    ["buffer=per", "--cfg", "job"],  # the resolved config, printed
]


def _fresh(args, cwd, script="klperbench"):
    exe = Path(sys.executable).with_name(script)
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run([str(exe), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_a_served_command_ends_as_the_console_script_does(tmp_path):
    for args in COMMANDS:
        served, fresh = klperbench_cli(args, tmp_path), _fresh(args, tmp_path)
        assert (served.returncode, served.stdout, served.stderr) == (fresh.returncode, fresh.stdout, fresh.stderr), args
    server = conftest._ZYGOTES.server_for("klperbench", {**os.environ})
    assert server.server is not None and server.server.poll() is None  # they were served, by this one
    for script, args in (("klperbench-report", [str(tmp_path / "nowhere")]), ("klperbench-report", ["--help"]), ("klperbench-tasks", [])):
        served, fresh = console_script(script, args, tmp_path), _fresh(args, tmp_path, script)
        assert (served.returncode, served.stdout, served.stderr) == (fresh.returncode, fresh.stdout, fresh.stderr), (script, args)
    assert served.stdout.count("\n") > 20  # klperbench-tasks: every task, a line each
    runs = {}
    for name, run in (("served", klperbench_cli), ("fresh", _fresh)):
        runs[name] = tmp_path / name
        p = run([*TINY, f"hydra.run.dir={runs[name]}"], tmp_path)
        assert p.returncode == 0, p.stderr[-3000:]
        assert p.stdout.splitlines()[-1].startswith(f"klperbench: finished {runs[name]} (final return")
    assert_same_run(runs["fresh"], runs["served"])


def test_a_command_with_another_startup_environment_gets_a_server_started_with_it(tmp_path, monkeypatch):
    """What the server may leave to the child is read after the console scripts' import: klperbench's
    variables, MUJOCO_GL and MPLCONFIGDIR (no klperbench module reads one at import, and neither mujoco
    nor matplotlib is imported)."""
    probe = (  # every lookup of a variable by name while the command line is imported (a scan of all, tqdm's, aside)
        "import os, sys; from unittest import mock\n"
        "seen, real = [], os.environ.__class__.__getitem__\n"
        "def lookup(self, k):\n"
        "    if sys._getframe(1).f_code.co_name != '__iter__':\n"
        "        seen.append(k)\n"
        "    return real(self, k)\n"
        "with mock.patch.object(os.environ.__class__, '__getitem__', lookup):\n"
        "    import klperbench.cli.main, klperbench.cli.tasks, klperbench.report.command\n"
        "print(sorted(set(k for k in seen if k.startswith('KLPERBENCH_') or k in ('MUJOCO_GL', 'MPLCONFIGDIR'))),"
        " [m for m in ('mujoco', 'matplotlib') if m in sys.modules])\n"
    )
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and p.stdout.strip() == "[] []", p.stdout + p.stderr[-2000:]
    own = {**os.environ}
    servers = conftest._ZYGOTES
    runtime = {"KLPERBENCH_FAULT": "step@10", "MUJOCO_GL": "egl", "MPLCONFIGDIR": str(tmp_path)}
    assert conftest.startup_variables({**own, **runtime}) == conftest.startup_variables(own)
    assert conftest.startup_variables({**own, "OMP_NUM_THREADS": "1"}) != conftest.startup_variables(own)
    assert klperbench_cli(["--version"], tmp_path).returncode == 0
    default = servers.server_for("klperbench", own)
    default_process = default.server
    assert servers.server_for("klperbench", {**own, "KLPERBENCH_FAULT": "step@10"}) is default and default_process.poll() is None
    plugin = {**own, "PYTHONPATH": str(tmp_path)}
    p = klperbench_cli(["--version"], tmp_path, env={"PYTHONPATH": str(tmp_path)})
    assert p.returncode == 0 and p.stdout.startswith("klperbench ")
    other = servers.server_for("klperbench", plugin)
    assert other is not default and other.server.poll() is None  # started with the plugin's PYTHONPATH
    environ = Path(f"/proc/{other.server.pid}/environ").read_bytes().split(b"\0")
    assert f"PYTHONPATH={tmp_path}".encode() in environ
    monkeypatch.setenv("ZYGOTE_PROBE", str(os.getpid()))  # as a library that sets a variable as it is imported
    third = servers.server_for("klperbench", {**os.environ})
    monkeypatch.setenv("ZYGOTE_PROBE", "another")
    fourth = servers.server_for("klperbench", {**os.environ})
    assert len({id(default), id(other), id(third), id(fourth)}) == 4 and other.server is not None  # the three used last kept
    assert default.server is None and default_process.poll() == 0  # the oldest stopped
