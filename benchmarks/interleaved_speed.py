"""KLPER/uniform and PER/uniform, measured interleaved: every arm's run trains in this process, in turn.

    python benchmarks/interleaved_speed.py [--env hopper] [--steps 3000] [--start 1000] [--slice 50]
                                           [--precision fp32] [--arms uniform,per,klper,klper:scoring_precision=bf16]
                                           [--members 1] [--processes [--threads 2]]

On a shared machine the speed of whole runs drifts by 10-30% from one run to the next, which hides a
ratio such as KLPER/uniform between runs made back to back. Here every arm is a whole klperbench run
(Trainer, its recording, metrics and diagnostics, as a user's run) in its own thread, and the threads
take turns: arm 1 trains `--slice` env steps, then arm 2 the same steps, and so on, only one of them
working at any time. Each arm's figure is its training-phase env steps per second summed over its
slices (the random warm-up, the first 100 training steps and the slice holding the final evaluation
left out), so drift falls on every arm alike; the spread of the ratio over the rounds of slices is
printed with it. An arm is `strategy[:override;...]`, e.g. `klper:scoring_precision=bf16`.

The arm `klper_pass_only[:override;...]` is a bound, not a strategy: KLPER's candidates and scoring
pass as they are, then the first candidate, with no KL scores and no choice (`first_candidate`). Its
ratio is what KLPER/uniform would be if choosing cost nothing, so it says how much of KLPER's cost
is the actor pass over its N x b states, which no change to the choosing can remove.

`--members K` makes every arm an ensemble of K members (seeds 0..K-1, one group, as the ensemble
launcher trains a sweep's jobs): the ratio is then what a strategy costs as a member of a group, where
the update is batched over the members and each KLPER member still scores its own candidates.

`--processes` runs every arm in its own process instead, with the same turns passed over pipes: a
check that sharing one process (its heap, its GIL, one OpenMP team per thread) does not bias the
figure, and the mode in which `--threads` above 1 is allowed. In threads, 1 torch thread only: each
Python thread gets its own OpenMP team, and with 2 torch threads the waiting arms' teams spin on the
cores (measured: uniform at 57 steps/s instead of about 140).
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch

PASS_ONLY = "klper_pass_only"  # the bound arm (module doc)


def first_candidate(strategy, proposal, actions, ctx):
    """`choose` of the klper_pass_only arm: candidate 0 of KLPER's N, taken without scoring any.
    The policy's actions on its b rows go to the loop as KLPER's do, for the trained-batch diagnostic."""
    from klperbench.replay.base import Batch

    p = proposal.payload
    b, idx, stored = p["b"], p["idx"], p["stored_actions"]
    data = strategy.storage.get(idx[:b], obs=proposal.states[:b], action=stored[:b])
    return Batch(indices=idx[:b], info={}, data=data, policy_actions=actions[:b].clone())


def trainer_for(cfgs: list, run_dir: Path, pass_only: bool):
    """A klperbench Trainer for one arm: one run, or a group of its members (one config each, trained
    together as the ensemble launcher does); for the bound arm, each KLPER strategy chooses `first_candidate`."""
    from functools import partial

    from klperbench.run.train import Trainer

    dirs = [run_dir] if len(cfgs) == 1 else [run_dir / f"member{k}" for k in range(len(cfgs))]
    trainer = Trainer.group(list(zip(cfgs, dirs)))  # sets this thread's subnormal flush
    if pass_only:
        for run in trainer.runs:
            run.member.strategy.choose = partial(first_candidate, run.member.strategy)
    return trainer


def train_arm(trainer) -> None:
    """Train the arm's runs; the first run's error, if one failed, is raised (the arm has failed)."""
    errors = [r.error for r in trainer.run_all() if r.error is not None]
    if errors:
        raise errors[0]


def arm_overrides(spec: str, args) -> tuple[list[list[str]], bool]:
    """The klperbench overrides of each member of the arm `strategy[:override,...]` (`args.members` of
    them, seeds 0, 1, ...), and whether it is the bound arm."""
    strategy, _, extra = spec.partition(":")
    pass_only = strategy == PASS_ONLY
    common = [
        f"env={args.env}",
        f"buffer={'klper' if pass_only else strategy}",
        f"train.total_steps={args.start + args.steps}",
        f"train.start_steps={args.start}",
        f"train.eval_every={args.start + args.steps}",
        "train.eval_episodes=1",
        "log.progress=none",
        f"threads={args.threads}",
        f"precision={args.precision}",
        *[o for o in extra.split(",") if o],
    ]
    return [[*common, f"seed={k}"] for k in range(args.members)], pass_only


class Turns:
    """Arms take turns in a fixed cycle; an arm that finished is skipped."""

    def __init__(self, n: int):
        self.n, self.turn, self.finished = n, 0, set()
        self.cv = threading.Condition()

    def wait(self, i: int) -> None:
        with self.cv:
            self.cv.wait_for(lambda: self.turn == i)

    def pass_on(self, i: int, finished: bool = False) -> None:
        with self.cv:
            if finished:
                self.finished.add(i)
            nxt = next((j % self.n for j in range(i + 1, i + 1 + self.n) if j % self.n not in self.finished), None)
            self.turn = nxt if nxt is not None else -1
            self.cv.notify_all()


class Arm:
    """One klperbench run in its own thread; `slices` collects (first step, steps, seconds) per turn."""

    def __init__(self, index: int, spec: str, args, turns: Turns, workdir: Path):
        self.index, self.name, self.turns = index, spec, turns
        self.overrides, self.pass_only = arm_overrides(spec, args)
        from configs import checked_compose

        # here, in the main thread (Hydra's compose is not thread-safe); a bad arm ends the benchmark here
        self.cfgs = [checked_compose(o, f"--arms {spec}") for o in self.overrides]
        self.run_dir = workdir / f"arm{index}"
        self.slices: list[tuple[int, int, float]] = []
        self.error: BaseException | None = None
        self.began, self.began_at = 0.0, 0

    def start_turn(self, step: int) -> None:
        self.turns.wait(self.index)
        self.began, self.began_at = time.perf_counter(), step

    def end_turn(self, step: int, finished: bool = False) -> None:
        self.slices.append((self.began_at, step - self.began_at, time.perf_counter() - self.began))
        self.turns.pass_on(self.index, finished)

    def main(self) -> None:
        trainer = None
        try:
            trainer = trainer_for(self.cfgs, self.run_dir, self.pass_only)
        except BaseException as e:  # reported by main(); the other arms go on
            self.error = e
        self.start_turn(0)  # a failed arm too waits for its turn before it hands it on
        try:
            if trainer is not None:
                train_arm(trainer)
        except BaseException as e:
            self.error = e
        finally:
            self.end_turn(self.began_at, finished=True)


def step_hook(arms: dict, slice_steps: int, original):
    """faults.point, which the loop calls after every env step, with each arm's turn handed on there."""

    def point(name: str, step: int) -> None:
        original(name, step)
        arm = arms.get(threading.current_thread().name)
        if arm is not None and name == "step" and step % slice_steps == 0:
            arm.end_turn(step)
            arm.start_turn(step)

    return point


