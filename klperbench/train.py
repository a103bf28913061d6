"""One training run: the RL step (rl.py) in a loop, and the small pieces around it.

    Trainer(cfg, run_dir).run()
        RunLock, finished check                               rundir.py
        fresh start, or resume from the newest checkpoint     checkpoint.py, Member.load_state_dict
        evaluate at step 0 (a fresh run): the untrained policy
        for step in range(first, total_steps):
            rl_step(member, step)                             act, store, sample, update, feed back
            record its metrics                                logging/metrics.py -> recording.rrd
            evaluate when due                                 evaluation.py -> eval.csv + .rrd
            flush when due: recording, progress, status.json
            checkpoint when due, or on a stop request (SIGTERM/SIGUSR1/SIGUSR2/Ctrl-C)
        status.json finished, checkpoints deleted

A strategy never reaches into the agent and the agent never into the storage; they meet in rl.py.
"""

from __future__ import annotations

import logging
import random
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from klperbench import __version__, checkpoint, faults, registry
from klperbench.config import typed_run
from klperbench.errors import DivergenceError
from klperbench.evaluation import evaluate
from klperbench.files import write_text_atomic
from klperbench.logging.metrics import MetricBuffer
from klperbench.logging.progress import Progress
from klperbench.logging.rerun_sink import RerunSink, default_blueprint, recording_id
from klperbench.logging.table import EvalTable, read_eval_table
from klperbench.member import Member
from klperbench.preemption import Preempted, StopRequest
from klperbench.rl import rl_step
from klperbench.rundir import CONFIG, EVAL_TABLE, RECORDING, RunLock, RunResult, finished_status, last_eval, write_status
from klperbench.validation import check_numbers, resolve_device

log = logging.getLogger("klperbench")

EVAL_KEYS = ("return_mean", "return_std", "return_min", "return_max", "success_rate")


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

    def close(self) -> None:
        self.progress.close()
        self.sink.close()


