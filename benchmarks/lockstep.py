"""Lockstep parity: klperbench's whole training loop beside stable-baselines3's real loop, and (TD3) beside
a reference loop written here from the TD3 paper's Algorithm 1, from the same initial weights, with the
same random draws routed to all, in float64. Where the loops compute the same run, the replay storage
is equal row for row and the parameters agree to rounding after hundreds of updates.

    python benchmarks/lockstep.py [--agent td3 ddpg sac] [--task hopper reacher] [--steps 1500] [--start 500]

klperbench's side is its own `Trainer` (run/train.py) on a composed config (`precision=fp64`,
`buffer=uniform`): acting, exploration, the time-limit handling, storage, sampling and the update, as a
user's run makes them. Only the sources of its random draws are listened to: every Gaussian draw
(`Stack.noise`: exploration noise, target smoothing noise, SAC's reparameterised samples), every
batch of indices (`uniform_indices`) and the warm-up actions (the member's `action_rng`). Those draws
are routed to:

- stable-baselines3's `learn` (its DummyVecEnv and Monitor, `_sample_action`, its ReplayBuffer with
  `handle_timeout_termination`, its TD3/DDPG/SAC `train`): its `action_space.sample()` returns the
  warm-up action, its action noise the exploration noise (TD3, DDPG), `np.random.randint` in
  `ReplayBuffer.sample` the indices, `Tensor.normal_` in `TD3.train` the smoothing noise, and
  `_standard_normal` in `Normal.rsample` SAC's samples. Each is checked for its shape (and the indices
  for the buffer's size) as it is handed over, so a loop that draws in another order fails at that draw.
- `reference_td3`: Algorithm 1 line by line, with torch.optim.Adam and numpy arrays for its replay.

What makes them comparable, and is not a difference of method (each side is given the same):
- the warm-up actions are drawn on a grid of 2^-19 (uniform over 2^20 + 1 points of [-1, 1]), on which
  SB3's round trip through its normalised units (scale_action, unscale_action) is exact;
- observations reach the networks and the storage as float32 (klperbench stores them so; SB3's env gets
  a float32 observation wrapper, the reference rounds them), and the networks compute in float64 (SB3's
  policy `.double()`, its samples and SAC's temperature cast to float64, its Box-observation cast to
  float32 replaced by a cast to float64).

Deliberate differences are named switches on the other side, each run as a control that must differ:
`sb3_side(warmup="noisy")` (SB3's own warm-up for TD3 and DDPG: its action noise on the random
actions, clipped), `sb3_side(sb3_tanh="epsilon")` (SB3's SAC with its log(1 - tanh(u)^2 + 1e-6), where
klperbench's is exact; "exact", the default, gives SB3 klperbench's) and
`reference_td3(truncation_terminal=True)` (the reference stops bootstrapping at time-limit cuts, the
bug Gymnasium's `truncated` exists to prevent). The tasks: Hopper-v5 (terminations: early episodes
fall within tens of steps) and Reacher-v5 (a 50-step time limit: a cut every 50 rows, no termination).

Prints the table of docs/parity.md ("Lockstep"); exits 1 when a comparison that should agree does not
(rows differ by more than one float32 rounding step, or a parameter at the last identical row by more
than --tolerance), or a control does agree. Needs stable-baselines3: `pip install -e '.[bench]'`.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import tempfile
from collections import deque
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from unittest import mock

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import cpu_model  # noqa: E402
from update_parity_sb3 import linears, sb3_module  # noqa: E402

AGENTS = ("td3", "ddpg", "sac")
TASKS = {"hopper": "terminations", "reacher": "time-limit cuts"}
GRID = 2**19  # warm-up actions are k / GRID - 1: exact through SB3's scale/unscale round trip
# klperbench's network name -> SB3's, for each agent (online; the targets are "<name>_target" / SB3's "<head>_target")
SB3_NAMES = {
    "td3": {"actor": "actor", "critic1": "critic.qf0", "critic2": "critic.qf1"},
    "ddpg": {"actor": "actor", "critic": "critic.qf0"},
    "sac": {"actor": "actor", "critic1": "critic.qf0", "critic2": "critic.qf1"},  # SAC: no actor target
}
TARGETS = {"td3": ("actor", "critic1", "critic2"), "ddpg": ("actor", "critic"), "sac": ("critic1", "critic2")}
SB3_TANH = ("exact", "epsilon")  # SAC's log(1 - tanh(u)^2): klperbench's exact form, or SB3's log(1 - tanh^2 + 1e-6)


def covered(agent: str, task: str) -> None:
    """One line naming what the lockstep check covers, for an agent or task it does not."""
    if agent not in AGENTS or task not in TASKS:
        raise ValueError(
            f"the lockstep check covers agents {', '.join(AGENTS)} on tasks {', '.join(TASKS)}; got agent {agent!r} on task {task!r}"
        )


# -- the draws -----------------------------------------------------------------------------------------------
@dataclass
class Tape:
    """klperbench's random draws in the order it made them: Gaussian samples (already scaled by their
    std), batches of row indices with the storage size they were drawn from, warm-up actions."""

    normal: deque = field(default_factory=deque)
    indices: deque = field(default_factory=deque)
    warmup: deque = field(default_factory=deque)

    def copy(self) -> Tape:
        return Tape(deque(self.normal), deque(self.indices), deque(self.warmup))

    def take(self, kind: str, shape: tuple | None = None):
        queue = getattr(self, kind)
        if not queue:
            raise AssertionError(f"the loop drew more {kind} draws than klperbench made")
        value = queue.popleft()
        got = tuple((value[0] if kind == "indices" else value).shape)
        if shape is not None and got != tuple(shape):
            raise AssertionError(f"{kind} draw of shape {tuple(shape)} asked where klperbench drew {got}: the loops draw in another order")
        return value

    def empty(self) -> bool:
        return not (self.normal or self.indices or self.warmup)


class GridActions:
    """The member's warm-up action generator, drawing on the 2^-19 grid of [low, high] = [-1, 1] and
    writing each action to the tape (klperbench casts it to float32, exactly)."""

    def __init__(self, rng: np.random.Generator, tape: Tape):
        self.rng, self.tape, self.bit_generator = rng, tape, rng.bit_generator

    def uniform(self, low, high):
        assert np.all(low == -1) and np.all(high == 1), "the lockstep tasks act in [-1, 1]"
        a = (self.rng.integers(0, 2 * GRID + 1, size=np.shape(low)) / GRID - 1.0).astype(np.float32)
        self.tape.warmup.append(a.copy())
        return a


@contextmanager
def listening(tape: Tape):
    """klperbench's Gaussian draws and index draws, recorded as they are made (its values unchanged)."""
    from klperbench.agents import stack
    from klperbench.replay import uniform

    noise, indices = stack.Stack.noise, uniform.uniform_indices

    def recorded_noise(self, shape, std):
        out = noise(self, shape, std)
        assert out.shape[0] == 1, "one member"
        tape.normal.append(out[0].detach().clone())
        return out

    def recorded_indices(storage, n, generator):
        out = indices(storage, n, generator)
        tape.indices.append((out.clone(), len(storage)))
        return out

    with mock.patch.object(stack.Stack, "noise", recorded_noise), mock.patch.object(uniform, "uniform_indices", recorded_indices):
        yield


