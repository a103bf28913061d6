import atexit
import inspect
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Byte-code is written, by this process and every process it starts. The README's test command installs
# with `pip install --no-compile`: compiling every file of every installed library took 51 of pip's 110 s
# here, and the suite imports a fraction of them. Where PYTHONDONTWRITEBYTECODE is set (this machine's image
# sets it), no process would then keep what it compiled: each of the hundreds of processes the
# suite starts would compile torch's, Hydra's and klperbench's modules again (an import of the command
# line's libraries: 8.7 s uncompiled, 4.1 s compiled). Here each module is compiled once, on first import.
if os.environ.pop("PYTHONDONTWRITEBYTECODE", None):
    sys.dont_write_bytecode = False


def built_in(kind: str) -> list[str]:
    """klperbench's own entries of a registry kind, by name, read from the registry (so a new strategy
    or agent is in every test that loops over them)."""
    from klperbench import registry

    return sorted(n for n, e in registry.discover()[kind].items() if e.distribution.startswith("klperbench "))


STRATEGIES, AGENTS = built_in("strategies"), built_in("agents")


# The rates runs measure (klperbench/run/rates.py) go to a file of this session's, not the user's cache:
# the tests' tiny runs would make every later estimate on this machine wrong, and their commands' work
# lines would depend on what ran here before.
# The folder goes when the process that made it ends (each xdist worker makes its own).
_RATES_DIR = tempfile.mkdtemp(prefix="klperbench-rates-")
atexit.register(shutil.rmtree, _RATES_DIR, ignore_errors=True)
os.environ["KLPERBENCH_RATES"] = str(Path(_RATES_DIR) / "rates.json")

# A cheap real task and budget for runs that only need the machinery to work end to end: a real
# MuJoCo task, networks of 64-64 (measured: a 1,500-step KLPER run 9.5 s -> 6.8 s, and nothing these
# runs check depends on the width; the tests of learning, of ensembles against solo runs and of the
# parity settings use the defaults).
TINY = [
    "env=inverted_pendulum",
    "agent.hidden=[64,64]",
    "train.total_steps=600",
    "train.start_steps=200",
    "train.eval_every=300",
    "train.eval_episodes=2",
    "agent.batch_size=32",
    "buffer.capacity=5000",
    "log.flush_every=100",
    "log.histogram_every=50",
    "log.progress=none",
]


def fp64_base(total_steps: int, seed: int, *extra: str) -> list[str]:
    """A short float64 InvertedPendulum run (300 random steps, evaluations every 300): the config of the
    tests that compare an ensemble member with its solo run, to which only rounding could make a difference."""
    return [
        "env=inverted_pendulum",
        f"train.total_steps={total_steps}",
        "train.start_steps=300",
        "train.eval_every=300",
        "train.eval_episodes=2",
        "agent.batch_size=64",
        "log.progress=none",
        "precision=fp64",
        f"seed={seed}",
        *extra,
    ]


def page_plugin_files(page: Path, package: str) -> dict[str, str]:
    """A docs page's plugin: each fenced toml or python block whose first line is `# <package>/<path>`,
    as {path: the block verbatim}; nothing else is added, so a page that leaves out something a
    stranger needs fails where it is installed."""
    block = re.compile(rf"```(?:toml|python)\n# {re.escape(package)}/(\S+)\n(.*?)```", re.S)
    return {path: f"# {package}/{path}\n{body}" for path, body in block.findall(page.read_text())}


def install_page_plugin(tmp_path_factory, files: dict[str, str], package: str) -> dict[str, str]:
    """Write a page's plugin files, pip-install them into a folder of their own; the env that imports it."""
    src = tmp_path_factory.mktemp(package)
    for path, body in files.items():
        (src / path).parent.mkdir(parents=True, exist_ok=True)
        (src / path).write_text(body)
    site = tmp_path_factory.mktemp("site")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(site), str(src)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    return {"PYTHONPATH": str(site)}


def klperbench_cli(args, cwd, env=None, timeout=600):
    """Run the console script as a user would type it, in a process of its own; returns the
    CompletedProcess (console_script says how)."""
    return console_script("klperbench", args, cwd, env, timeout)


