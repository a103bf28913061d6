"""Which jobs of a multirun train together under the ensemble launcher, and how many groups run at
once (ensemble.py runs them; the preflight checks their memory before anything is written)."""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from klperbench.errors import ConfigError

GROUP_FREE = ("seed", "buffer", "resume")  # what members of one group may differ in


def group_key(cfg: DictConfig) -> str:
    """Jobs with equal keys train together: the whole config but the seed and the strategy."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    return OmegaConf.to_yaml({k: v for k, v in plain.items() if k not in GROUP_FREE})


def groups(jobs: list[tuple[DictConfig, Path]], max_members: int | None, at_once: int) -> list[list[tuple[DictConfig, Path]]]:
    """Jobs split into groups of one key: as few groups as hold at most max_members each, or (None)
    each key's jobs over `at_once` groups; the jobs dealt to them in serpentine order (`deal`)."""
    if max_members is not None and max_members < 1:
        raise ConfigError(f"hydra.launcher.max_members must be >= 1, got {max_members}")
    by_key: dict[str, list] = {}
    keys: dict[int, str] = {}  # jobs that share one config object (a sweep's seeds, in the preflight) share its key
    for job in jobs:
        if id(job[0]) not in keys:
            keys[id(job[0])] = group_key(job[0])
        by_key.setdefault(keys[id(job[0])], []).append(job)
    out = []
    for same in by_key.values():
        size = max_members or -(-len(same) // at_once)
        out += deal(same, -(-len(same) // size))
    return out


def deal(jobs: list, n: int) -> list[list]:
    """`jobs` dealt to n groups in serpentine order (0, 1, ..., n-1, n-1, ..., 0, 0, 1, ...), each
    group in job order; sizes differ by at most one. A multirun lists one strategy's jobs together
    (`buffer=klper,per,uniform seed=0-4`: five klper jobs, then five per, ...), and a KLPER member
    costs more per step than a uniform one (its scoring pass). Cut into consecutive chunks, the
    mission's first group held all five KLPER jobs and set the sweep's wall time while the other
    process finished early and idled; dealt, each group gets two or three of each strategy's seeds."""
    dealt: list[list] = [[] for _ in range(n)]
    for i, job in enumerate(jobs):
        turn, place = divmod(i, n)
        dealt[place if turn % 2 == 0 else n - 1 - place].append(job)
    return dealt


def processes_at_once(requested: int | None, cfg: DictConfig) -> int:
    """hydra.launcher.groups_at_once, or (None) one group per `threads` cores on a CPU, one on a GPU."""
    if requested is not None:
        if requested < 1:
            raise ConfigError(f"hydra.launcher.groups_at_once must be >= 1, got {requested}")
        return requested
    if str(cfg.device) != "cpu":
        return 1
    return max(1, (os.cpu_count() or 1) // int(cfg.threads or os.cpu_count() or 1))


def replay_bytes(cfg: DictConfig, obs_dim: int, action_dim: int, goal_dim: int = 0) -> int:
    """The replay memory one run holds once full: min(capacity, total_steps) rows of float32 obs,
    action, reward, next_obs and terminated, the row's episode, step and episode end (int32) and, on
    a goal task, its achieved goal (float32) (replay/storage.py): 4 x (2 obs + action + 2 + 3 + goal) bytes."""
    rows = min(int(cfg.buffer.capacity), int(cfg.train.total_steps))
    return rows * 4 * (2 * obs_dim + action_dim + 2 + 3 + goal_dim)