# -- the three loops ------------------------------------------------------------------------------------------
@dataclass
class Side:
    """What a loop leaves: its replay rows (obs, action, reward, next_obs, terminated as float64 arrays)
    and its networks' parameters by klperbench's names ("actor", "critic1_target", ...)."""

    rows: dict[str, np.ndarray]
    params: dict[str, list[torch.Tensor]]


def flat_params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [t.detach().clone() for m in linears(module) for t in (m.weight, m.bias)]


def overrides(agent: str, task: str, steps: int, start: int, seed: int, extra: list[str]) -> list[str]:
    return [
        f"agent={agent}",
        f"env={task}",
        "buffer=uniform",
        f"train.total_steps={steps}",
        f"train.start_steps={start}",
        f"train.eval_every={steps}",
        "train.eval_episodes=1",
        "train.checkpoint_every=0",
        "precision=fp64",
        f"seed={seed}",
        "log.progress=none",
        *extra,
    ]


def klperbench_side(agent: str, task: str, steps: int, start: int, seed: int, extra: list[str], run_dir: Path):
    """klperbench's Trainer on the run; returns (its Side, the tape of its draws, its initial weights,
    the member: its typed config and env seed)."""
    from klperbench.cli.compose import compose
    from klperbench.run.train import Trainer

    trainer = Trainer(compose(overrides(agent, task, steps, start, seed, extra)), run_dir)
    member = trainer.runs[0].member
    tape = Tape()
    member.action_rng = GridActions(np.random.default_rng(seed), tape)
    names = SB3_NAMES[agent]
    initial = {n: copy.deepcopy(getattr(member.agent, n)) for n in names}
    if agent == "sac":
        initial["log_alpha"] = copy.deepcopy(member.agent.modules_to_save["log_alpha"])
    with listening(tape):
        trainer.run()
    s = member.storage
    t = s.get(torch.arange(len(s)))
    rows = {k: getattr(t, k).double().numpy().reshape(len(s), -1) for k in ("obs", "action", "reward", "next_obs", "terminated")}
    params = {n: flat_params(getattr(member.agent, n)) for n in names}
    params.update({n + "_target": flat_params(getattr(member.agent, n + "_target")) for n in TARGETS[agent]})
    if agent == "sac":
        params["log_alpha"] = [member.agent.modules_to_save["log_alpha"].log_alpha.detach().clone()]
    return Side(rows, params), tape, initial, member


