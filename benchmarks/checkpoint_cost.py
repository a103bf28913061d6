"""What a checkpoint costs at full size: Walker2d-v5, TD3, a storage of 1M transitions.

    python benchmarks/checkpoint_cost.py [--capacity 1000000] [--strategies uniform,per,klper] [--repeats 3]

Builds the run a user would (env=walker2d, agent=td3, buffer.capacity=1M), fills the storage with 1M
transitions of Walker2d's sizes (17-dim observations, 6-dim actions; random values: the cost does not
depend on them), then times, per strategy, the checkpoint write exactly as a run does it (torch.save to
a temporary file, fsync, rename, SHA-256, manifest) and the verified load a resume does (size and
SHA-256 check, torch.load with weights_only=True). Prints the file size and the medians over repeats,
and, as the baseline in the same process, the time of a bare torch.save of the storage alone.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capacity", type=int, default=1_000_000)
    p.add_argument("--strategies", default="uniform,per,klper")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()

    from configs import checked_compose
    from machine import cpu_model

    from klperbench.member import Episode
    from klperbench.recording.metrics import MetricBuffer
    from klperbench.run import checkpoint
    from klperbench.run.train import Trainer

    cfgs = {
        strategy: checked_compose(
            ["env=walker2d", "agent=td3", f"buffer={strategy}", f"buffer.capacity={args.capacity}", "log.progress=none"],
            f"--strategies {strategy}",
        )
        for strategy in args.strategies.split(",")
    }  # all checked before any is measured
    print(f"CPU: {cpu_model()}")
    print(f"{'strategy':<9} {'file MB':>8} {'write s':>8} {'load s':>8} {'bare torch.save s':>18}")
    for strategy, cfg in cfgs.items():
        with tempfile.TemporaryDirectory() as tmp:
            trainer = Trainer(cfg, Path(tmp) / "run")
            s = trainer.storage
            rng = np.random.default_rng(0)
            for k in ("obs", "next_obs", "action", "reward", "terminated"):
                t = s._host_np[k]
                t[:] = rng.standard_normal(t.shape, dtype=np.float32)
            s.size, s.ptr = s.capacity, 0
            if strategy == "per":  # a full sum tree, as after 1M steps
                trainer.strategy.tree.set_many(np.arange(s.capacity), rng.random(s.capacity))
            obs, _ = trainer.env.reset(seed=0)
            episode = Episode(np.asarray(obs, dtype=np.float32), None, [trainer.env.action_space.sample() for _ in range(500)])
            metrics = MetricBuffer(None, 1000, 30)
            evaluations = [{"env_step": 5000 * i, "return_mean": 1.0} for i in range(1, 201)]
            writes, loads, bare = [], [], []
            for r in range(args.repeats):
                trainer.member.episode = episode
                state = trainer.state_dict(1_000_000, evaluations, metrics, "id", 0)
                t0 = time.perf_counter()
                info = checkpoint.save(trainer.run_dir, state, 1_000_000 + r)
                writes.append(time.perf_counter() - t0)
                del state
                t0 = time.perf_counter()
                checkpoint.load(trainer.run_dir)
                loads.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                torch.save(s.state_dict(), Path(tmp) / "bare.pt")
                bare.append(time.perf_counter() - t0)
            trainer.close_envs()
            print(
                f"{strategy:<9} {info['bytes'] / 1e6:8.1f} {statistics.median(writes):8.2f} "
                f"{statistics.median(loads):8.2f} {statistics.median(bare):18.2f}"
            )


if __name__ == "__main__":
    main()
