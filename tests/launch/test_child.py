"""A job's child process forked from the launcher's (klperbench/launch/child.py) ends, signals and
writes as a new interpreter does, and is started only where forking is safe."""

import json
import subprocess
import sys
import textwrap

from conftest import TINY, assert_same_run, klperbench_cli

# Each case runs in a forked child of a process that set up what a launcher's process has (signal
# handlers, a log handler, an exit handler, unflushed output) and, for comparison, as `python -c` in a
# new interpreter: the two exit statuses must agree.
CASES = {
    "returns 0": "return 0",
    "returns 3": "return 3",
    "returns None": "return None",
    "sys.exit(75)": "sys.exit(75)",
    "sys.exit(text)": "sys.exit('bad config')",
    "raises": "raise ValueError('boom')",
    "Ctrl-C uncaught": "raise KeyboardInterrupt",
    "killed": "os.kill(os.getpid(), signal.SIGKILL)",
}

SCRIPT = """
import atexit, json, logging, os, signal, subprocess, sys, threading, time
from pathlib import Path
from klperbench.errors import KlperbenchError
from klperbench.launch import child

out, cases = Path(sys.argv[1]), json.loads(sys.argv[2])
said = {"before": child.why_not_fork()}
child.forks_from_here()
said["after"] = child.why_not_fork()
os.environ[child.START] = "exec"
said["exec"] = child.why_not_fork()
os.environ[child.START] = "spawn"
try:
    child.why_not_fork()
except KlperbenchError as e:
    said["bad"] = str(e)
del os.environ[child.START]
stop = threading.Event()
t = threading.Thread(target=stop.wait)
t.start()
said["thread"] = child.why_not_fork()
stop.set(); t.join()
for _ in range(200):  # join returns as the thread's Python part ends; its OS thread goes a moment later
    said["thread gone"] = child.why_not_fork()
    if said["thread gone"] is None:
        break
    time.sleep(0.01)

# what a launcher's process has, which a forked child must not inherit
signal.signal(signal.SIGTERM, lambda *a: None)
signal.signal(signal.SIGINT, signal.SIG_IGN)
launcher_log = logging.FileHandler(out / "launcher.log")
logging.getLogger().addHandler(launcher_log)
atexit.register(lambda: (out / "launcher-atexit").write_text("ran"))
print("printed once", end="")  # unflushed at the fork

def state():
    (out / "state.json").write_text(json.dumps({
        "SIGTERM default": signal.getsignal(signal.SIGTERM) is signal.SIG_DFL,
        "SIGINT raises KeyboardInterrupt": signal.getsignal(signal.SIGINT) is signal.default_int_handler,
        "root handlers": len(logging.getLogger().handlers),
    }))
    logging.getLogger("klperbench").warning("a line of the child")
    atexit.register(lambda: (out / "child-atexit").write_text("ran"))
    return 0

codes = {}
for name, body in cases.items():
    ns = {}
    exec("def target():\\n    import os, signal, sys\\n    " + body, ns)
    codes[name] = child.fork(ns["target"], ["case"]).wait()
codes["state"] = child.fork(state, ["state"]).wait()
sleeper = child.fork(lambda: time.sleep(30), ["sleeper"])
try:
    sleeper.wait(timeout=0.2)
except subprocess.TimeoutExpired:
    said["timeout"] = True
sleeper.send_signal(signal.SIGTERM)
codes["SIGTERM sent"] = sleeper.wait(timeout=10)
sys.stdout.flush()
(out / "result.json").write_text(json.dumps({"said": said, "codes": codes}))
"""


def test_a_forked_child_ends_as_a_new_interpreter_would(tmp_path):
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path), json.dumps(CASES)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    result = json.loads((tmp_path / "result.json").read_text())
    codes, said = result["codes"], result["said"]
    for name, body in CASES.items():
        program = "import os, signal, sys\n" + textwrap.dedent(body).replace("return ", "sys.exit(")
        program += ")" if body.startswith("return") else ""
        fresh = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True)
        assert codes[name] == fresh.returncode, (name, codes[name], fresh.returncode)
    assert [codes[n] for n in ("returns 3", "sys.exit(text)", "raises", "Ctrl-C uncaught", "killed")] == [3, 1, 1, -2, -9]
    assert "bad config" in p.stderr and "ValueError: boom" in p.stderr and "KeyboardInterrupt" in p.stderr
    assert p.stdout == "printed once"  # the launcher's unflushed output is not written again by each child
    state = json.loads((tmp_path / "state.json").read_text())
    assert state == {"SIGTERM default": True, "SIGINT raises KeyboardInterrupt": True, "root handlers": 0}
    assert "a line of the child" in p.stderr  # logging's last resort, as in a new interpreter: not the launcher's file
    assert "a line of the child" not in (tmp_path / "launcher.log").read_text()
    assert (tmp_path / "child-atexit").read_text() == "ran"  # its own exit handlers run; the launcher's ran once, in it
    assert codes["SIGTERM sent"] == -15 and said["timeout"] is True
    assert "not the klperbench command's own process" in said["before"] and said["after"] is None
    assert said["exec"] == "KLPERBENCH_JOB_START=exec"
    assert said["bad"] == "KLPERBENCH_JOB_START must be one of fork, exec, got 'spawn'"
    assert "runs threads" in said["thread"] and said["thread gone"] is None


def test_a_sweeps_jobs_train_forked_as_in_new_interpreters(tmp_path):
    """The basic launcher's jobs: forked from the command's process by default (their logs say from
    which), new interpreters under KLPERBENCH_JOB_START=exec, and the same runs bit for bit."""
    sweeps = {}
    for method in ("fork", "exec"):
        sweeps[method] = tmp_path / method
        args = ["-m", *TINY, "train.total_steps=400", "buffer=uniform,klper", "hydra/launcher=basic", f"hydra.sweep.dir={sweeps[method]}"]
        p = klperbench_cli(args, tmp_path, env={"KLPERBENCH_JOB_START": method})
        assert p.returncode == 0, p.stderr[-3000:]
    forked, fresh = (sorted(d for d in sweeps[m].iterdir() if d.is_dir()) for m in ("fork", "exec"))
    assert [d.name for d in forked] == [d.name for d in fresh] and len(forked) == 2
    launchers = set()
    for a, b in zip(forked, fresh):
        assert_same_run(b, a)
        log = (a / "klperbench.log").read_text()
        launchers |= {line.rsplit(" ", 1)[-1] for line in log.splitlines() if "forked from the launcher's process" in line}
        assert "forked" not in (b / "klperbench.log").read_text()
    assert len(launchers) == 1  # both jobs forked from the one command's process


def test_a_forked_childs_command_line_is_what_python_m_gives_the_job_module(tmp_path, monkeypatch):
    """A forked child's sys.argv: what `python -m klperbench.launch.job DIRS` would give it, the module's
    file then the run directories (python -m's rule shown on a module of its own here)."""
    from klperbench.launch import child, job

    (tmp_path / "show_argv.py").write_text("import json, sys\nprint(json.dumps(sys.argv))\n")
    shown = subprocess.run([sys.executable, "-m", "show_argv", "a", "b"], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert json.loads(shown.stdout) == [str(tmp_path / "show_argv.py"), "a", "b"]
    seen = {}
    monkeypatch.setattr(sys, "argv", list(sys.argv))
    monkeypatch.setattr(job, "main", lambda dirs, forked_from: seen.setdefault("argv", list(sys.argv)) and 0)
    child._job([tmp_path / "a", tmp_path / "b"], None)
    assert seen["argv"] == [job.__file__, str(tmp_path / "a"), str(tmp_path / "b")]