def float32_env(member):
    """The member's task made again as klperbench makes it, observations cast to float32."""
    import gymnasium as gym

    from klperbench.families import make_env

    return gym.wrappers.DtypeObservation(make_env(member.run.env, seed=member.env_seed), np.float32)


class TapeNoise:
    """SB3's action noise: the warm-up's zero (klperbench's warm-up is uniform) or, with
    warmup="noisy", SB3's own N(0, sigma^2) from an independent generator; after it, the tape's draw."""

    def __init__(self, tape: Tape, start: int, dims: int, sigma: float, warmup: str, seed: int):
        self.tape, self.start, self.dims, self.sigma, self.warmup, self.calls = tape, start, dims, sigma, warmup, 0
        self.rng = np.random.default_rng(seed + 1)

    def __call__(self) -> np.ndarray:
        self.calls += 1
        if self.calls <= self.start:
            # "uniform": as if SB3 had no action noise in the warm-up (its action stays in the space's dtype)
            return self.rng.normal(0, self.sigma, self.dims) if self.warmup == "noisy" else np.zeros(self.dims, np.float32)
        return self.tape.take("normal", (self.dims,)).numpy().astype(np.float64)

    def reset(self) -> None:
        pass


def sb3_model(agent: str, cfg, env, tape: Tape, warmup: str, seed: int):
    """SB3's TD3, DDPG or SAC with klperbench's config (cfg: the typed run config), on `env`."""
    from stable_baselines3 import DDPG, SAC, TD3
    from stable_baselines3.common.logger import configure

    a, t = cfg.agent, cfg.train
    dims = env.action_space.shape[0]
    noise = None if agent == "sac" else TapeNoise(tape, t.start_steps, dims, a.expl_noise, warmup, seed)
    common = dict(
        buffer_size=t.total_steps,
        learning_starts=t.start_steps,
        batch_size=a.batch_size,
        tau=a.tau,
        gamma=a.gamma,
        train_freq=1,
        gradient_steps=1,
        action_noise=noise,
        policy_kwargs={"net_arch": list(a.hidden)},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    if agent == "td3":
        model = TD3("MlpPolicy", env, learning_rate=a.actor_lr, policy_delay=a.policy_delay, target_policy_noise=a.policy_noise,
                    target_noise_clip=a.noise_clip, **common)  # fmt: skip
    elif agent == "ddpg":
        model = DDPG("MlpPolicy", env, learning_rate=a.actor_lr, **common)
    else:
        entropy = "auto" if a.target_entropy is None else float(a.target_entropy)
        model = SAC("MlpPolicy", env, learning_rate=a.actor_lr, ent_coef=f"auto_{a.alpha_init}", target_entropy=entropy, **common)
    for optimizer, lr in ((model.actor.optimizer, a.actor_lr), (model.critic.optimizer, a.critic_lr)):
        for group in optimizer.param_groups:
            group["lr"] = lr
    model._update_learning_rate = lambda optimizers: None  # keep the two rates (SB3 has one schedule for both)
    model.set_logger(configure(None, []))
    return model


def exact_tanh_log_prob(self, actions, gaussian_actions=None):
    """SB3's SquashedDiagGaussianDistribution.log_prob with klperbench's exact log(1 - tanh(u)^2) =
    2 (log 2 - u - softplus(-2u)) in place of SB3's log(1 - tanh(u)^2 + 1e-6) (`sb3_tanh="exact"`)."""
    from stable_baselines3.common.distributions import DiagGaussianDistribution

    u = gaussian_actions
    log_prob = DiagGaussianDistribution.log_prob(self, u)
    return log_prob - (2.0 * (math.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))).sum(dim=1)


