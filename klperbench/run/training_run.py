"""One run of a group, as the trainer holds it: its config checked and typed, its directory, its
member (env, agent, strategy, storage: member.py), what it writes as it goes (`Outputs`), and the
checkpoint state of all of these (the format is checkpoint.py's)."""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from klperbench import __version__, capabilities, families, registry
from klperbench.checks import check_numbers, check_precision
from klperbench.config import typed_run
from klperbench.hardware import resolve_device
from klperbench.member import Member
from klperbench.recording.metrics import MetricBuffer
from klperbench.recording.progress import Progress
from klperbench.recording.rerun_sink import RerunSink
from klperbench.recording.table import EvalTable
from klperbench.run import checkpoint
from klperbench.run.rundir import RunResult


@dataclass
class Outputs:
    """What a run writes as it goes, and the clocks of its schedules."""

    sink: RerunSink
    metrics: MetricBuffer
    table: EvalTable
    progress: Progress
    result: RunResult
    rec_id: str
    first_step: int
    t_start: float = 0.0
    t_flush: float = 0.0
    t_checkpoint: float = 0.0
    steps_at_flush: int = 0
    checkpoint_time_due: bool = False
    histograms: tuple = ()  # the strategy's declared Histogram keys (replay/base.py), pooled by `metrics`
    t_tick: float = 0.0  # the progress clock (train.Trainer._tick: every log.progress_every_s)
    steps_at_tick: int = 0
    measured: object = None  # rates.Measured: this machine's rate for the run's kind

    def close(self, step: int | None = None) -> None:
        """`step`: where the run stopped (its progress bar's last state)."""
        self.progress.close(step)
        self.sink.close()


class TrainingRun:
    """One run of a group: its config, directory and member, and what it writes (`out`, once open)."""

    def __init__(self, cfg: DictConfig, run_dir: str | Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        check_numbers(cfg)
        self.device = resolve_device(cfg.device)
        check_precision(cfg.precision, self.device, cfg.get("scoring_precision"))
        agent_cls = registry.get("agents", cfg.agent.name)
        strategy_cls = registry.get("strategies", cfg.buffer.name)
        relabeller_cls = registry.get("relabellers", cfg.relabel.name if "relabel" in cfg else "none")
        family_cls = families.family_of(cfg.env)
        self.run_cfg = run = typed_run(
            cfg, agent_cls.Config, strategy_cls.Config, relabeller_cls.Config, family_cls.Config
        )  # RunConfig, TD3Config, ...
        family_cls.check_config(run.env)
        agent_cls.check_config(run.agent)
        strategy_cls.check_config(run.strategy)
        relabeller_cls.check_config(run.relabel)
        entries = registry.discover()
        agent_words = f"agent {run.agent.name!r} ({entries['agents'][run.agent.name].distribution})"
        capabilities.check_pairing(agent_cls, strategy_cls, run, agent=agent_words)  # what the preflight checks, here too
        self.code_versions = {
            "agent": f"{run.agent.name} from {entries['agents'][run.agent.name].distribution}",
            "strategy": f"{run.strategy.name} from {entries['strategies'][run.strategy.name].distribution}",
        }
        self.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
        self.agent_cls, self.strategy_cls, self.relabeller_cls = agent_cls, strategy_cls, relabeller_cls
        self.member: Member | None = None
        self.out: Outputs | None = None
        self.result: RunResult | None = None  # set once the run finished, failed or was found finished

    def build(self) -> None:
        self.member = Member(self.run_cfg, self.agent_cls, self.strategy_cls, self.device, self.relabeller_cls)
        self.label = self.member.label

    # -- checkpoint state ---------------------------------------------------------------------------
    def state_dict(self, step: int) -> dict:
        """Everything the rest of the run depends on, after env step `step` (see checkpoint.py)."""
        np_name, np_keys, np_pos, np_gauss, np_cached = np.random.get_state()
        out = self.out
        return {
            "format": checkpoint.FORMAT,
            "klperbench_version": __version__,
            "code_versions": self.code_versions,
            "config_yaml": self.config_yaml,
            "env_step": step,
            "member": self.member.state_dict(),
            "rng": {  # the process-wide generators
                "torch": torch.get_rng_state(),
                "numpy": [str(np_name), [int(k) for k in np_keys], int(np_pos), int(np_gauss), float(np_cached)],
                "python": random.getstate(),
            },
            "evaluations": [dict(e) for e in out.result.evaluations],
            "metrics": out.metrics.pending(),
            "recording": {"id": out.rec_id, "rows": out.sink.flush()},
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore the parts from a checkpoint, the training env brought to the checkpoint's step."""
        self.member.load_state_dict(state["member"], int(state["env_step"]))
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        name, keys, pos, gauss, cached = rng["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, gauss, cached))
        random.setstate(rng["python"])
