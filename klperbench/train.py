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
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from klperbench import registry
from klperbench.agents.base import ActionSpec
from klperbench.envs import make_env
from klperbench.errors import ConfigError, DivergenceError
from klperbench.logging.metrics import MetricBuffer
from klperbench.logging.progress import Progress
from klperbench.logging.rerun_sink import RerunSink, default_blueprint, recording_id
from klperbench.logging.table import EvalTable
from klperbench.replay.base import SampleContext
from klperbench.replay.kl import isotropic_variance, kl_score
from klperbench.replay.storage import Storage

log = logging.getLogger("klperbench")

RECORDING = "recording.rrd"
EVAL_TABLE = "eval.csv"
STATUS = "status.json"


@dataclass
class RunResult:
    run_dir: Path
    recording: Path
    evaluations: list[dict] = field(default_factory=list)
    steps_per_second: float = 0.0


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device={name!r} but torch finds no CUDA device; use device=cpu or device=auto")
        return torch.device(name)
    raise ConfigError(f"device={name!r}; choose one of cpu, cuda, cuda:N, auto")


def validate(cfg: DictConfig) -> None:
    """Checks of the numbers that the schema's types cannot express."""
    t, a, b = cfg.train, cfg.agent, cfg.buffer
    checks = [
        (t.total_steps >= 1, f"train.total_steps must be >= 1, got {t.total_steps}"),
        (t.start_steps >= 0, f"train.start_steps must be >= 0, got {t.start_steps}"),
        (t.eval_every > 0, f"train.eval_every must be > 0, got {t.eval_every}"),
        (t.eval_episodes >= 1, f"train.eval_episodes must be >= 1, got {t.eval_episodes}"),
        (a.batch_size >= 2, f"agent.batch_size must be >= 2 (a covariance needs two samples), got {a.batch_size}"),
        (b.capacity >= 1, f"buffer.capacity must be >= 1, got {b.capacity}"),
        (a.batch_size <= b.capacity, f"agent.batch_size={a.batch_size} exceeds buffer.capacity={b.capacity}"),
        (cfg.log.flush_every >= 1, f"log.flush_every must be >= 1, got {cfg.log.flush_every}"),
        (cfg.log.histogram_every >= 1, f"log.histogram_every must be >= 1, got {cfg.log.histogram_every}"),
        (cfg.log.kl_sigma > 0, f"log.kl_sigma must be > 0, got {cfg.log.kl_sigma}"),
        (cfg.seed >= 0, f"seed must be >= 0, got {cfg.seed}"),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)


def derived_seeds(seed: int, n: int) -> list[int]:
    """Independent 63-bit seeds for the run's generators, all derived from the run seed."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n, dtype=np.uint64) >> np.uint64(1)]


def write_status(run_dir: Path, **fields) -> None:
    """status.json, replaced atomically: {'status': 'running' | 'finished' | 'failed', ...}."""
    tmp = run_dir / f".{STATUS}.tmp"
    tmp.write_text(json.dumps(fields, indent=2))
    os.replace(tmp, run_dir / STATUS)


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


class Trainer:
    """Builds a run's parts from its config, then `run()` trains; the parts stay inspectable."""

    def __init__(self, cfg: DictConfig, run_dir: str | Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        validate(cfg)
        self.device = device = resolve_device(cfg.device)
        agent_cls = registry.get("agents", cfg.agent.name)
        strategy_cls = registry.get("strategies", cfg.buffer.name)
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

    def close_envs(self) -> None:
        self.env.close()
        self.eval_env.close()

    def run(self) -> RunResult:
        cfg, run_dir, device = self.cfg, self.run_dir, self.device
        env, agent, storage, strategy = self.env, self.agent, self.storage, self.strategy
        t, total_steps, start_steps = cfg.train, int(cfg.train.total_steps), int(cfg.train.start_steps)
        batch_size = int(cfg.agent.batch_size)
        diag_var = self.diag_var

        config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
        sink = RerunSink(
            run_dir / RECORDING,
            recording_id(run_dir, config_yaml),
            self.label,
            default_blueprint(getattr(type(strategy), "views", lambda: [])()),
        )
        metrics = MetricBuffer(sink, int(cfg.log.histogram_every), int(cfg.log.histogram_bins))
        table = EvalTable(run_dir / EVAL_TABLE)
        progress = Progress(total_steps, cfg.log.progress, float(cfg.log.progress_every_s), self.label)
        result = RunResult(run_dir, run_dir / RECORDING)
        write_status(run_dir, status="running", env_step=0, total_steps=total_steps)

        obs_host = torch.zeros(self.obs_dim, dtype=torch.float32)
        obs_host_np = obs_host.numpy()
        obs, _ = env.reset(seed=self.env_seed)
        episode_return, episode_length = 0.0, 0
        flush_every = int(cfg.log.flush_every)
        t_start = t_flush = time.perf_counter()
        steps_at_flush = 0
        step = 0
        try:
            for step in range(total_steps):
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
                episode_return += float(reward)
                episode_length += 1
                if terminated or truncated:
                    ended = {"train/episode_return": episode_return, "train/episode_length": episode_length}
                    if "is_success" in info:
                        ended["train/episode_success"] = float(info["is_success"])
                    metrics.record(step + 1, ended)
                    obs, _ = env.reset()
                    episode_return, episode_length = 0.0, 0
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

                # -- evaluate, flush ------------------------------------------------------------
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
                    t_flush, steps_at_flush = now, done_steps
        except BaseException as e:
            progress.close()
            try:
                metrics.flush()
            except Exception:
                pass
            sink.close()
            write_status(run_dir, status="failed", error=f"{type(e).__name__}: {e}", env_step=step, total_steps=total_steps)
            raise
        finally:
            self.close_envs()

        progress.close()
        sink.close()
        result.steps_per_second = total_steps / max(time.perf_counter() - t_start, 1e-9)
        write_status(
            run_dir,
            status="finished",
            env_step=total_steps,
            total_steps=total_steps,
            final_eval_return=result.evaluations[-1]["return_mean"],
            steps_per_second=result.steps_per_second,
            torch_threads=torch.get_num_threads(),
            recording=str(result.recording),
        )
        return result


def run(cfg: DictConfig, run_dir: str | Path) -> RunResult:
    """Train one agent with one replay strategy; every file goes into `run_dir`."""
    return Trainer(cfg, run_dir).run()