@contextmanager
def sb3_routed(model, tape: Tape, sb3_tanh: str = "exact"):
    """SB3's draws served from the tape, its networks in float64."""
    import stable_baselines3.common.policies as sb3_policies
    from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution

    def sample():
        return tape.take("warmup", model.action_space.shape).copy()

    def randint(low, high=None, size=None, dtype=int):
        if high == 1:  # ReplayBuffer._get_samples' env index: one env
            return np.zeros(size, dtype=np.int64)
        idx, n = tape.take("indices", (size,))
        if (low, high) != (0, n):
            raise AssertionError(f"SB3 drew indices from [{low}, {high}) where klperbench drew from [0, {n})")
        return idx.numpy()

    def normal_(self, mean=0.0, std=1.0, generator=None):
        if model.target_noise_clip == 0:  # SB3's DDPG: TD3 whose smoothing noise is clipped to [0, 0], drawn and discarded
            return self.zero_()
        return self.copy_(tape.take("normal", tuple(self.shape)))

    with ExitStack() as stack:
        stack.enter_context(mock.patch.object(model.action_space, "sample", sample))
        stack.enter_context(mock.patch("numpy.random.randint", randint))
        stack.enter_context(mock.patch.object(torch.Tensor, "normal_", normal_))
        stack.enter_context(mock.patch.object(sb3_policies, "preprocess_obs", lambda obs, space, normalize_images=True: obs.double()))
        # SAC: the reparameterised draws of Normal.rsample (its exploration and both of its update's)
        standard = lambda shape, dtype, device: tape.take("normal", tuple(shape)).to(dtype)  # noqa: E731
        stack.enter_context(mock.patch("torch.distributions.normal._standard_normal", standard))
        if sb3_tanh == "exact":
            stack.enter_context(mock.patch.object(SquashedDiagGaussianDistribution, "log_prob", exact_tanh_log_prob))
        to_torch = type(model.replay_buffer).to_torch
        stack.enter_context(
            mock.patch.object(model.replay_buffer, "to_torch", lambda array, copy=True: to_torch(model.replay_buffer, array, copy).double())
        )
        yield


