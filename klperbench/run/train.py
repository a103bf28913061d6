"""Training: the RL step (rl.py) in a loop over a group of K runs, and the small pieces around it.
A solo run is a group of one (`Trainer(cfg, run_dir).run()`); an ensemble job trains K runs of one
task and agent config in lockstep (`Trainer.group([(cfg, run_dir), ...]).run_all()`), each run
writing exactly the files its solo run writes.

    RunLock and finished check per run                        rundir.py
    fresh start, or resume from each run's newest checkpoint  checkpoint.py, Member.load_state_dict
    runs at the same step train together (a Group: one stack of K agents, agents/stack.py)
        evaluate at step 0 (fresh runs): the untrained policy
        for step in range(first, total_steps):
            rl_step(group, step)                              act, store, sample, update, feed back
            per run: record its metrics                       recording/metrics.py -> recording.rrd
                     evaluate when due                        evaluation.py -> eval.csv + .rrd
                     flush when due: recording, progress, status.json
                     a run that fails (diverges) leaves the group; the others go on
            checkpoint every run when due, or on a stop request (SIGTERM/SIGUSR1/SIGUSR2/Ctrl-C)
        status.json finished, checkpoints deleted

A strategy never reaches into the agent and the agent never into the storage; they meet in rl.py.
"""

from __future__ import annotations

import logging
import shutil
import time
from contextlib import ExitStack
from functools import partial
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from klperbench import hardware, private_apis
from klperbench.errors import DivergenceError
from klperbench.files import write_text_atomic
from klperbench.member import Group
from klperbench.recording.metrics import MetricBuffer
from klperbench.recording.progress import Progress
from klperbench.recording.rerun_sink import RerunSink, declared_views, default_blueprint, recording_id
from klperbench.recording.table import EvalTable, read_eval_table
from klperbench.rl import diagnostics_of, rl_step
from klperbench.run import checkpoint, faults
from klperbench.run.evaluation import evaluate
from klperbench.run.preemption import Preempted, StopRequest
from klperbench.run.run_state import Outputs, Run
from klperbench.run.rundir import (
    CONFIG,
    EVAL_TABLE,
    RECORDING,
    RunLock,
    RunResult,
    finished_status,
    keep_hydra_files,
    last_eval,
    restore_hydra_files,
    write_status,
)

log = logging.getLogger("klperbench")

EVAL_KEYS = ("return_mean", "return_std", "return_min", "return_max", "success_rate")


def use_deterministic_algorithms(mode: bool) -> None:
    """torch.use_deterministic_algorithms(mode, warn_only=True), without importing torch._inductor
    (private_apis.set_deterministic)."""
    private_apis.set_deterministic(mode)


def strategy_info(cls: type, inputs: list[tuple]) -> dict:
    """A strategy's `batched_info` of the `Batch.deferred` inputs its updates recorded (one each)."""
    return cls.batched_info([deferred for (deferred,) in inputs])