def arm_process(overrides: list[list[str]], pass_only: bool, run_dir: Path, slice_steps: int, threads: int, conn) -> None:
    """--processes: one arm's run in this child process. Each turn starts when the parent sends on
    `conn` and ends with (kind, first step, steps, seconds, error): kind "slice", or "done" for the
    last, whose error is the run's exception as text (None for the others and a run that finished)."""
    from klperbench import faults
    from klperbench.cli.compose import compose

    torch.set_num_threads(threads)
    began = [0.0, 0]

    def start_turn(step: int) -> None:
        conn.recv()
        began[:] = [time.perf_counter(), step]

    def end_turn(kind: str, step: int, error: str | None = None) -> None:
        conn.send((kind, began[1], step - began[1], time.perf_counter() - began[0], error))

    original, error, trainer = faults.point, None, None

    def point(name: str, step: int) -> None:
        original(name, step)
        if name == "step" and step % slice_steps == 0:
            end_turn("slice", step)
            start_turn(step)

    faults.point = point
    try:
        trainer = trainer_for([compose(o) for o in overrides], run_dir, pass_only)
    except BaseException as e:
        error = e
    start_turn(0)  # a failed arm too waits for its turn before it hands it on
    try:
        if trainer is not None:
            train_arm(trainer)
    except BaseException as e:
        error = e
    end_turn("done", began[1], None if error is None else repr(error))


def run_in_processes(arms: list[Arm], slice_steps: int, threads: int) -> None:
    """Every arm in its own process, one working at a time, turns in a fixed cycle (`arm_process`)."""
    ctx = multiprocessing.get_context("spawn")
    live = []
    for a in arms:
        mine, theirs = ctx.Pipe()
        proc = ctx.Process(target=arm_process, args=(a.overrides, a.pass_only, a.run_dir, slice_steps, threads, theirs), daemon=True)
        proc.start()
        live.append((a, mine, proc))
    while live:
        for link in list(live):
            a, conn, proc = link
            try:
                conn.send("go")
                kind, at, steps, seconds, error = conn.recv()
            except (EOFError, OSError) as e:  # the process died (a signal, the OOM killer)
                kind, steps, error = "done", 0, f"the arm's process ended without its result ({e!r})"
            if steps > 0:
                a.slices.append((at, steps, seconds))
            if kind == "done":
                if error is not None:
                    a.error = RuntimeError(error)
                live.remove(link)
                proc.join()