def sb3_linears(model, agent: str, ours: str, target: bool) -> list:
    """SB3's (weight, bias) pairs of klperbench's network `ours`, in klperbench's layout: SAC's actor
    is SB3's trunk and its two heads, mu and log sigma, whose rows klperbench's last layer holds in
    that order."""
    if agent == "sac" and ours == "actor":
        trunk = [(m.weight, m.bias) for m in linears(model.actor.latent_pi)]
        mu, log_std = model.actor.mu, model.actor.log_std
        return [*trunk, (torch.cat([mu.weight, log_std.weight]), torch.cat([mu.bias, log_std.bias]), mu, log_std)]
    return [(m.weight, m.bias) for m in linears(sb3_module(model, SB3_NAMES[agent][ours], target))]


def load_weights(model, agent: str, initial: dict, alpha_lr: float | None = None) -> None:
    """klperbench's initial weights into SB3's networks (online and target), in float64."""
    with torch.no_grad():
        for ours in SB3_NAMES[agent]:
            for target in (False, True) if ours in TARGETS[agent] else (False,):
                for a, pair in zip(linears(initial[ours]), sb3_linears(model, agent, ours, target), strict=True):
                    if len(pair) == 4:  # SAC's two heads
                        l = pair[2].weight.shape[0]
                        for head, rows in ((pair[2], slice(0, l)), (pair[3], slice(l, 2 * l))):
                            head.weight.copy_(a.weight[rows])
                            head.bias.copy_(a.bias[rows])
                    else:
                        pair[0].copy_(a.weight)
                        pair[1].copy_(a.bias)
        if agent == "sac":  # its temperature in float64 too, from klperbench's initial log alpha
            model.log_ent_coef = initial["log_alpha"].log_alpha.detach().to(torch.float64).clone().requires_grad_(True)
            model.ent_coef_optimizer = torch.optim.Adam([model.log_ent_coef], lr=alpha_lr)


def sb3_side(agent: str, member, tape: Tape, initial: dict, warmup: str = "uniform", sb3_tanh: str = "exact") -> Side:
    """stable-baselines3's learn on the same task, weights and draws."""
    cfg = member.run
    model = sb3_model(agent, cfg, float32_env(member), tape, warmup, member.env_seed)
    model.policy.double()
    load_weights(model, agent, initial, getattr(cfg.agent, "alpha_lr", None))
    with sb3_routed(model, tape, sb3_tanh):
        model.learn(total_timesteps=cfg.train.total_steps)
    rb, n = model.replay_buffer, cfg.train.total_steps
    rows = {
        "obs": rb.observations[:n, 0],
        "action": rb.actions[:n, 0],
        "reward": rb.rewards[:n, 0],
        "next_obs": rb.next_observations[:n, 0],
        "terminated": rb.dones[:n, 0] * (1 - rb.timeouts[:n, 0]),
    }
    rows = {k: v.astype(np.float64).reshape(n, -1) for k, v in rows.items()}
    params = {}
    for ours in SB3_NAMES[agent]:
        for target in (False, True) if ours in TARGETS[agent] else (False,):
            pairs = sb3_linears(model, agent, ours, target)
            params[ours + ("_target" if target else "")] = [t.detach().clone() for pair in pairs for t in pair[:2]]
    if agent == "sac":
        params["log_alpha"] = [model.log_ent_coef.detach().clone()]
    return Side(rows, params)


