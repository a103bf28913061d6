"""One training run: the loop where environment, storage, strategy, agent and logger meet.

    obs --agent.explore--> action --env.step--> storage.add --> strategy.on_add
    strategy.sample(b, ctx) --> Batch(indices, weights) --> agent.update(storage.get(indices), weights)
    strategy.update(indices, td_error); metrics --> MetricBuffer --> recording.rrd
    every train.eval_every steps: deterministic actor on a separately seeded env --> eval.csv + .rrd

A strategy never reaches into the agent and the agent never into the storage; they meet only here.
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from klperbench import __version__, checkpoint, faults, registry
from klperbench.agents.base import ActionSpec
from klperbench.envs import make_env, random_state, set_random_state
from klperbench.errors import ConfigError, DivergenceError
from klperbench.validation import check_numbers, resolve_device
from klperbench.files import write_text_atomic
from klperbench.logging.metrics import MetricBuffer
from klperbench.logging.progress import Progress
from klperbench.logging.rerun_sink import RerunSink, default_blueprint, recording_id
from klperbench.logging.table import EvalTable, read_eval_table
from klperbench.preemption import Preempted, StopRequest
from klperbench.replay.base import SampleContext
from klperbench.replay.kl import isotropic_variance, kl_score
from klperbench.replay.storage import Storage

log = logging.getLogger("klperbench")

RECORDING = "recording.rrd"
EVAL_TABLE = "eval.csv"
STATUS = "status.json"
CONFIG = "config.yaml"  # the resolved config, written when a run starts


@dataclass
class RunResult:
    run_dir: Path
    recording: Path
    evaluations: list[dict] = field(default_factory=list)
    steps_per_second: float = 0.0
    already_finished: bool = False  # run_dir held a finished run of this config; nothing was trained
    resumed_from: int | None = None  # the checkpoint's env step, if this run continued one


def derived_seeds(seed: int, n: int) -> list[int]:
    """Independent 63-bit seeds for the run's generators, all derived from the run seed."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n, dtype=np.uint64) >> np.uint64(1)]


def write_status(run_dir: Path, **fields) -> None:
    """status.json, replaced atomically: {'status': 'running' | 'finished' | 'failed', ...}."""
    write_text_atomic(run_dir / STATUS, json.dumps(fields, indent=2))


def evaluate(agent, env, episodes: int, seed: int, device: torch.device) -> dict:
    """Mean, spread and length of `episodes` returns of the deterministic actor.

    The evaluation env is reseeded with the same seed at every evaluation, so each evaluation starts
    from the same initial states and the curve's changes come from the policy alone.
    """
    returns, lengths, successes = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, total, n, info = False, 0.0, 0, {}
        while not done:
            o = torch.as_tensor(obs, dtype=torch.float32, device=device).unsqueeze(0)
            action = agent.act(o)[0].cpu().numpy()
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            n += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(n)
        if "is_success" in info:
            successes.append(float(info["is_success"]))
    r = np.asarray(returns, dtype=np.float64)
    return {
        "return_mean": float(r.mean()),
        "return_std": float(r.std()),
        "return_min": float(r.min()),
        "return_max": float(r.max()),
        "episodes": episodes,
        "length_mean": float(np.mean(lengths)),
        # the success at each episode's last step, for tasks that report info["is_success"]
        "success_rate": float(np.mean(successes)) if successes else None,
    }


