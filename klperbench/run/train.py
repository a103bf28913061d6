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
import traceback
from contextlib import ExitStack
from functools import partial
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from klperbench import capabilities, faults, hardware, private_apis
from klperbench.errors import DiskFullError, DivergenceError, KlperbenchError
from klperbench.files import check_space, is_disk_full, write_text_atomic
from klperbench.member import Group
from klperbench.recording.metrics import MetricBuffer
from klperbench.recording.progress import Progress
from klperbench.recording.rerun_sink import RerunSink, declared_views, default_blueprint, recording_id
from klperbench.recording.table import FINAL_WINDOW, EvalTable, final_return, read_eval_table
from klperbench.rl import diagnostics_of, rl_step
from klperbench.run import checkpoint, rates
from klperbench.run.evaluation import evaluate
from klperbench.run.preemption import Preempted, StopRequest
from klperbench.run.rundir import (
    CONFIG,
    CONFIG_HEADER,
    EVAL_TABLE,
    LOG,
    RECORDING,
    RunDirBusy,
    RunLock,
    RunResult,
    finished_status,
    keep_hydra_files,
    last_eval,
    read_status,
    restore_hydra_files,
    resume_point,
    write_status,
)
from klperbench.run.training_run import Outputs, TrainingRun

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
        self.grouped = False
        try:
            self.jobs = [TrainingRun(cfg, run_dir)]
            self._build()
        except KlperbenchError:
            raise
        except Exception as e:  # a bug in a plugin's constructor (or ours): one line, the traceback in the log
            refused(Path(run_dir), e, "could not be built", grouped=False)
            raise TrainingFailure(run_dir, "the run could not be built", e) from e

    @classmethod
    def group(cls, jobs: list[tuple[DictConfig, str | Path]]) -> Trainer:
        """K runs of one task and agent config (they may differ in seed and strategy), trained together.
        A run that cannot be built (its config refused, its plugin broken, its storage too large for
        memory) fails alone, with its status.json and one log line; the others train as if it had never
        been there (every member's streams are its own: member.derived_seeds)."""
        trainer = cls.__new__(cls)
        trainer.grouped, trainer.jobs = len(jobs) > 1, []
        for cfg, run_dir in jobs:
            try:
                run = TrainingRun(cfg, run_dir)
            except Exception as e:
                if not trainer.grouped:
                    raise
                run = refused(Path(run_dir), e, "could not be built")
            trainer.jobs.append(run)
        trainer._build()
        return trainer

    def _build(self) -> None:
        self.runs = [j for j in self.jobs if isinstance(j, TrainingRun)]  # the others: RunResults of runs refused alone
        if not self.runs:
            self.device, self.precision, self.step, self.members_now = None, None, 0, 0
            return
        runs, first = self.runs, self.runs[0].run_cfg
        # Subnormal floats (below 1.2e-38: Adam's second moments of tiny gradients, small activations)
        # take a slow microcode path on x86 CPUs, which slowed a solo TD3 update on Hopper-v5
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
        for k, r in enumerate(self.jobs):
            if not isinstance(r, TrainingRun):
                continue
            try:
                r.build()
            except Exception as e:
                if not self.grouped:
                    raise
                self.jobs[k] = refused(r.run_dir, e, "could not be built")
        self.runs = runs = [j for j in self.jobs if isinstance(j, TrainingRun)]
        if not runs:
            self.device, self.precision, self.step, self.members_now = None, None, 0, 0
            return
        self.device, self.precision = runs[0].device, first.precision
        if self.precision == "bf16":
            log.info(
                "precision=bf16: compared with fp32 only for TD3 + uniform replay on HalfCheetah-v5 and Hopper-v5 at 100k "
                'steps and 3 seeds, which rule out a collapse but show no equivalence (docs/ensembles.md, "bf16 against fp32"); '
                "other agents, strategies and budgets are not compared"
            )
        elif first.scoring_precision == "bf16":
            log.info(
                "scoring_precision=bf16: candidates are ranked by a bf16 actor (KLPER almost always picks the fp32 choice: "
                "docs/ensembles.md); every pass that trains stays %s",
                self.precision,
            )
        slow = hardware.bf16_speed_warning(self.precision, first.scoring_precision, self.device)
        if slow:
            log.warning(slow)
        self.step = 0
        self.members_now = len(runs)  # members still training together (the group's env steps/s is K x a member's)

    before_training = None  # called once every run is checked and opened, before the first step (cli/main.py)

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
            if isinstance(result.error, KlperbenchError):
                raise result.error
            raise TrainingFailure.of(self.runs[0], result.error) from result.error
        return result

    def run_all(self) -> list[RunResult]:
        """Train every run; a run that fails leaves the group (its RunResult holds the error)."""
        with ExitStack() as locks:
            try:
                todo = [
                    r
                    for r in self.runs
                    if self._alone(r, "could not lock its directory", lambda r=r: locks.enter_context(RunLock(r.run_dir)))
                ]
                todo = [r for r in todo if self._alone(r, "could not be checked", lambda r=r: not self._found_finished(r)) is True]
                todo = [r for r in todo if self._alone(r, "could not be opened", lambda r=r: self._open(r) or True)]
                if todo and self.before_training is not None:
                    self.before_training()  # checked, opened, about to train: the command's work line
                if todo:
                    faults.configure(todo[0].run_dir, todo[0].member.seed)
                for first_step in sorted({r.out.first_step for r in todo}):  # runs at the same step train together
                    self._train_together([r for r in todo if r.out.first_step == first_step])
                return [j.result if isinstance(j, TrainingRun) else j for j in self.jobs]
            finally:
                self.close_envs()

    def _alone(self, r: TrainingRun, why: str, work):
        """work()'s value; in a group, a run whose work raises fails alone (`refused`) and None is
        returned; a solo run's error is raised."""
        try:
            return work()
        except Exception as e:
            if not self.grouped:
                raise
            if r.out is not None:
                r.out.close()
            r.result = refused(r.run_dir, e, why)
            return None

    def _found_finished(self, r: TrainingRun) -> bool:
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

    def _train_together(self, runs: list[TrainingRun]) -> None:
        group = Group([r.member for r in runs], self.precision)
        if len(runs) > 1:
            how = (
                f"one stack of {runs[0].run_cfg.agent.name} agents"
                if group.stack is not None
                else (f"{runs[0].run_cfg.agent.name} declares no stacked update: one member after the other")
            )
            log.info("training %d runs together (%s): %s", len(runs), how, ", ".join(r.run_dir.name for r in runs))
        live = [r for r in runs if not self._step0(r, group)]
        self._train_guarded(live, group)
        for r in live:
            if r.result is None:
                r.result = self._finish(r)

    def _step0(self, r: TrainingRun, group: Group) -> bool:
        """The evaluation of the untrained policy, as the TD3 reference code does (curves start at 0);
        True if it failed the run (which then leaves the group)."""
        if r.out.first_step == 0:
            return not self._guard(r, group, lambda: self._evaluate(r, 0))
        return False

    def _open(self, r: TrainingRun) -> None:
        """A fresh start, or the state of the newest checkpoint; the recording opened to match."""
        run_dir, m = r.run_dir, r.member
        record = capabilities.of_strategy(type(m.strategy))
        declared = list(record.diagnostics)
        blueprint = default_blueprint(declared_views(declared) + list(record.views))
        result = RunResult(run_dir, run_dir / RECORDING)
        loaded = checkpoint.load(run_dir)
        if loaded is None:
            first_step, rec_id = 0, recording_id(run_dir, r.config_yaml)
            sink = RerunSink(run_dir / RECORDING, rec_id, r.label, blueprint)
            m.start()
            write_text_atomic(run_dir / CONFIG, CONFIG_HEADER + r.config_yaml)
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
        mode = "lines" if self.grouped and run.log.progress in ("auto", "bar") else run.log.progress  # one bar per run is unreadable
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

    def _train_guarded(self, live: list[TrainingRun], group: Group) -> None:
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
                r.out.close(e.step)
                write_status(r.run_dir, status="preempted", error=str(e), env_step=e.step, total_steps=total)
            raise
        except BaseException as e:
            for r in self._open_runs(live):
                self._fail(r, e, flush=True)
            raise

    def _disk_full(self, r: TrainingRun, e: OSError) -> DiskFullError:
        """The one line of a full disk: what could not be written, where each run can resume from."""
        where = r.run_dir if not self.grouped else r.run_dir.parent
        return DiskFullError(
            f"no space left on the disk while writing {e.filename or 'a file of ' + str(r.run_dir)} after env step {self.step + 1}: "
            f"{'the run' if not self.grouped else 'every run of the group'} stopped; {resume_point(r.run_dir)}, and the results "
            f"written before it are intact; free some space, then run the same command again or: klperbench resume={where}"
        )

    @staticmethod
    def _open_runs(runs: list[TrainingRun]) -> list[TrainingRun]:
        return [r for r in runs if r.result is None]

    def _fail(self, r: TrainingRun, e: BaseException, flush: bool = False) -> None:
        """A run stops: what it logged so far is written, status.json says why (where the disk has room
        for it: after a full disk, the newest checkpoint and the files written before it stand)."""
        if flush and not isinstance(e, DiskFullError):
            try:
                r.out.metrics.flush()
            except Exception:
                pass
        r.out.close(self.step)
        try:
            write_status(
                r.run_dir, status="failed", error=f"{type(e).__name__}: {e}", env_step=self.step, total_steps=r.run_cfg.train.total_steps
            )
        except OSError as written:
            if not is_disk_full(written):
                raise
        r.result = r.out.result
        r.result.error = e
        log_traceback(r.run_dir, e)
        if self.grouped:
            log.error("%s failed at env step %d and leaves the group: %s", r.label, self.step, e)

    def _guard(self, r: TrainingRun, group: Group | None, work) -> bool:
        """Run one run's bookkeeping; an ordinary exception fails that run alone (it leaves the group)."""
        try:
            work()
            return True
        except Exception as e:
            if is_disk_full(e):  # the disk is every run's: all of them stop (_train_guarded)
                raise self._disk_full(r, e) from None
            self._fail(r, e)
            if group is not None and r.member in group.members:
                group.remove(r.member)
            return False

    def _train(self, live: list[TrainingRun], group: Group, stop: StopRequest) -> None:
        train, every_s = live[0].run_cfg.train, live[0].run_cfg.log.progress_every_s
        start = time.perf_counter()
        for r in live:
            r.out.t_tick, r.out.steps_at_tick = start, r.out.first_step
            r.out.measured = rates.Measured(rates.kind(r.cfg, len(live)), start, r.out.first_step, train.start_steps)
        next_tick, learns_from = start + every_s, train.start_steps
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
            now = time.perf_counter()  # per step: tens of nanoseconds
            if done == learns_from:
                for r in live:
                    r.out.measured.learning_began(now, done)
            if now >= next_tick:
                next_tick = now + every_s
                live[:] = [r for r in live if self._guard(r, group, lambda r=r, done=done, now=now: self._tick(r, done, now))]
            if any(self._checkpoint_due(r, done) for r in live) or stop.requested:
                for r in list(live):
                    if not self._guard(r, group, lambda r=r, done=done: self._checkpoint(r, done)):
                        live.remove(r)
                if stop.requested:
                    where = live[0].run_dir if not self.grouped else live[0].run_dir.parent
                    raise Preempted(
                        f"stopped by {stop.name} after env step {done} with a checkpoint there; "
                        f"to continue, run the same command again or: klperbench resume={where}",
                        stop.signum,
                        step=done,
                    )

    @staticmethod
    def _divergence(r: TrainingRun, message: str) -> DivergenceError:
        """The error of a NaN action: the first bad loss, if one came before it, else the action."""
        try:
            r.out.metrics.flush()
        except DivergenceError as e:
            return e
        return DivergenceError(message)

    def _after_step(self, r: TrainingRun, done: int, res) -> None:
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

    def _evaluate(self, r: TrainingRun, done: int) -> None:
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

    def _flush(self, r: TrainingRun, done: int) -> None:
        """Recording, progress and status.json brought up to date; the time checkpoint clock read."""
        out, now = r.out, time.perf_counter()
        sps = (done - out.steps_at_flush) / max(now - out.t_flush, 1e-9)
        out.metrics.record(done, {"perf/steps_per_second": sps})
        out.metrics.flush()
        faults.disk_full("recording", done, out.sink.path)  # tests: the disk fills as the recording is written
        check_space(r.run_dir)  # the recording's writer says nothing when the disk is full
        self._running_status(r, done, sps)
        k = self.members_now
        out.progress.update(done, sps, group=(k, k * sps) if k > 1 else None, line=done >= r.run_cfg.train.total_steps)
        out.t_flush, out.steps_at_flush = now, done
        every_s = r.run_cfg.train.checkpoint_every_minutes * 60.0
        out.checkpoint_time_due = every_s > 0 and now - out.t_checkpoint >= every_s  # read per flush, not per step

    def _running_status(self, r: TrainingRun, done: int, sps: float) -> None:
        k = self.members_now
        write_status(
            r.run_dir,
            status="running",
            env_step=done,
            total_steps=r.run_cfg.train.total_steps,
            steps_per_second=sps,
            group_steps_per_second=k * sps,
            members_together=k,
            last_eval=last_eval(r.out.result.evaluations),
            resumed_from=r.out.result.resumed_from,
        )

    def _tick(self, r: TrainingRun, done: int, now: float) -> None:
        """Every log.progress_every_s seconds of the loop, whatever the flush cadence: the progress line
        (steps/s and time left), status.json (what a sweep's progress line adds up), this machine's rate."""
        out = r.out
        sps = (done - out.steps_at_tick) / max(now - out.t_tick, 1e-9)
        k = self.members_now
        out.progress.update(done, sps, group=(k, k * sps) if k > 1 else None, line=True)
        self._running_status(r, done, sps)
        out.measured.tick(now, done)
        out.t_tick, out.steps_at_tick = now, done

    @staticmethod
    def _checkpoint_due(r: TrainingRun, done: int) -> bool:
        every = r.run_cfg.train.checkpoint_every
        return (every > 0 and done % every == 0) or r.out.checkpoint_time_due

    def _checkpoint(self, r: TrainingRun, done: int) -> None:
        out = r.out
        out.checkpoint_time_due = False
        out.metrics.flush()
        state = r.state_dict(done)
        written = checkpoint.save(r.run_dir, state, done, keep=r.run_cfg.train.checkpoint_keep)
        del state
        out.t_checkpoint = time.perf_counter()
        log.info("%s: checkpoint at env step %d (%.1f MB, %.2f s)", r.label, done, written["bytes"] / 1e6, written["seconds_to_write"])

    def _finish(self, r: TrainingRun) -> RunResult:
        out = r.out
        out.close()
        result, total = out.result, r.run_cfg.train.total_steps
        result.steps_per_second = (total - out.first_step) / max(time.perf_counter() - out.t_start, 1e-9)
        write_status(
            r.run_dir,
            status="finished",
            env_step=total,
            total_steps=total,
            final_return=final_return([e["return_mean"] for e in result.evaluations]),
            final_return_steps=[e["env_step"] for e in result.evaluations[-FINAL_WINDOW:]],
            last_eval=last_eval(result.evaluations),
            steps_per_second=result.steps_per_second,
            torch_threads=torch.get_num_threads(),
            group_steps_per_second=result.steps_per_second * self.members_now,  # the members training at the end
            recording=str(result.recording),
            resumed_from=result.resumed_from,
            members_together=len(self.runs),
        )
        if out.measured is not None:
            out.measured.finish(time.perf_counter(), total)
        shutil.rmtree(checkpoint.checkpoint_dir(r.run_dir), ignore_errors=True)  # only a run in progress needs them
        return result