def reference_td3(member, tape: Tape, initial: dict, truncation_terminal: bool = False) -> Side:
    """TD3 as the paper's Algorithm 1 writes it (Fujimoto et al., 2018), in float64:

        initialise critics Q1, Q2 and actor pi; targets Q1' <- Q1, Q2' <- Q2, pi' <- pi; replay B
        for t = 1..T:
            a = clip(pi(s) + eps, low, high), eps ~ N(0, sigma^2)       (uniform random for t < start)
            observe r, s'; store (s, a, r, s', terminated) in B
            sample N transitions; a~ = clip(pi'(s') + clip(eps~, -c, c), low, high), eps~ ~ N(0, sigma~^2)
            y = r + gamma (1 - terminated) min(Q1'(s', a~), Q2'(s', a~))
            Q_i <- argmin N^-1 sum (y - Q_i(s, a))^2                    (one Adam step on the sum)
            every d updates: pi <- by N^-1 sum dQ1/da|a=pi(s) dpi/dphi; theta' <- tau theta + (1 - tau) theta'

    `truncation_terminal` (a control): a time-limit cut stops the bootstrap, as if it were terminal.
    Observations are rounded to float32, as klperbench stores them; all draws come from the tape."""
    a_cfg, t_cfg = member.run.agent, member.run.train
    f64 = torch.float64
    nets = {n: copy.deepcopy(initial[n]).to(f64) for n in ("actor", "critic1", "critic2")}
    targets = {n: copy.deepcopy(m) for n, m in nets.items()}
    actor_opt = torch.optim.Adam(nets["actor"].parameters(), lr=a_cfg.actor_lr, fused=True)
    critic_opt = torch.optim.Adam([*nets["critic1"].parameters(), *nets["critic2"].parameters()], lr=a_cfg.critic_lr, fused=True)
    env = float32_env(member)
    low, high = torch.as_tensor(env.action_space.low, dtype=f64), torch.as_tensor(env.action_space.high, dtype=f64)
    T, start, l, m = t_cfg.total_steps, t_cfg.start_steps, env.action_space.shape[0], env.observation_space.shape[0]
    B = {"obs": np.zeros((T, m), np.float32), "action": np.zeros((T, l), np.float32), "reward": np.zeros((T, 1), np.float32),
         "next_obs": np.zeros((T, m), np.float32), "terminated": np.zeros((T, 1), np.float32)}  # fmt: skip
    s, _ = env.reset(seed=member.env_seed)
    updates = 0
    for t in range(T):
        if t < start:
            a = tape.take("warmup", (l,))  # float32, as klperbench steps the env with it
        else:
            with torch.no_grad():
                a = torch.clamp(nets["actor"](torch.as_tensor(s, dtype=f64)) + tape.take("normal", (l,)), low, high).numpy()
        s2, r, terminated, truncated, _ = env.step(a)
        B["obs"][t], B["action"][t], B["reward"][t], B["next_obs"][t] = s, a, r, s2
        B["terminated"][t] = float(terminated or (truncation_terminal and truncated))
        s = env.reset()[0] if terminated or truncated else s2
        if t < start:
            continue
        idx, n = tape.take("indices", (a_cfg.batch_size,))
        assert n == t + 1, (n, t)
        S, A, R, S2, D = (torch.as_tensor(B[k][idx.numpy()], dtype=f64) for k in ("obs", "action", "reward", "next_obs", "terminated"))
        R, D = R[:, 0], D[:, 0]
        with torch.no_grad():
            eps = tape.take("normal", (a_cfg.batch_size, l)).clamp(-a_cfg.noise_clip, a_cfg.noise_clip)
            A2 = torch.clamp(targets["actor"](S2) + eps, low, high)
            q_next = torch.minimum(targets["critic1"](S2, A2), targets["critic2"](S2, A2))
            y = R + a_cfg.gamma * (1 - D) * q_next
        loss = ((nets["critic1"](S, A) - y) ** 2).mean() + ((nets["critic2"](S, A) - y) ** 2).mean()
        critic_opt.zero_grad()
        loss.backward()
        critic_opt.step()
        updates += 1
        if updates % a_cfg.policy_delay == 0:
            actor_loss = -nets["critic1"](S, nets["actor"](S)).mean()
            actor_opt.zero_grad()
            actor_loss.backward()
            actor_opt.step()
            with torch.no_grad():
                for name, net in nets.items():
                    for p_t, p in zip(targets[name].parameters(), net.parameters(), strict=True):
                        p_t.copy_(a_cfg.tau * p + (1 - a_cfg.tau) * p_t)
    rows = {k: v.astype(np.float64) for k, v in B.items()}
    params = {n + sfx: flat_params((nets if sfx == "" else targets)[n]) for n in nets for sfx in ("", "_target")}
    return Side(rows, params)


# -- the comparison ---------------------------------------------------------------------------------------------
FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


