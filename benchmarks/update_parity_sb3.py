"""One TD3 (or DDPG) update at a time, klperbench's against stable-baselines3's, from the same weights
on the same batches: do the two implementations compute the same update?

    python benchmarks/update_parity_sb3.py [--agent td3|ddpg] [--updates 20] [--batch N] [--dtype float64]

Both agents get the parity settings (benchmarks/sb3_agents.py; TD3: 256-256, Adam 1e-3 for actor and
critics, batch 256, tau 0.005, gamma 0.99, policy delay 2; DDPG: 400-300, Adam 1e-4 / 3e-4, batch 64,
tau 0.005, one critic, every update) on HalfCheetah-v5's spaces (17 observations, 6 actions
in [-1, 1]). SB3's networks are loaded with klperbench's initial weights, and both train on the same
random batches, about 10% of them terminated. The target policy smoothing noise is set to 0 on both
sides: it is the update's only random draw, and the two libraries draw it from different generators. In float64
SB3's cast of Box observations to float32 (`preprocess_obs`) is switched off, so that both sides
compute in float64; float32 is the precision both trained in.
After every update the script prints the largest absolute difference between matching parameters
(actor, both critics, and their three targets). Outside the smoothing noise, a difference at rounding
level (about 1e-12 in float64) means the same equations in the same order: clipped double-Q targets
with the terminated mask, the sum of the two critics' MSE losses, an actor step every second update
on dQ1/da, polyak targets on the delayed updates only, and Adam with the same state. Exits 1 when a
difference exceeds --tolerance. docs/parity.md cites this script's result for the TD3 parity gap.

Needs stable-baselines3: `pip install -e '.[bench]'`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import cpu_model  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from klperbench.agents.base import ActionSpec  # noqa: E402
from klperbench.agents.ddpg import DDPG, DDPGConfig  # noqa: E402
from klperbench.agents.td3 import TD3, TD3Config  # noqa: E402
from klperbench.replay.storage import Transitions  # noqa: E402

OBS, ACT = 17, 6  # HalfCheetah-v5
# each agent: its class, its config (the parity settings, no smoothing noise), and its networks with SB3's names
AGENTS = {
    "td3": (
        TD3,
        lambda: TD3Config(policy_noise=0.0, noise_clip=0.0),
        (("actor", "actor"), ("critic1", "critic.qf0"), ("critic2", "critic.qf1")),
    ),
    "ddpg": (DDPG, DDPGConfig, (("actor", "actor"), ("critic", "critic.qf0"))),
}


def linears(module: torch.nn.Module) -> list[torch.nn.Linear]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def sb3_module(model, path: str, target: bool) -> torch.nn.Module:
    """SB3's network at `path` ("actor" or "critic.qf0"), the online one or its target."""
    head, *rest = path.split(".")
    module = getattr(model, f"{head}_target" if target else head)
    for name in rest:
        module = getattr(module, name)
    return module


def klperbench_agent(name: str, dtype: torch.dtype):
    """klperbench's `name` with the parity settings (its config's defaults) and no smoothing noise."""
    cls, config, _ = AGENTS[name]
    spec = ActionSpec(-torch.ones(ACT), torch.ones(ACT))
    agent = cls(OmegaConf.structured(config()), OBS, spec, torch.device("cpu"), torch.Generator().manual_seed(0))
    if dtype is torch.float64:
        agent.to_dtype(torch.float64)
    return agent


def sb3_twin(name: str, agent, dtype: torch.dtype):
    """SB3's `name` with the parity settings, its networks (online and target) holding `agent`'s weights."""
    import gymnasium as gym
    import numpy as np
    from sb3_agents import sb3_model
    from stable_baselines3.common.logger import configure

    env = gym.make("HalfCheetah-v5")
    assert env.observation_space.shape == (OBS,) and env.action_space.shape == (ACT,)
    model = sb3_model(name, env, start=0, buffer_size=1000, seed=0)
    model.target_policy_noise, model.target_noise_clip = 0.0, 0.0
    model.set_logger(configure(None, []))
    if dtype is torch.float64:
        import stable_baselines3.common.policies as sb3_policies

        model.policy.double()  # in place: the optimizers keep the same Parameter objects
        # SB3 casts Box observations to float32 before its networks (preprocess_obs); keep them float64
        sb3_policies.preprocess_obs = lambda obs, space, normalize_images=True: obs
    assert np.allclose(env.action_space.low, -1) and np.allclose(env.action_space.high, 1)
    with torch.no_grad():
        for ours, theirs in AGENTS[name][2]:
            source = linears(getattr(agent, ours))
            for target in (False, True):
                dest = linears(sb3_module(model, theirs, target))
                assert [m.weight.shape for m in source] == [m.weight.shape for m in dest], (ours, theirs)
                for a, b in zip(source, dest):
                    b.weight.copy_(a.weight)
                    b.bias.copy_(a.bias)
    return model