class Trainer:
    """Builds the runs' parts from their configs, then `run_all()` trains them; the parts stay
    inspectable. Each run continues from its newest checkpoint (after checking it belongs to its
    config), and a finished run is reported as finished without training again."""

    def __init__(self, cfg: DictConfig, run_dir: str | Path):
        self._build([Run(cfg, run_dir)])

    @classmethod
    def group(cls, jobs: list[tuple[DictConfig, str | Path]]) -> Trainer:
        """K runs of one task and agent config (they may differ in seed and strategy), trained together."""
        trainer = cls.__new__(cls)
        trainer._build([Run(cfg, run_dir) for cfg, run_dir in jobs])
        return trainer

    def _build(self, runs: list[Run]) -> None:
        self.runs = runs
        first = runs[0].run_cfg
        # Subnormal floats (below 1.2e-38: Adam's second moments of tiny gradients, small activations)
        # take a slow microcode path on x86 CPUs, which slowed a solo TD3 update on Hopper-v5 by a third
        # (benchmarks/README.md, "Subnormals"). Flushing them to zero, as TensorFlow and XLA do on CPUs
        # by default, changes no value that matters; set before the thread pool starts, which inherits it.
        torch.set_flush_denormal(True)
        if first.threads is not None:
            torch.set_num_threads(first.threads)
        use_deterministic_algorithms(first.deterministic)
        # Deterministic mode also fills every tensor from torch.empty with NaN by default, a debugging
        # aid for code that reads memory before writing it. No pass here does (the exact-resume and
        # member-equals-solo tests would differ if one did), and the fill is paid on every update: oneDNN's
        # fused linear allocates its outputs so, and KLPER's scoring pass makes two (N*b, 256) of them
        # per update (its measured share: benchmarks/README.md, "The NaN fill").
        torch.utils.deterministic.fill_uninitialized_memory = False
        for r in runs:
            r.build()
        self.device, self.precision = runs[0].device, first.precision
        if self.precision == "bf16":
            log.info(
                "precision=bf16: learning parity with fp32 is shown for TD3 + uniform replay on HalfCheetah-v5 and Hopper-v5 "
                "(100k steps, 3 seeds; README, Ensembles); other agents, strategies and budgets are not compared yet"
            )
        elif first.scoring_precision == "bf16":
            log.info(
                "scoring_precision=bf16: candidates are ranked by a bf16 actor (KLPER picks the fp32 choice in 99.8%% "
                "of updates, README Ensembles); every pass that trains stays %s",
                self.precision,
            )
        slow = hardware.bf16_speed_warning(self.precision, first.scoring_precision, self.device)
        if slow:
            log.warning(slow)
        self.step = 0
        self.members_now = len(runs)  # members still training together (the group's env steps/s is K x a member's)

    # the (first) run's parts, for scripts and tests
    member = property(lambda self: self.runs[0].member)
    agent = property(lambda self: self.member.agent)
    storage = property(lambda self: self.member.storage)
    strategy = property(lambda self: self.member.strategy)
    env = property(lambda self: self.member.env)
    run_dir = property(lambda self: self.runs[0].run_dir)
    run_cfg = property(lambda self: self.runs[0].run_cfg)
    label = property(lambda self: self.member.label)

    def close_envs(self) -> None:
        for r in self.runs:
            r.member.close()

    # -- the runs ---------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Train the one run (a solo Trainer); its failure is raised."""
        result = self.run_all()[0]
        if result.error is not None:
            raise result.error
        return result

    def run_all(self) -> list[RunResult]:
        """Train every run; a run that fails leaves the group (its RunResult holds the error)."""
        with ExitStack() as locks:
            try:
                for r in self.runs:
                    locks.enter_context(RunLock(r.run_dir))
                todo = [r for r in self.runs if not self._found_finished(r)]
                if todo:
                    faults.configure(todo[0].run_dir, todo[0].member.seed)
                for r in todo:
                    self._open(r)
                for first_step in sorted({r.out.first_step for r in todo}):  # runs at the same step train together
                    self._train_together([r for r in todo if r.out.first_step == first_step])
                return [r.result for r in self.runs]
            finally:
                self.close_envs()

    def _found_finished(self, r: Run) -> bool:
        status = finished_status(r.run_dir, r.config_yaml)
        if status is None:
            return False
        log.info("%s already finished in %s; not training again", r.label, r.run_dir)
        restore_hydra_files(r.run_dir)  # .hydra/ as the run that trained here had it, not this visit's
        r.result = RunResult(
            r.run_dir,
            r.run_dir / RECORDING,
            read_eval_table(r.run_dir / EVAL_TABLE),
            float(status.get("steps_per_second", 0.0)),
            already_finished=True,
        )
        return True

    def _train_together(self, runs: list[Run]) -> None:
        group = Group([r.member for r in runs], self.precision)
        if len(runs) > 1:
            log.info(
                "training %d runs together (one stack of %s agents): %s",
                len(runs),
                runs[0].run_cfg.agent.name,
                ", ".join(r.run_dir.name for r in runs),
            )
        live = [r for r in runs if not self._step0(r, group)]
        self._train_guarded(live, group)
        for r in live:
            if r.result is None:
                r.result = self._finish(r)

    def _step0(self, r: Run, group: Group) -> bool:
        """The evaluation of the untrained policy, as the TD3 reference code does (curves start at 0);
        True if it failed the run (which then leaves the group)."""
        if r.out.first_step == 0:
            return not self._guard(r, group, lambda: self._evaluate(r, 0))
        return False

    def _open(self, r: Run) -> None:
        """A fresh start, or the state of the newest checkpoint; the recording opened to match."""
        run_dir, m = r.run_dir, r.member
        kind = type(m.strategy)
        declared = getattr(kind, "diagnostics", lambda: [])()
        blueprint = default_blueprint(declared_views(declared) + getattr(kind, "views", lambda: [])())
        result = RunResult(run_dir, run_dir / RECORDING)
        loaded = checkpoint.load(run_dir)
        if loaded is None:
            first_step, rec_id = 0, recording_id(run_dir, r.config_yaml)
            sink = RerunSink(run_dir / RECORDING, rec_id, r.label, blueprint)
            m.start()
            write_text_atomic(run_dir / CONFIG, r.config_yaml)
            pending = None
        else:
            state, info = loaded
            checkpoint.check_compatible(state, r.config_yaml, r.code_versions, run_dir)
            first_step, rec_id = int(state["env_step"]), state["recording"]["id"]
            r.load_state_dict(state)
            sink = RerunSink.resumed(run_dir / RECORDING, rec_id, r.label, blueprint, int(state["recording"]["rows"]), first_step)
            result.evaluations, result.resumed_from = [dict(e) for e in state["evaluations"]], first_step
            pending = state["metrics"]
            log.info("%s: resuming from the checkpoint at env step %d (%s)", r.label, first_step, info["file"])
        run = r.run_cfg
        batched = {"diagnosis": partial(diagnostics_of, ref_var=m.diag_var), "strategy": partial(strategy_info, type(m.strategy))}
        metrics = MetricBuffer(sink, run.log.histogram_every, run.log.histogram_bins, batched=batched)
        if pending is not None:
            metrics.restore_pending(pending, r.device)
        mode = "lines" if len(self.runs) > 1 and run.log.progress in ("auto", "bar") else run.log.progress  # one bar per run is unreadable
        progress = Progress(run.train.total_steps, mode, run.log.progress_every_s, r.label, start=first_step)
        if result.evaluations:
            progress.last_return = result.evaluations[-1]["return_mean"]
        now = time.perf_counter()
        r.out = Outputs(
            sink,
            metrics,
            EvalTable(run_dir / EVAL_TABLE, result.evaluations),
            progress,
            result,
            rec_id,
            first_step,
            now,
            now,
            now,
            first_step,
        )
        r.out.histograms = tuple(d.key for d in declared if hasattr(d, "quantiles_title"))
        keep_hydra_files(run_dir)  # accepted: this command's .hydra/ is the run's, to restore if a later one is refused
        write_status(run_dir, status="running", env_step=first_step, total_steps=run.train.total_steps, resumed_from=result.resumed_from)

    def _train_guarded(self, live: list[Run], group: Group) -> None:
        """The loop, with every run's status.json and recording left consistent whatever stops it."""
        if not live:
            return
        stop, total = StopRequest(), live[0].run_cfg.train.total_steps
        self.step = live[0].out.first_step  # the step in progress, for a failure's status
        try:
            with stop:
                self._train(live, group, stop)
        except Preempted as e:
            for r in self._open_runs(live):
                r.out.close()
                write_status(r.run_dir, status="preempted", error=str(e), env_step=e.step, total_steps=total)
            raise
        except BaseException as e:
            for r in self._open_runs(live):
                self._fail(r, e, flush=True)
            raise

    @staticmethod
    def _open_runs(runs: list[Run]) -> list[Run]:
        return [r for r in runs if r.result is None]

    def _fail(self, r: Run, e: BaseException, flush: bool = False) -> None:
        """A run stops: what it logged so far is written, status.json says why."""
        if flush:
            try:
                r.out.metrics.flush()
            except Exception:
                pass
        r.out.close()
        write_status(
            r.run_dir, status="failed", error=f"{type(e).__name__}: {e}", env_step=self.step, total_steps=r.run_cfg.train.total_steps
        )
        r.result = r.out.result
        r.result.error = e
        if len(self.runs) > 1:
            log.error("%s failed at env step %d and leaves the group: %s", r.label, self.step, e)

    def _guard(self, r: Run, group: Group | None, work) -> bool:
        """Run one run's bookkeeping; an ordinary exception fails that run alone (it leaves the group)."""
        try:
            work()
            return True
        except Exception as e:
            self._fail(r, e)
            if group is not None and r.member in group.members:
                group.remove(r.member)
            return False

    def _train(self, live: list[Run], group: Group, stop: StopRequest) -> None:
        train = live[0].run_cfg.train
        for step in range(live[0].out.first_step, train.total_steps):
            self.step = step
            self.members_now = len(group.members)
            results = rl_step(group, step)
            done = step + 1
            for r in list(live):
                res = results[r.member]
                ok = (
                    res.error is None
                    and res.failure is None
                    and self._guard(r, group, lambda r=r, done=done, res=res: self._after_step(r, done, res))
                )
                if not ok:
                    if res.error is not None:
                        self._fail(r, self._divergence(r, res.error))
                    elif res.failure is not None:  # its env, storage or strategy raised: it alone stops
                        self._fail(r, res.failure, flush=True)
                    live.remove(r)
            faults.point("step", done)
            if not live or done == train.total_steps:
                return
            if any(self._checkpoint_due(r, done) for r in live) or stop.requested:
                for r in list(live):
                    if not self._guard(r, group, lambda r=r, done=done: self._checkpoint(r, done)):
                        live.remove(r)
                if stop.requested:
                    where = live[0].run_dir if len(self.runs) == 1 else live[0].run_dir.parent
                    raise Preempted(
                        f"stopped by {stop.name} after env step {done} with a checkpoint there; "
                        f"to continue, run the same command again or: klperbench resume={where}",
                        stop.signum,
                        step=done,
                    )

    @staticmethod
    def _divergence(r: Run, message: str) -> DivergenceError:
        """The error of a NaN action: the first bad loss, if one came before it, else the action."""
        try:
            r.out.metrics.flush()
        except DivergenceError as e:
            return e
        return DivergenceError(message)

    def _after_step(self, r: Run, done: int, res) -> None:
        """A run's bookkeeping after env step `done`: metrics, evaluation and flush when due."""
        self._record(r.out, done, res)
        train = r.run_cfg.train
        if done % train.eval_every == 0 or done == train.total_steps:
            self._evaluate(r, done)
        if done % r.run_cfg.log.flush_every == 0 or done == train.total_steps:
            self._flush(r, done)

    # -- the pieces around the step -------------------------------------------------------------------
    @staticmethod
    def _record(out: Outputs, step: int, res) -> None:
        if res.ended:
            out.metrics.record(step, res.ended)
        if res.values:
            out.metrics.record(step, res.values)
        if res.diagnosis is not None:
            out.metrics.record_batched(step, "diagnosis", *res.diagnosis)
        if res.batch is not None and res.batch.deferred is not None:
            out.metrics.record_batched(step, "strategy", res.batch.deferred)
        if res.batch is not None:
            for key in out.histograms:
                if key in res.batch.info:
                    out.metrics.record_histogram(key, step, res.batch.info[key])

    def _evaluate(self, r: Run, done: int) -> None:
        m, train, out = r.member, r.run_cfg.train, r.out
        row = {"env_step": done, **evaluate(m.agent, m.eval_env, train.eval_episodes, m.eval_seed, r.device)}
        out.metrics.flush()
        out.result.evaluations.append(row)
        out.table.append(row)
        for key in EVAL_KEYS:
            if row[key] is not None:
                name = "eval/return" if key == "return_mean" else f"eval/{key}"
                out.sink.scalars(name, np.array([done]), np.array([row[key]]))
        out.progress.last_return = row["return_mean"]

    def _flush(self, r: Run, done: int) -> None:
        """Recording, progress and status.json brought up to date; the time checkpoint clock read."""
        out, now = r.out, time.perf_counter()
        sps = (done - out.steps_at_flush) / max(now - out.t_flush, 1e-9)
        out.metrics.record(done, {"perf/steps_per_second": sps})
        out.metrics.flush()
        k = self.members_now
        out.progress.update(done, sps, group=(k, k * sps) if k > 1 else None)
        write_status(
            r.run_dir,
            status="running",
            env_step=done,
            total_steps=r.run_cfg.train.total_steps,
            steps_per_second=sps,
            group_steps_per_second=k * sps,
            members_together=k,
            last_eval=last_eval(out.result.evaluations),
            resumed_from=out.result.resumed_from,
        )
        out.t_flush, out.steps_at_flush = now, done
        every_s = r.run_cfg.train.checkpoint_every_minutes * 60.0
        out.checkpoint_time_due = every_s > 0 and now - out.t_checkpoint >= every_s  # read per flush, not per step

    @staticmethod
    def _checkpoint_due(r: Run, done: int) -> bool:
        every = r.run_cfg.train.checkpoint_every
        return (every > 0 and done % every == 0) or r.out.checkpoint_time_due

    def _checkpoint(self, r: Run, done: int) -> None:
        out = r.out
        out.checkpoint_time_due = False
        out.metrics.flush()
        state = r.state_dict(done)
        written = checkpoint.save(r.run_dir, state, done, keep=r.run_cfg.train.checkpoint_keep)
        del state
        out.t_checkpoint = time.perf_counter()
        log.info("%s: checkpoint at env step %d (%.1f MB, %.2f s)", r.label, done, written["bytes"] / 1e6, written["seconds_to_write"])

    def _finish(self, r: Run) -> RunResult:
        out = r.out
        out.close()
        result, total = out.result, r.run_cfg.train.total_steps
        result.steps_per_second = (total - out.first_step) / max(time.perf_counter() - out.t_start, 1e-9)
        write_status(
            r.run_dir,
            status="finished",
            env_step=total,
            total_steps=total,
            final_eval_return=result.evaluations[-1]["return_mean"],
            last_eval=last_eval(result.evaluations),
            steps_per_second=result.steps_per_second,
            torch_threads=torch.get_num_threads(),
            group_steps_per_second=result.steps_per_second * self.members_now,  # the members training at the end
            recording=str(result.recording),
            resumed_from=result.resumed_from,
            members_together=len(self.runs),
        )
        shutil.rmtree(checkpoint.checkpoint_dir(r.run_dir), ignore_errors=True)  # only a run in progress needs them
        return result


def run(cfg: DictConfig, run_dir: str | Path) -> RunResult:
    """Train one agent with one replay strategy; every file goes into `run_dir`."""
    return Trainer(cfg, run_dir).run()


def run_group(jobs: list[tuple[DictConfig, str | Path]]) -> list[RunResult]:
    """Train K runs of one task and agent config together; each run's files go into its own directory."""
    return Trainer.group(jobs).run_all()