@dataclass
class Comparison:
    """klperbench's run against another loop's. `identical`: the rows equal in every field, bit for bit,
    before the first that is not; `first_ulps`: at that row, the largest difference in float32
    rounding steps (1: one stored value rounded the other way, a rounding flip; more: the loops
    computed something else); `params_at`: the updates after which `param_difference` (the largest
    |difference| of any parameter) was taken: the last row's, or, after a rounding flip, the last
    identical row's (both loops run again to it)."""

    rows: int
    identical: int
    first_ulps: float | None
    params_at: int
    param_difference: float
    rows_differing: int
    end_param_difference: float
    terminations: int
    truncations: int

    @property
    def flip(self) -> bool:
        return self.first_ulps is not None and self.first_ulps <= 1

    def agrees(self, tolerance: float) -> bool:
        """The same run: every row identical, or identical up to a rounding flip; parameters within
        `tolerance` at the last identical row."""
        return (self.first_ulps is None or self.flip) and self.param_difference <= tolerance


def first_difference(a: Side, b: Side) -> tuple[int, float | None, int]:
    """(identical rows before the first that differs, its largest difference in float32 ulps or None,
    the rows that differ)."""
    n = len(a.rows["obs"])
    differs = np.zeros(n, dtype=bool)
    for k in FIELDS:
        differs |= (a.rows[k].reshape(n, -1) != b.rows[k].reshape(n, -1)).any(axis=1)
    if not differs.any():
        return n, None, 0
    i = int(np.argmax(differs))
    ulps = 0.0
    for k in FIELDS:
        x, y = a.rows[k].reshape(n, -1)[i].astype(np.float32), b.rows[k].reshape(n, -1)[i].astype(np.float32)
        d = x != y
        if d.any():
            step = np.spacing(np.maximum(np.abs(x[d]), np.abs(y[d])))
            ulps = max(ulps, float((np.abs(x[d].astype(np.float64) - y[d]) / step).max()))
    return i, ulps, int(differs.sum())


def param_difference(a: Side, b: Side) -> float:
    return max(float((x - y).abs().max()) for name in a.params for x, y in zip(a.params[name], b.params[name], strict=True))


def truncations_of(member) -> int:
    """Time-limit cuts among klperbench's stored rows: the episodes that ended, less the terminated ones."""
    s = member.storage
    return int(s.episode_count) - int(s.field("terminated")[: len(s)].sum())


def run_sides(agent: str, task: str, steps: int, start: int, seed: int, extra: list[str], names: list[str] | None):
    """klperbench's run of `steps` and each named other loop's on its draws: (klperbench's Side, its
    member, {name: the other's Side})."""
    with tempfile.TemporaryDirectory() as d:
        ours, tape, initial, member = klperbench_side(agent, task, steps, start, seed, extra, Path(d) / "run")
    others = {}
    for name, make in sides(agent, member, initial).items():
        if names is not None and name not in names:
            continue
        t = tape.copy()
        others[name] = make(t)
        if not t.empty():
            left = f"{len(t.normal)} Gaussian, {len(t.indices)} index, {len(t.warmup)} warm-up"
            raise AssertionError(f"{name}: the loop left draws klperbench made unused ({left})")
    return ours, member, others


def lockstep(agent: str, task: str, steps: int, start: int, seed: int = 0, extra: list[str] | None = None, controls: bool = True):
    """Every comparison of one agent and task, {name: Comparison}: "sb3" and (TD3) "reference", and
    with `controls` their controls, which must differ."""
    covered(agent, task)
    extra = list(extra or [])
    names = None if controls else ["sb3", "reference"]
    ours, member, others = run_sides(agent, task, steps, start, seed, extra, names)
    terminations, cuts = int(ours.rows["terminated"].sum()), truncations_of(member)
    out = {}
    for name, other in others.items():
        if "truncation" in name and cuts == 0:
            continue  # a run with no time-limit cut: nothing for that control to change
        identical, ulps, differing = first_difference(ours, other)
        end = param_difference(ours, other)
        at, diff = steps - start, end
        if ulps is not None and ulps <= 1 and identical > start and "control" not in name:
            again, _, again_others = run_sides(agent, task, identical, start, seed, extra, [name])
            at, diff = identical - start, param_difference(again, again_others[name])
        out[name] = Comparison(steps, identical, ulps, at, diff, differing, end, terminations, cuts)
    return out