def random_batch(g: torch.Generator, n: int, dtype: torch.dtype) -> Transitions:
    return Transitions(
        torch.randn(n, OBS, generator=g, dtype=dtype),
        torch.rand(n, ACT, generator=g, dtype=dtype) * 2 - 1,
        torch.randn(n, generator=g, dtype=dtype),
        torch.randn(n, OBS, generator=g, dtype=dtype),
        (torch.rand(n, generator=g, dtype=dtype) < 0.1).to(dtype),
    )


def sb3_update(model, bt: Transitions) -> None:
    """One SB3 gradient step on exactly `bt` (its replay buffer's sample replaced by the batch)."""
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    samples = ReplayBufferSamples(bt.obs, bt.action, bt.next_obs, bt.terminated[:, None], bt.reward[:, None], None)
    model.replay_buffer.sample = lambda batch_size, env=None: samples
    model.train(gradient_steps=1, batch_size=bt.obs.shape[0])


def largest_differences(name: str, agent, model) -> dict[str, float]:
    """max |theta_klperbench - theta_sb3| per network, online and target."""
    out = {}
    with torch.no_grad():
        for ours, theirs in AGENTS[name][2]:
            for target in (False, True):
                mine = linears(getattr(agent, f"{ours}_target" if target else ours))
                other = linears(sb3_module(model, theirs, target))
                diff = max(float((a.weight - b.weight).abs().max()) for a, b in zip(mine, other))
                diff = max(diff, max(float((a.bias - b.bias).abs().max()) for a, b in zip(mine, other)))
                out[ours + ("_target" if target else "")] = diff
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agent", choices=sorted(AGENTS), default="td3")
    p.add_argument("--updates", type=int, default=20, help="updates to compare (default 20: 10 actor steps)")
    p.add_argument("--batch", type=int, default=None, help="default: the agent's batch size (TD3 256, DDPG 64)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--tolerance", type=float, default=None, help="largest difference allowed (default 1e-9 in float64, 1e-4 in float32)")
    a = p.parse_args(argv)
    a.batch = a.batch if a.batch is not None else AGENTS[a.agent][1]().batch_size
    if a.updates < 1 or a.batch < 1:
        p.error(f"--updates and --batch must be >= 1, got {a.updates} and {a.batch}")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        p.error("stable-baselines3 is not installed: pip install -e '.[bench]'")
    dtype = torch.float64 if a.dtype == "float64" else torch.float32
    tolerance = a.tolerance if a.tolerance is not None else (1e-9 if dtype is torch.float64 else 1e-4)
    torch.manual_seed(0)
    agent = klperbench_agent(a.agent, dtype)
    model = sb3_twin(a.agent, agent, dtype)
    initial_actor = [m.weight.detach().clone() for m in linears(agent.actor)]
    start = largest_differences(a.agent, agent, model)
    assert max(start.values()) == 0.0, start
    print(f"CPU: {cpu_model()}; {a.agent}, {a.updates} updates of batch {a.batch} in {a.dtype}, smoothing noise 0")
    g, worst = torch.Generator().manual_seed(1), 0.0
    print("| update | " + " | ".join(start) + " |")
    print("|---" * (len(start) + 1) + "|")
    for u in range(1, a.updates + 1):
        bt = random_batch(g, a.batch, dtype)
        agent.update(bt, None)
        sb3_update(model, bt)
        d = largest_differences(a.agent, agent, model)
        worst = max(worst, *d.values())
        print(f"| {u} | " + " | ".join(f"{v:.1e}" for v in d.values()) + " |")
    moved = max(float((m.weight.detach() - w).abs().max()) for m, w in zip(linears(agent.actor), initial_actor))
    print(f"largest difference {worst:.2e} (tolerance {tolerance:.0e}); the actor moved by up to {moved:.2e} from its start")
    if worst > tolerance:
        print("DIFFERENT: the two updates part beyond rounding", file=sys.stderr)
        return 1
    print(f"THE SAME UPDATE: klperbench's {a.agent} step equals stable-baselines3's to rounding (smoothing noise 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
