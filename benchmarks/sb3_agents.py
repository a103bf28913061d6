"""stable-baselines3's TD3, DDPG and SAC with klperbench's settings, for the benchmarks that compare with them.

    model = sb3_model("td3", env, start=25_000, buffer_size=1_000_000, seed=0)
    rate = training_rate(model, start, steps)      # env steps/s over the training phase alone

The settings are klperbench's defaults for each agent (agents/td3.py, ddpg.py, sac.py):
    td3   256-256, Adam 1e-3, batch 256, tau 0.005, gamma 0.99, policy delay 2, target smoothing
          0.2 / clip 0.5, exploration N(0, 0.1^2) in SB3's normalised action space [-1, 1]
          (OffPolicyAlgorithm._sample_action adds it there, so it is klperbench's 0.1 x the action
          scale in the env's units)
    ddpg  the KLPER paper's: 400-300, Adam actor 1e-4 / critic 3e-4 (SB3 has one learning rate for
          both: its schedule is switched off and each optimizer set), batch 64, tau 0.005, the same noise
    sac   256-256, Adam 3e-4 for actor, critics and temperature, batch 256, tau 0.005, gamma 0.99, the
          temperature learned towards the target entropy -|A| (ent_coef="auto")
All: one update per env step after `start` random steps, on the CPU. The warm-up's actions: SB3 adds
its action noise to them too (OffPolicyAlgorithm._sample_action: a uniform action, plus N(0, 0.1^2) in
its normalised units, clipped to [-1, 1], so about 4% of components land at +-1), where klperbench's are
uniform. `warmup="uniform"` (the default here) switches SB3's noise off for those steps, so that both
warm-ups are uniform; `warmup="noisy"` keeps SB3's own (the kept TD3 and DDPG parity runs used it).
"""

from __future__ import annotations

import time

import numpy as np

COMMON = {"tau": 0.005, "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "device": "cpu", "verbose": 0}
DDPG_LEARNING_RATES = (1e-4, 3e-4)  # actor, critic


WARMUPS = ("uniform", "noisy")


def sb3_model(agent: str, env, start: int, buffer_size: int, seed: int, her: bool = False, warmup: str = "uniform"):
    """An SB3 `agent` ("td3", "ddpg" or "sac") on `env` with the settings above. `her`: on a goal task's
    dict-observation env, HerReplayBuffer with the HER paper's k = 4 "future" goals (her_ratio 0.8) and
    MultiInputPolicy (its input: achieved_goal, desired_goal, observation, concatenated)."""
    from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    if warmup not in WARMUPS:
        raise ValueError(f"warmup {warmup!r}: choose one of {', '.join(WARMUPS)}")
    dims = env.action_space.shape
    noise = NormalActionNoise(np.zeros(dims), 0.1 * np.ones(dims))  # SB3's normalised units
    if warmup == "uniform":
        noise = noise_after(noise, start)
    run = {"learning_starts": start, "buffer_size": buffer_size, "seed": seed, **COMMON}
    policy = "MlpPolicy"
    if her:
        policy = "MultiInputPolicy"
        run["replay_buffer_class"] = HerReplayBuffer
        run["replay_buffer_kwargs"] = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    if agent == "td3":
        kwargs = {"learning_rate": 1e-3, "batch_size": 256, "policy_delay": 2, "target_policy_noise": 0.2, "target_noise_clip": 0.5}
        return TD3(policy, env, action_noise=noise, policy_kwargs={"net_arch": [256, 256]}, **kwargs, **run)
    if agent == "sac":
        kwargs = {"learning_rate": 3e-4, "batch_size": 256, "ent_coef": "auto", "target_entropy": "auto"}
        return SAC(policy, env, policy_kwargs={"net_arch": [256, 256]}, **kwargs, **run)
    if her:
        raise ValueError("the HER parity covers td3 and sac")
    if agent == "ddpg":
        model = DDPG(
            "MlpPolicy",
            env,
            learning_rate=DDPG_LEARNING_RATES[0],
            batch_size=64,
            action_noise=noise,
            policy_kwargs={"net_arch": [400, 300]},
            **run,
        )
        for optimizer, lr in zip((model.actor.optimizer, model.critic.optimizer), DDPG_LEARNING_RATES):
            for group in optimizer.param_groups:
                group["lr"] = lr
        model._update_learning_rate = lambda optimizers: None  # keep the two rates (SB3 would set both to one)
        return model
    raise ValueError(f"no SB3 settings for agent {agent!r}: td3, ddpg or sac")


def noise_after(noise, start: int):
    """`noise` that is 0 for its first `start` calls: SB3 calls its action noise once per env step (one
    env), so the `start` random warm-up actions stay uniform, as klperbench's are."""
    from stable_baselines3.common.noise import ActionNoise

    class AfterWarmup(ActionNoise):
        def __init__(self):
            super().__init__()
            self.calls = 0

        def __call__(self) -> np.ndarray:
            self.calls += 1
            return noise() if self.calls > start else np.zeros_like(noise._mu)

        def reset(self) -> None:
            noise.reset()

    return AfterWarmup()


def check_ddpg_rates(model) -> None:
    """The two learning rates held through training (SB3's schedule would have set both to one)."""
    for optimizer, lr in zip((model.actor.optimizer, model.critic.optimizer), DDPG_LEARNING_RATES):
        assert {g["lr"] for g in optimizer.param_groups} == {lr}, optimizer


def training_rate(model, start: int, steps: int) -> float:
    """Train `model` for start + steps env steps; its env steps/s over the training phase alone, from
    the clock read at its first update's step to the one at its last (steps - 1 steps between them),
    as klperbench's arms are timed."""
    from stable_baselines3.common.callbacks import BaseCallback

    marks = {}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in (start + 1, start + steps):
                marks[self.num_timesteps] = time.perf_counter()
            return True

    model.learn(total_timesteps=start + steps, callback=Clock())
    return (steps - 1) / (marks[start + steps] - marks[start + 1])