class Trainer:
    """Builds a run's parts from its config, then `run()` trains; the parts stay inspectable.

    `run()` continues from the newest checkpoint in `run_dir` if there is one (after checking it
    belongs to this config), and reports a finished run as finished without training again.
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        check_numbers(cfg)
        self.device = resolve_device(cfg.device)
        agent_cls = registry.get("agents", cfg.agent.name)
        strategy_cls = registry.get("strategies", cfg.buffer.name)
        self.run_cfg = run = typed_run(cfg, agent_cls.Config, strategy_cls.Config)  # RunConfig, TD3Config, KLPERConfig, ...
        agent_cls.check_config(run.agent)
        strategy_cls.check_config(run.buffer)
        entries = registry.discover()
        self.code_versions = {
            "agent": f"{run.agent.name} from {entries['agents'][run.agent.name].distribution}",
            "strategy": f"{run.buffer.name} from {entries['strategies'][run.buffer.name].distribution}",
        }
        if run.threads is not None:
            torch.set_num_threads(run.threads)
        torch.use_deterministic_algorithms(run.deterministic, warn_only=True)
        self.member = Member(run, agent_cls, strategy_cls, self.device)
        self.label = self.member.label
        self.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)

    # the member's parts, for scripts and tests
    agent = property(lambda self: self.member.agent)
    storage = property(lambda self: self.member.storage)
    strategy = property(lambda self: self.member.strategy)
    env = property(lambda self: self.member.env)

    def close_envs(self) -> None:
        self.member.close()

    # -- checkpoint state ---------------------------------------------------------------------------
    def state_dict(self, step: int, evaluations: list[dict], metrics: MetricBuffer, rec_id: str, rec_rows: int) -> dict:
        """Everything the rest of the run depends on, after env step `step` (see checkpoint.py)."""
        np_name, np_keys, np_pos, np_gauss, np_cached = np.random.get_state()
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
            "evaluations": [dict(e) for e in evaluations],
            "metrics": metrics.pending(),
            "recording": {"id": rec_id, "rows": rec_rows},
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore the parts from a checkpoint, the training env brought to the checkpoint's step."""
        self.member.load_state_dict(state["member"], int(state["env_step"]))
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        name, keys, pos, gauss, cached = rng["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, gauss, cached))
        random.setstate(rng["python"])

    # -- the run --------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        with RunLock(self.run_dir):
            try:
                status = finished_status(self.run_dir, self.config_yaml)
                if status is not None:
                    log.info("%s already finished in %s; not training again", self.label, self.run_dir)
                    return RunResult(self.run_dir, self.run_dir / RECORDING, read_eval_table(self.run_dir / EVAL_TABLE),
                                     float(status.get("steps_per_second", 0.0)), already_finished=True)
                faults.configure(self.run_dir, self.member.seed)
                out = self._open()
                if out.first_step == 0:
                    self._evaluate(out, 0)  # the untrained policy, as the TD3 reference code does: curves start at 0
                self._train_guarded(out)
                return self._finish(out)
            finally:
                self.close_envs()

    def _open(self) -> Outputs:
        """A fresh start, or the state of the newest checkpoint; the recording opened to match."""
        run_dir, m = self.run_dir, self.member
        blueprint = default_blueprint(getattr(type(m.strategy), "views", lambda: [])())
        result = RunResult(run_dir, run_dir / RECORDING)
        loaded = checkpoint.load(run_dir)
        if loaded is None:
            first_step, rec_id = 0, recording_id(run_dir, self.config_yaml)
            sink = RerunSink(run_dir / RECORDING, rec_id, self.label, blueprint)
            m.start()
            write_text_atomic(run_dir / CONFIG, self.config_yaml)
            pending = None
        else:
            state, info = loaded
            checkpoint.check_compatible(state, self.config_yaml, self.code_versions, run_dir)
            first_step, rec_id = int(state["env_step"]), state["recording"]["id"]
            self.load_state_dict(state)
            sink = RerunSink.resumed(run_dir / RECORDING, rec_id, self.label, blueprint, int(state["recording"]["rows"]), first_step)
            result.evaluations, result.resumed_from = [dict(e) for e in state["evaluations"]], first_step
            pending = state["metrics"]
            log.info("%s: resuming from the checkpoint at env step %d (%s)", self.label, first_step, info["file"])
        run = self.run_cfg
        metrics = MetricBuffer(sink, run.log.histogram_every, run.log.histogram_bins)
        if pending is not None:
            metrics.restore_pending(pending, self.device)
        progress = Progress(run.train.total_steps, run.log.progress, run.log.progress_every_s, self.label, start=first_step)
        if result.evaluations:
            progress.last_return = result.evaluations[-1]["return_mean"]
        now = time.perf_counter()
        out = Outputs(sink, metrics, EvalTable(run_dir / EVAL_TABLE, result.evaluations), progress, result, rec_id,
                      first_step, now, now, now, first_step)
        write_status(run_dir, status="running", env_step=first_step, total_steps=run.train.total_steps, resumed_from=result.resumed_from)
        return out

    def _train_guarded(self, out: Outputs) -> None:
        """The loop, with status.json and the recording left consistent whatever stops it."""
        stop, total = StopRequest(), self.run_cfg.train.total_steps
        self.step = out.first_step  # the step in progress, for a failure's status
        try:
            with stop:
                self._train(out, stop)
        except Preempted as e:
            out.close()
            write_status(self.run_dir, status="preempted", error=str(e), env_step=e.step, total_steps=total)
            raise
        except BaseException as e:
            try:
                out.metrics.flush()
            except Exception:
                pass
            out.close()
            write_status(self.run_dir, status="failed", error=f"{type(e).__name__}: {e}", env_step=self.step, total_steps=total)
            raise

    def _train(self, out: Outputs, stop: StopRequest) -> None:
        train, m = self.run_cfg.train, self.member
        for step in range(out.first_step, train.total_steps):
            self.step = step
            try:
                ended, values, batch = rl_step(m, step)
            except DivergenceError:
                out.metrics.flush()  # raises the DivergenceError naming the first bad loss, if one is
                raise
            self._record(out, step + 1, ended, values, batch)
            done = step + 1
            if done % train.eval_every == 0 or done == train.total_steps:
                self._evaluate(out, done)
            if done % self.run_cfg.log.flush_every == 0 or done == train.total_steps:
                self._flush(out, done)
            faults.point("step", done)
            if done == train.total_steps:
                return
            if self._checkpoint_due(out, done) or stop.requested:
                self._checkpoint(out, done)
                if stop.requested:
                    raise Preempted(
                        f"stopped by {stop.name} after env step {done} with a checkpoint there; "
                        f"to continue, run the same command again or: klperbench resume={self.run_dir}",
                        stop.signum, step=done,
                    )

    # -- the pieces around the step -------------------------------------------------------------------
    @staticmethod
    def _record(out: Outputs, step: int, ended: dict, values: dict, batch) -> None:
        if ended:
            out.metrics.record(step, ended)
        if values:
            out.metrics.record(step, values)
        candidates = batch.info.get("klper/candidate_kl") if batch is not None else None
        if candidates is not None:
            out.metrics.record_candidates(step, candidates)

    def _evaluate(self, out: Outputs, done: int) -> None:
        m, train = self.member, self.run_cfg.train
        row = {"env_step": done, **evaluate(m.agent, m.eval_env, train.eval_episodes, m.eval_seed, self.device)}
        out.metrics.flush()
        out.result.evaluations.append(row)
        out.table.append(row)
        for key in EVAL_KEYS:
            if row[key] is not None:
                name = "eval/return" if key == "return_mean" else f"eval/{key}"
                out.sink.scalars(name, np.array([done]), np.array([row[key]]))
        out.progress.last_return = row["return_mean"]

    def _flush(self, out: Outputs, done: int) -> None:
        """Recording, progress and status.json brought up to date; the time checkpoint clock read."""
        now = time.perf_counter()
        sps = (done - out.steps_at_flush) / max(now - out.t_flush, 1e-9)
        out.metrics.record(done, {"perf/steps_per_second": sps})
        out.metrics.flush()
        out.progress.update(done, sps)
        write_status(self.run_dir, status="running", env_step=done, total_steps=self.run_cfg.train.total_steps,
                     steps_per_second=sps, last_eval=last_eval(out.result.evaluations), resumed_from=out.result.resumed_from)
        out.t_flush, out.steps_at_flush = now, done
        every_s = self.run_cfg.train.checkpoint_every_minutes * 60.0
        out.checkpoint_time_due = every_s > 0 and now - out.t_checkpoint >= every_s  # read per flush, not per step

    def _checkpoint_due(self, out: Outputs, done: int) -> bool:
        every = self.run_cfg.train.checkpoint_every
        return (every > 0 and done % every == 0) or out.checkpoint_time_due

    def _checkpoint(self, out: Outputs, done: int) -> None:
        out.checkpoint_time_due = False
        out.metrics.flush()
        rows = out.sink.flush()
        state = self.state_dict(done, out.result.evaluations, out.metrics, out.rec_id, rows)
        written = checkpoint.save(self.run_dir, state, done, keep=self.run_cfg.train.checkpoint_keep)
        del state
        out.t_checkpoint = time.perf_counter()
        log.info("%s: checkpoint at env step %d (%.1f MB, %.2f s)", self.label, done, written["bytes"] / 1e6, written["seconds_to_write"])

    def _finish(self, out: Outputs) -> RunResult:
        out.close()
        result, total = out.result, self.run_cfg.train.total_steps
        result.steps_per_second = (total - out.first_step) / max(time.perf_counter() - out.t_start, 1e-9)
        write_status(
            self.run_dir, status="finished", env_step=total, total_steps=total,
            final_eval_return=result.evaluations[-1]["return_mean"], last_eval=last_eval(result.evaluations),
            steps_per_second=result.steps_per_second, torch_threads=torch.get_num_threads(),
            recording=str(result.recording), resumed_from=result.resumed_from,
        )
        shutil.rmtree(checkpoint.checkpoint_dir(self.run_dir), ignore_errors=True)  # only a run in progress needs them
        return result


def run(cfg: DictConfig, run_dir: str | Path) -> RunResult:
    """Train one agent with one replay strategy; every file goes into `run_dir`."""
    return Trainer(cfg, run_dir).run()