class TrainingFailure(KlperbenchError):
    """A run stopped by an exception that is not one of klperbench's (a plugin's bug, or ours): one line
    naming the run, the step, the error, where it was raised and the run's plugins; the traceback is in
    the run's log. Exit status 1, as for any failure that is not bad input."""

    exit_code = 1

    def __init__(self, run_dir: Path, what: str, e: BaseException, plugins: str = ""):
        where = traceback.extract_tb(e.__traceback__)[-1] if e.__traceback__ else None
        raised = f", raised in {where.name} ({where.filename}:{where.lineno})" if where else ""
        super().__init__(f"{what}: {type(e).__name__}: {e}{raised}{plugins}; the traceback is in {Path(run_dir) / LOG}")

    @classmethod
    def of(cls, run: TrainingRun, e: BaseException) -> TrainingFailure:
        step = (read_status(run.run_dir) or {}).get("env_step", "?")
        versions = run.code_versions
        return cls(run.run_dir, f"{run.label} stopped at env step {step}", e, f"; buffer {versions['strategy']}, agent {versions['agent']}")


def refused(run_dir: Path, e: BaseException, why: str, grouped: bool = True) -> RunResult:
    """A run of a group that fails alone before it trains: status.json says so (a finished run's
    stays as it is), one log line, the traceback in its log where the error is not one of ours."""
    status = (read_status(run_dir) or {}).get("status")
    if status != "finished" and not isinstance(e, RunDirBusy):
        write_status(run_dir, status="failed", error=f"{type(e).__name__}: {e}")
    log_traceback(run_dir, e)
    if grouped:
        log.error("%s %s and leaves its group: %s: %s", run_dir.name, why, type(e).__name__, e)
    return RunResult(run_dir, run_dir / RECORDING, error=e)


def log_traceback(run_dir: Path, e: BaseException) -> None:
    """Append the traceback of a bug (not a KlperbenchError, which says all in its message) to the
    run's klperbench.log, where the one line on the terminal points."""
    if isinstance(e, KlperbenchError):
        return
    try:
        with open(Path(run_dir) / LOG, "a") as f:
            f.write("".join(traceback.format_exception(e)))
    except OSError:
        pass


def run(cfg: DictConfig, run_dir: str | Path) -> RunResult:
    """Train one agent with one replay strategy; every file goes into `run_dir`."""
    return Trainer(cfg, run_dir).run()


def run_group(jobs: list[tuple[DictConfig, str | Path]]) -> list[RunResult]:
    """Train K runs of one task and agent config together; each run's files go into its own directory."""
    return Trainer.group(jobs).run_all()
