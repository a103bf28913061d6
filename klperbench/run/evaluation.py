"""Evaluation: the deterministic actor on its own environment, reseeded identically every time."""

from __future__ import annotations

import numpy as np
import torch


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