def console_script(name, args, cwd=None, env=None, timeout=600):
    """`name ARGS` (klperbench, klperbench-report, klperbench-tasks) in a process of its own, forked
    from a server that did the script's import once, in a new interpreter started with the command's
    environment (tests/cli_zygote.py); returns the CompletedProcess."""
    exe = Path(sys.executable).with_name(name)
    full_env = {**os.environ, **(env or {})}
    full_env.pop("HYDRA_FULL_ERROR", None)
    return _ZYGOTES.server_for(name, full_env).run([str(exe), *args], cwd or os.getcwd(), full_env, timeout)


# What is read from the environment as a command runs, not as its interpreter starts and imports the
# command line: klperbench's own variables (tests/cli/test_zygote.py: none is read at import), MuJoCo's
# renderer (mujoco is imported when a task is made), matplotlib's config folder (imported when a report
# draws), pytest's and Hydra's. A command whose environment
# differs from every server's in anything else (PYTHONPATH for a plugin, a thread count, a CPU cap, a
# variable a library set in this process as it was imported) gets a server started with its own.
ZYGOTE_VARIABLES = {"MUJOCO_GL", "MPLCONFIGDIR", "PYTEST_CURRENT_TEST", "HYDRA_FULL_ERROR"}


def startup_variables(env: dict) -> frozenset:
    return frozenset((k, v) for k, v in env.items() if k not in ZYGOTE_VARIABLES and not k.startswith("KLPERBENCH_"))


class _CommandServers:
    """This process's servers, one per console script and start-up environment, the three used last kept."""

    def __init__(self, keep: int = 3):
        self.servers: dict[tuple, _CommandServer] = {}
        self.keep = keep

    def server_for(self, script: str, env: dict) -> "_CommandServer":
        key = (script, startup_variables(env))
        server = self.servers.pop(key, None) or _CommandServer(script, env)
        self.servers[key] = server  # the newest last
        while len(self.servers) > self.keep:
            self.servers.pop(next(iter(self.servers))).stop()
        return server


class _CommandServer:
    """A tests/cli_zygote.py of one console script, started with one environment at its first command."""

    def __init__(self, script: str, env: dict):
        from importlib.metadata import entry_points

        (found,) = entry_points(group="console_scripts", name=script)
        self.entry_point, self.server, self.env, self.pending = found.value, None, dict(env), b""

    def stop(self) -> None:
        if self.server is not None:
            self.server.stdin.close()
            self.server.wait()
            os.close(self.read)
            self.server = None

    def _start(self) -> None:
        read, self.replies = os.pipe()
        script = str(ROOT / "tests" / "cli_zygote.py")
        self.server = subprocess.Popen(
            [sys.executable, script, str(self.replies), self.entry_point],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            env=self.env,
            pass_fds=(self.replies,),
        )
        os.close(self.replies)
        self.read, self.pending = read, b""

    def _reply(self, deadline: float | None) -> int | None:
        import select
        import time

        while b"\n" not in self.pending:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not select.select([self.read], [], [], wait)[0]:
                return None
            chunk = os.read(self.read, 4096)
            if not chunk:
                raise RuntimeError(f"tests/cli_zygote.py ended (status {self.server.wait()})")
            self.pending += chunk
        line, self.pending = self.pending.split(b"\n", 1)
        return int(line)

    def run(self, command: list[str], cwd, env: dict, timeout: float) -> subprocess.CompletedProcess:
        import json
        import signal
        import time

        if self.server is None or self.server.poll() is not None:
            self._start()
        with tempfile.TemporaryDirectory(prefix="klperbench-cli-") as folder:
            out, err = Path(folder) / "stdout", Path(folder) / "stderr"
            out.touch(), err.touch()
            request = {"cwd": str(cwd), "env": env, "executable": command[0], "args": command[1:], "stdout": str(out), "stderr": str(err)}
            self.server.stdin.write((json.dumps(request) + "\n").encode())
            self.server.stdin.flush()
            pid = self._reply(None)
            status = self._reply(time.monotonic() + timeout)
            if status is None:
                os.kill(pid, signal.SIGKILL)
                self._reply(None)
                raise subprocess.TimeoutExpired(command, timeout, output=out.read_text(), stderr=err.read_text())
            return subprocess.CompletedProcess(command, os.waitstatus_to_exitcode(status), out.read_text(), err.read_text())


_ZYGOTES = _CommandServers()


def fake_cpu(monkeypatch, flags: str, cap: str | None, vendor: str = "GenuineIntel") -> None:
    """Make klperbench see a CPU of this vendor with these /proc/cpuinfo flags and this ONEDNN_MAX_CPU_ISA
    cap (None: unset)."""
    from klperbench import hardware

    monkeypatch.setattr(hardware, "cpu_flags", lambda: f"vendor_id\t: {vendor}\nflags\t\t: fpu sse2 {flags}\n")
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    if cap is None:
        monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    else:
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", cap)