def rate(slices, lo: int, hi: int) -> tuple[float, dict[int, float]]:
    """Steps per second over the slices that start at or after `lo` and end before `hi`, and per slice."""
    kept = {at: (n, s) for at, n, s in slices if at >= lo and at + n < hi and n > 0}
    total = sum(n for n, _ in kept.values()) / sum(s for _, s in kept.values())
    return total, {at: n / s for at, (n, s) in kept.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--start", type=int, default=1000)
    p.add_argument("--slice", type=int, default=50, help="env steps an arm trains per turn")
    p.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    p.add_argument(
        "--arms",
        default="uniform,per,klper,klper:scoring_precision=bf16",
        help="comma-separated strategy[:override;...] (the first is the baseline); "
        f"{PASS_ONLY}[:override;...] is KLPER with its choosing free (a bound); "
        "an arm with scoring_precision=bf16 is skipped where the CPU has no bf16",
    )
    p.add_argument("--members", type=int, default=1, help="every arm an ensemble of this many members (seeds 0, 1, ...; one group)")
    p.add_argument("--processes", action="store_true", help="every arm in its own process (default: threads)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per arm (above 1 with --processes only)")
    args = p.parse_args()
    if args.threads < 1 or (args.threads > 1 and not args.processes):
        p.error(
            f"--threads must be >= 1, and above 1 only with --processes (in threads the waiting arms' OpenMP "
            f"teams spin on the cores); got --threads {args.threads}"
        )
    if args.members < 1:
        p.error(f"--members must be >= 1 (the members of each arm's group), got {args.members}")
    if args.slice < 1 or args.steps < 100 + 2 * args.slice:
        p.error(
            f"--slice must be >= 1 and --steps >= 100 + 2 * --slice (the first 100 training steps and the "
            f"last slice are left out); got --slice {args.slice}, --steps {args.steps}"
        )
    sys.path.insert(0, str(Path(__file__).parent))
    from machine import cpu_model

    from klperbench import faults
    from klperbench.hardware import cpu_has_bf16

    specs = [s.replace(";", ",") for s in args.arms.split(",") if s]
    if not cpu_has_bf16():
        if args.precision == "bf16":
            sys.exit("--precision bf16: this CPU has no bf16 instructions")
        specs = [s for s in specs if "bf16" not in s]
    torch.set_num_threads(args.threads)
    turns = Turns(len(specs))
    with tempfile.TemporaryDirectory() as d:
        arms = [Arm(i, s, args, turns, Path(d)) for i, s in enumerate(specs)]
        for a in arms:  # an arm listed twice (an A/A check of the method) keeps its own row
            if specs.count(a.name) > 1:
                a.name = f"{a.name} #{specs[: a.index + 1].count(a.name)}"
        if args.processes:
            run_in_processes(arms, args.slice, args.threads)
        else:
            threads = [threading.Thread(target=a.main, name=f"arm{a.index}") for a in arms]
            faults.point = step_hook({t.name: a for t, a in zip(threads, arms)}, args.slice, faults.point)
            for t in threads:
                t.start()
            for t in threads:
                t.join()
    failed = [a for a in arms if a.error is not None]
    for a in failed:
        print(f"arm {a.name}: failed: {a.error!r}")
    if failed:
        sys.exit(1)
    lo, hi = args.start + 100, args.start + args.steps
    figures = {a.name: rate(a.slices, lo, hi) for a in arms}
    base_name = arms[0].name
    base, base_slices = figures[base_name]
    print(
        f"CPU: {cpu_model()}; {args.env}, {args.start} random + {args.steps} training steps, precision={args.precision}, "
        f"{args.threads} thread(s), arms interleaved every {args.slice} env steps in "
        f"{'processes' if args.processes else 'threads'}"
        + (f"; every arm a group of {args.members} members (seeds 0-{args.members - 1})" if args.members > 1 else "")
    )
    unit = "training steps/s" if args.members == 1 else "training env steps/s, all members"
    print(f"| arm | {unit} | vs {base_name} | per-round ratio, 10th-90th percentile |")
    print("|---|---|---|---|")
    for name, (value, per_slice) in figures.items():
        ratios = [per_slice[at] / base_slices[at] for at in per_slice if at in base_slices]
        lo_q, hi_q = np.percentile(ratios, [10, 90]) if ratios else (float("nan"),) * 2
        print(
            f"| {name} | {value * args.members:.1f} | {value / base:.3f}x | "
            f"{lo_q:.2f}-{hi_q:.2f} (median {statistics.median(ratios):.2f}) |"
        )


if __name__ == "__main__":
    main()