def sides(agent: str, member, initial: dict) -> dict:
    """The other loops, each a function of a tape: SB3's, (TD3) the reference's, and their controls."""
    out = {"sb3": lambda t: sb3_side(agent, member, t, initial)}
    if agent == "td3":
        out["reference"] = lambda t: reference_td3(member, t, initial)
    if agent == "sac":  # SB3's SAC adds no noise to its warm-up; its deliberate difference is its tanh correction
        out["sb3, its log(1 - tanh^2 + 1e-6) (control)"] = lambda t: sb3_side(agent, member, t, initial, sb3_tanh="epsilon")
    else:
        out["sb3, noisy warm-up (control)"] = lambda t: sb3_side(agent, member, t, initial, warmup="noisy")
    if agent == "td3":
        out["reference, truncation terminal (control)"] = lambda t: reference_td3(member, t, initial, truncation_terminal=True)
    return out


HEADER = (
    "| agent | task | against | rows identical | first difference | parameters after | largest parameter difference "
    "| then: rows differing, parameter difference at the end | terminations, cuts |\n|---|---|---|---|---|---|---|---|---|"
)


def row(agent: str, task: str, name: str, c: Comparison) -> str:
    first = "none" if c.first_ulps is None else (f"{c.first_ulps:.0f} float32 ulp" if c.flip else f"{c.first_ulps:.1e} ulps")
    then = "" if c.first_ulps is None else f"{c.rows_differing}, {c.end_param_difference:.1e}"
    return (
        f"| {agent} | {task} | {name} | {c.identical} of {c.rows} | {first} | {c.params_at} updates | "
        f"{c.param_difference:.1e} | {then} | {c.terminations}, {c.truncations} |"
    )


def as_expected(name: str, c: Comparison, tolerance: float) -> bool:
    """A comparison agrees; a control differs (`lockstep` leaves out the truncation control of a run
    with no cut)."""
    return c.agrees(tolerance) if "control" not in name else not c.agrees(tolerance)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lockstep.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--agent", nargs="+", default=list(AGENTS), help=f"agents (covered: {', '.join(AGENTS)})")
    p.add_argument("--task", nargs="+", default=list(TASKS), help=f"tasks (covered: {', '.join(TASKS)})")
    p.add_argument("--steps", type=int, default=1500, help="env steps (default 1500)")
    p.add_argument("--start", type=int, default=500, help="random warm-up steps (default 500: 1000 updates)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tolerance", type=float, default=1e-9, help="the largest parameter difference called rounding (default 1e-9)")
    a = p.parse_args(argv)
    try:
        for agent in a.agent:
            for task in a.task:
                covered(agent, task)
        import stable_baselines3  # noqa: F401
    except ValueError as e:
        p.error(str(e))
    except ImportError:
        p.error("stable-baselines3 is not installed: pip install -e '.[bench]'")
    if not 2 <= a.start < a.steps:
        p.error(f"need 2 <= --start < --steps, got --start {a.start} --steps {a.steps}")
    print(f"CPU: {cpu_model()}; float64, {a.steps} env steps ({a.start} random, {a.steps - a.start} updates), seed {a.seed}")
    print(HEADER)
    failed = []
    for agent in a.agent:
        for task in a.task:
            for name, c in lockstep(agent, task, a.steps, a.start, a.seed).items():
                print(row(agent, task, name, c))
                if not as_expected(name, c, a.tolerance):
                    failed.append(f"{agent} {task} {name}")
    if failed:
        print("NOT AS EXPECTED: " + "; ".join(failed), file=sys.stderr)
        return 1
    print(f"THE SAME RUN: every comparison agrees to {a.tolerance:.0e}, every control differs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