@pytest.fixture
def compose():
    from klperbench.cli.compose import compose as _compose

    return _compose


# -- the test tiers ------------------------------------------------------------------------------
# `python -m pytest -q` runs everything (the README's and CI's command); `-m "not slow"` is the fast
# tier for a developer's loop. A test is slow when it starts a process or trains: its body, one of the
# module's helpers it calls, or one of its fixtures runs a subprocess (the command line as a user types
# it, a cluster, the viewer, a pip install) or a Trainer. The rule reads the source, so a new test is
# in the right tier without a mark; `@pytest.mark.slow` still marks a test by hand.
SLOW_CALLS = re.compile(
    r"\b(klperbench_cli|console_script|run_in_session|subprocess\.(run|Popen|check_call|check_output)|Popen|Trainer|run_group|run_all|"
    r"train\.run|_start|pip|install_page_plugin)\s*\("
)


def _source(obj) -> str:
    try:
        return inspect.getsource(obj)
    except (OSError, TypeError):
        return ""


def _starts_work(item) -> bool:
    module = item.module
    helpers = {
        name
        for name, fn in vars(module).items()
        if inspect.isfunction(fn) and fn.__module__ == module.__name__ and not name.startswith("test_") and SLOW_CALLS.search(_source(fn))
    }
    calls_helper = re.compile(r"\b(" + "|".join(map(re.escape, sorted(helpers))) + r")\s*\(") if helpers else None
    sources = [_source(item.function)]
    for defs in item._fixtureinfo.name2fixturedefs.values():
        sources += [_source(d.func) for d in defs]
    return any(SLOW_CALLS.search(s) or (calls_helper and calls_helper.search(s)) for s in sources)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if isinstance(item, pytest.Function) and "slow" not in item.keywords and _starts_work(item):
            item.add_marker(pytest.mark.slow)
    items.sort(key=start_order)


def start_order(item) -> int:
    """The order the workers get the tests in (stable within each rank): the `minutes` tests, then the
    other slow ones, then the fast tier. pytest-xdist hands tests out in this order, so a test that
    takes a minute, handed out last, keeps its worker busy while the other has nothing left (measured:
    the last 130 s of a 1,021 s run, both learning tests handed out last); the fast tier's tests, under
    a second each, fill the end instead."""
    return 0 if "minutes" in item.keywords else 1 if "slow" in item.keywords else 2


# Helpers several test modules share (each once, here, so that a module never imports another).
def recorded_series(run_dir) -> dict:
    from klperbench.recording.read import read_recording

    return {
        name: (list(steps), list(values))
        for name, (steps, values) in read_recording(run_dir / "recording.rrd").scalars.items()
        if not name.startswith("perf/")
    }


def run_in_session(args, cwd, fault=None):
    """The console script in a session of its own: its process group gets the Ctrl-C, pytest does not."""
    env = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", "KLPERBENCH_FAULT")}
    if fault:
        env["KLPERBENCH_FAULT"] = fault
    exe = Path(sys.executable).with_name("klperbench")
    return subprocess.run([str(exe), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600, start_new_session=True)


def assert_same_run(ref: Path, other: Path) -> None:
    """Two runs recorded the same: eval.csv byte for byte, every series and histogram (perf/ times aside)."""
    import numpy as np

    from klperbench.recording.read import read_recording

    assert (other / "eval.csv").read_text() == (ref / "eval.csv").read_text()
    a, b = read_recording(ref / "recording.rrd"), read_recording(other / "recording.rrd")
    assert sorted(a.scalars) == sorted(b.scalars)
    for name, (steps, values) in a.scalars.items():
        other_steps, other_values = b.scalars[name]
        np.testing.assert_array_equal(other_steps, steps, err_msg=f"{name}: duplicated or missing points")
        if not name.startswith("perf/"):
            np.testing.assert_array_equal(other_values, values, err_msg=name)
    assert sorted(a.bar_charts) == sorted(b.bar_charts)
    for name, charts in a.bar_charts.items():
        assert [c[0] for c in b.bar_charts[name]] == [c[0] for c in charts]
        for (_, va, xa), (_, vb, xb) in zip(charts, b.bar_charts[name]):
            np.testing.assert_array_equal(vb, va)
            np.testing.assert_array_equal(xb, xa)
