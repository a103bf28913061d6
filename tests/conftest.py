import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A cheap real task and budget for runs that only need the machinery to work end to end.
TINY = [
    "env=inverted_pendulum",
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


def klperbench_cli(args, cwd, env=None, timeout=600):
    """Run the console script as a user would type it; returns the CompletedProcess."""
    exe = Path(sys.executable).with_name("klperbench")
    full_env = {**os.environ, **(env or {})}
    full_env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([str(exe), *args], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout)


def fake_cpu(monkeypatch, flags: str, cap: str | None, vendor: str = "GenuineIntel") -> None:
    """Make klperbench see a CPU of this vendor with these /proc/cpuinfo flags and this ONEDNN_MAX_CPU_ISA
    cap (None: unset)."""
    from klperbench import validation

    monkeypatch.setattr(validation, "cpu_flags", lambda: f"vendor_id\t: {vendor}\nflags\t\t: fpu sse2 {flags}\n")
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    if cap is None:
        monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    else:
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", cap)


@pytest.fixture
def compose():
    from klperbench.compose import compose as _compose

    return _compose