@dataclass
class Episode:
    """The training episode in progress, as a checkpoint needs it (see `Trainer._restore_env`)."""

    obs: np.ndarray
    start_rng: dict | None = None  # the env's generators just before the reset that began it; None: reset(seed)
    actions: list = field(default_factory=list)
    episode_return: float = 0.0
    length: int = 0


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
        self.device = device = resolve_device(cfg.device)
        agent_cls = registry.get("agents", cfg.agent.name)
        strategy_cls = registry.get("strategies", cfg.buffer.name)
        agent_cls.check_config(cfg.agent)
        strategy_cls.check_config(cfg.buffer)
        entries = registry.discover()
        self.code_versions = {
            "agent": f"{cfg.agent.name} from {entries['agents'][cfg.agent.name].distribution}",
            "strategy": f"{cfg.buffer.name} from {entries['strategies'][cfg.buffer.name].distribution}",
        }
        if cfg.threads is not None:
            torch.set_num_threads(int(cfg.threads))
        torch.use_deterministic_algorithms(bool(cfg.deterministic), warn_only=True)

        self.seed = seed = int(cfg.seed)
        s_env, s_actions, s_agent, s_strategy, s_torch = derived_seeds(seed, 5)
        self.env_seed, self.eval_seed = s_env % 2**31, (s_env + 1) % 2**31
        self.env = make_env(cfg.env, seed=self.env_seed)
        self.eval_env = make_env(cfg.env, seed=self.eval_seed)
        self.obs_dim = int(np.prod(self.env.observation_space.shape))
        low = torch.as_tensor(self.env.action_space.low, dtype=torch.float32)
        high = torch.as_tensor(self.env.action_space.high, dtype=torch.float32)
        self.action_dim = low.shape[0]

        torch.manual_seed(s_torch)  # network initialisation
        self.agent = agent_cls(cfg.agent, self.obs_dim, ActionSpec(low, high), device, torch.Generator(device).manual_seed(s_agent))
        self.storage = Storage(int(cfg.buffer.capacity), self.obs_dim, self.action_dim, device)
        self.strategy = strategy_cls(cfg.buffer, self.storage, torch.Generator(device).manual_seed(s_strategy), seed)
        self.action_rng = np.random.default_rng(s_actions)
        self.diag_var = isotropic_variance(float(cfg.log.kl_sigma), self.action_dim, device)
        self.label = f"{cfg.agent.name}/{cfg.buffer.name}/{cfg.env.name}/seed{seed}"
        self.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)

    def close_envs(self) -> None:
        self.env.close()
        self.eval_env.close()

    # -- checkpoint state ---------------------------------------------------------------------------
    def state_dict(self, step: int, episode: Episode, evaluations: list[dict], metrics: MetricBuffer, rec_id: str, rec_rows: int) -> dict:
        """Everything the rest of the run depends on, after env step `step` (see checkpoint.py)."""
        np_name, np_keys, np_pos, np_gauss, np_cached = np.random.get_state()
        return {
            "format": checkpoint.FORMAT,
            "klperbench_version": __version__,
            "code_versions": self.code_versions,
            "config_yaml": self.config_yaml,
            "env_step": step,
            "agent": self.agent.state_dict(),
            "storage": self.storage.state_dict(),
            "strategy": self.strategy.state_dict(),
            "rng": {
                "actions": self.action_rng.bit_generator.state,
                "torch": torch.get_rng_state(),
                "numpy": [str(np_name), [int(k) for k in np_keys], int(np_pos), int(np_gauss), float(np_cached)],
                "python": random.getstate(),
            },
            "episode": {
                "obs": torch.from_numpy(np.array(episode.obs, dtype=np.float32)),
                "start_rng": episode.start_rng,
                "actions": torch.from_numpy(np.array(episode.actions, dtype=np.float32).reshape(len(episode.actions), self.action_dim)),
                "return": episode.episode_return,
                "length": episode.length,
            },
            "evaluations": [dict(e) for e in evaluations],
            "metrics": metrics.pending(),
            "recording": {"id": rec_id, "rows": rec_rows},
        }

    def load_state_dict(self, state: dict) -> Episode:
        """Restore the parts from a checkpoint; returns the episode in progress, its env restored."""
        self.agent.load_state_dict(state["agent"])
        self.storage.load_state_dict(state["storage"])
        self.strategy.load_state_dict(state["strategy"])
        rng = state["rng"]
        self.action_rng.bit_generator.state = rng["actions"]
        torch.set_rng_state(rng["torch"])
        name, keys, pos, gauss, cached = rng["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, gauss, cached))
        random.setstate(rng["python"])
        ep = state["episode"]
        episode = Episode(ep["obs"].numpy(), ep["start_rng"], list(ep["actions"].numpy()), float(ep["return"]), int(ep["length"]))
        self._restore_env(episode, int(state["env_step"]))
        return episode

    def _restore_env(self, episode: Episode, step: int) -> None:
        """Bring the training env to where it was at the checkpoint without pickling a simulator.

        The env's generators were saved just before the reset that began the current episode, and the
        episode's actions since; resetting with those generators and replaying the actions gives the
        same simulator state (MuJoCo, Box2D and dm-control step deterministically), which is checked
        against the observation the checkpoint holds.
        """
        obs, _ = self.env.reset(seed=self.env_seed)
        if episode.start_rng is not None:
            set_random_state(self.env, episode.start_rng)
            obs, _ = self.env.reset()
        for action in episode.actions:
            obs = self.env.step(action)[0]
        if not np.array_equal(np.asarray(obs, dtype=np.float32), episode.obs):
            raise checkpoint.CheckpointError(
                f"replaying the {len(episode.actions)} actions of the episode in progress at step {step} did not "
                f"reproduce its observation: env {self.cfg.env.name!r} is not deterministic given its seed, so this "
                "run cannot be resumed exactly; delete its checkpoints/ to start over"
            )

    def _finished_result(self) -> RunResult | None:
        """The result of a run that already finished in run_dir (None if it did not)."""
        status = finished_status(self.run_dir, self.config_yaml)
        if status is None:
            return None
        return RunResult(self.run_dir, self.run_dir / RECORDING, read_eval_table(self.run_dir / EVAL_TABLE),
                         float(status.get("steps_per_second", 0.0)), already_finished=True)

    # -- the loop -------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        with RunLock(self.run_dir):
            try:
                done = self._finished_result()
                if done is not None:
                    log.info("%s already finished in %s; not training again", self.label, self.run_dir)
                    return done
                return self._run()
            finally:
                self.close_envs()

    def _run(self) -> RunResult:
        cfg, run_dir, device = self.cfg, self.run_dir, self.device
        env, agent, storage, strategy = self.env, self.agent, self.storage, self.strategy
        t, total_steps, start_steps = cfg.train, int(cfg.train.total_steps), int(cfg.train.start_steps)
        batch_size = int(cfg.agent.batch_size)
        diag_var = self.diag_var
        faults.configure(run_dir, self.seed)

        loaded = checkpoint.load(run_dir)
        blueprint = default_blueprint(getattr(type(strategy), "views", lambda: [])())
        result = RunResult(run_dir, run_dir / RECORDING)
        if loaded is None:
            first_step = 0
            rec_id = recording_id(run_dir, self.config_yaml)
            sink = RerunSink(run_dir / RECORDING, rec_id, self.label, blueprint)
            obs, _ = env.reset(seed=self.env_seed)
            episode = Episode(np.array(obs, dtype=np.float32))
            write_text_atomic(run_dir / CONFIG, self.config_yaml)
        else:
            state, info = loaded
            checkpoint.check_compatible(state, self.config_yaml, self.code_versions, run_dir)
            first_step = int(state["env_step"])
            episode = self.load_state_dict(state)
            rec_id = state["recording"]["id"]
            sink = RerunSink.resumed(run_dir / RECORDING, rec_id, self.label, blueprint, int(state["recording"]["rows"]), first_step)
            result.evaluations = [dict(e) for e in state["evaluations"]]
            log.info("%s: resuming from the checkpoint at env step %d (%s)", self.label, first_step, info["file"])
            result.resumed_from = first_step
        metrics = MetricBuffer(sink, int(cfg.log.histogram_every), int(cfg.log.histogram_bins))
        if loaded is not None:
            metrics.restore_pending(state["metrics"], device)
            del state, loaded  # the storage copy in the checkpoint dict is no longer needed
        table = EvalTable(run_dir / EVAL_TABLE, result.evaluations)
        progress = Progress(total_steps, cfg.log.progress, float(cfg.log.progress_every_s), self.label, start=first_step)
        if result.evaluations:
            progress.last_return = result.evaluations[-1]["return_mean"]
        write_status(run_dir, status="running", env_step=first_step, total_steps=total_steps, resumed_from=result.resumed_from)

        obs_host = torch.zeros(self.obs_dim, dtype=torch.float32)
        obs_host_np = obs_host.numpy()
        obs = episode.obs
        flush_every = int(cfg.log.flush_every)
        ckpt_every, ckpt_every_s = int(t.checkpoint_every), float(t.checkpoint_every_minutes) * 60.0
        t_start = t_flush = t_checkpoint = time.perf_counter()
        steps_at_flush = first_step
        step = first_step
        time_due = False
        stop = StopRequest()
        try:
            with stop:
                for step in range(first_step, total_steps):
                    # -- act ------------------------------------------------------------------------
                    if step < start_steps:
                        action = self.action_rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
                    else:
                        obs_host_np[:] = obs
                        action = agent.explore(obs_host.to(device, non_blocking=True)).cpu().numpy()
                        if not np.isfinite(action).all():  # stop before a NaN action reaches the simulator
                            metrics.flush()  # raises DivergenceError naming the first bad loss, if one is
                            raise DivergenceError(f"training diverged: the actor's action became NaN or inf at env step {step}")
                    next_obs, reward, terminated, truncated, info = env.step(action)
                    # Only `terminated` ends bootstrapping; a time-limit cut (`truncated`) is stored as
                    # non-terminal with its true next observation.
                    index = storage.add(obs, action, float(reward), next_obs, bool(terminated))
                    strategy.on_add(index)
                    episode.actions.append(action)
                    episode.episode_return += float(reward)
                    episode.length += 1
                    if terminated or truncated:
                        ended = {"train/episode_return": episode.episode_return, "train/episode_length": episode.length}
                        if "is_success" in info:
                            ended["train/episode_success"] = float(info["is_success"])
                        metrics.record(step + 1, ended)
                        start_rng = random_state(env)
                        obs, _ = env.reset()
                        episode = Episode(obs, start_rng)
                    else:
                        obs = next_obs

                    # -- learn ----------------------------------------------------------------------
                    if step >= start_steps and len(storage) >= 2:
                        storage.flush()
                        ctx = SampleContext(agent.act, agent.exploration_std, diag_var, step, total_steps)
                        batch = strategy.sample(batch_size, ctx)
                        data = storage.get(batch.indices)
                        kl = batch.kl
                        if kl is None:  # scored with the actor before the update, as KLPER scores its candidates
                            with torch.no_grad():
                                kl = kl_score((agent.act(data.obs) - data.action).unsqueeze(0), diag_var)[0]
                        update = agent.update(data, batch.weights)
                        strategy.update(batch.indices, update.td_error)
                        values = dict(update.metrics)
                        values["kl/trained_batch"] = kl
                        for name, v in batch.info.items():
                            if v.ndim == 0:
                                values[name] = v
                        metrics.record(step + 1, values)
                        candidates = batch.info.get("klper/candidate_kl")
                        if candidates is not None:
                            metrics.record_candidates(step + 1, candidates)

                    # -- evaluate, flush, checkpoint ------------------------------------------------
                    done_steps = step + 1
                    if done_steps % t.eval_every == 0 or done_steps == total_steps:
                        row = {"env_step": done_steps, **evaluate(agent, self.eval_env, int(t.eval_episodes), self.eval_seed, device)}
                        metrics.flush()
                        result.evaluations.append(row)
                        table.append(row)
                        for key in ("return_mean", "return_std", "return_min", "return_max", "success_rate"):
                            if row[key] is not None:
                                name = "eval/return" if key == "return_mean" else f"eval/{key}"
                                sink.scalars(name, np.array([done_steps]), np.array([row[key]]))
                        progress.last_return = row["return_mean"]
                    if done_steps % flush_every == 0 or done_steps == total_steps:
                        now = time.perf_counter()
                        sps = (done_steps - steps_at_flush) / max(now - t_flush, 1e-9)
                        metrics.record(done_steps, {"perf/steps_per_second": sps})
                        metrics.flush()
                        progress.update(done_steps, sps)
                        write_status(run_dir, status="running", env_step=done_steps, total_steps=total_steps,
                                     steps_per_second=sps, last_eval=_last_eval(result.evaluations),
                                     resumed_from=result.resumed_from)
                        t_flush, steps_at_flush = now, done_steps
                        time_due = ckpt_every_s > 0 and now - t_checkpoint >= ckpt_every_s  # checked per flush, not per step
                    faults.point("step", done_steps)
                    if done_steps == total_steps:
                        break
                    if (ckpt_every > 0 and done_steps % ckpt_every == 0) or time_due or stop.requested:
                        episode.obs = obs
                        time_due = False
                        metrics.flush()
                        rec_rows = sink.flush()
                        state = self.state_dict(done_steps, episode, result.evaluations, metrics, rec_id, rec_rows)
                        written = checkpoint.save(run_dir, state, done_steps, keep=int(t.checkpoint_keep))
                        del state
                        t_checkpoint = time.perf_counter()
                        log.info("%s: checkpoint at env step %d (%.1f MB, %.2f s)", self.label, done_steps,
                                 written["bytes"] / 1e6, written["seconds_to_write"])
                        if stop.requested:
                            raise Preempted(
                                f"stopped by {stop.name} after env step {done_steps} with a checkpoint there; "
                                f"to continue, run the same command again or: klperbench resume={run_dir}",
                                stop.signum,
                            )
        except Preempted as e:
            progress.close()
            sink.close()
            write_status(run_dir, status="preempted", error=str(e), env_step=step + 1, total_steps=total_steps)
            raise
        except BaseException as e:
            progress.close()
            try:
                metrics.flush()
            except Exception:
                pass
            sink.close()
            write_status(run_dir, status="failed", error=f"{type(e).__name__}: {e}", env_step=step, total_steps=total_steps)
            raise

        progress.close()
        sink.close()
        result.steps_per_second = (total_steps - first_step) / max(time.perf_counter() - t_start, 1e-9)
        write_status(
            run_dir,
            status="finished",
            env_step=total_steps,
            total_steps=total_steps,
            final_eval_return=result.evaluations[-1]["return_mean"],
            last_eval=_last_eval(result.evaluations),
            steps_per_second=result.steps_per_second,
            torch_threads=torch.get_num_threads(),
            recording=str(result.recording),
            resumed_from=result.resumed_from,
        )
        shutil.rmtree(checkpoint.checkpoint_dir(run_dir), ignore_errors=True)  # only a run in progress needs them
        return result


def _last_eval(evaluations: list[dict]) -> dict | None:
    """The newest evaluation, as status.json shows it: env step, mean return (and success rate)."""
    if not evaluations:
        return None
    e = evaluations[-1]
    keep = ("env_step", "return_mean", "return_std", "success_rate")
    return {k: e[k] for k in keep if e.get(k) is not None}


def finished_status(run_dir: Path, config_yaml: str) -> dict | None:
    """status.json of a run of this config that finished in run_dir; None if none finished there.

    Raises CheckpointError if the finished run had another config (its files are left as they are).
    """
    try:
        status = json.loads((Path(run_dir) / STATUS).read_text())
    except (OSError, ValueError):
        return None
    if status.get("status") != "finished":
        return None
    saved = Path(run_dir) / CONFIG
    differences = checkpoint.config_differences(saved.read_text(), config_yaml) if saved.exists() else []
    if differences:
        raise checkpoint.CheckpointError(
            f"{run_dir} holds a finished run of a different config: {'; '.join(differences[:12])}. "
            "Choose a new output directory for this one"
        )
    return status


class RunDirBusy(ConfigError):
    """Another process holds the run directory; its files, status.json included, are not ours to touch."""


class RunLock:
    """An exclusive lock on a run directory: two processes never train into the same one.

    flock is released by the kernel when the holder dies, even by SIGKILL, so a killed run never
    leaves a stale lock behind.
    """

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / ".lock"
        self._fd: int | None = None

    def __enter__(self) -> "RunLock":
        import fcntl

        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(self._fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(self._fd)
            raise RunDirBusy(f"another klperbench process (pid {holder}) is training in {self.path.parent}; wait for it or use another directory") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)
        return self

    def __exit__(self, *exc) -> None:
        import fcntl

        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def run(cfg: DictConfig, run_dir: str | Path) -> RunResult:
    """Train one agent with one replay strategy; every file goes into `run_dir`."""
    return Trainer(cfg, run_dir).run()
