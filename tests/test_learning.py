"""One real learning test: TD3 (with the default KLPER replay) balances InvertedPendulum-v5.

Measured here with threads=1: seed 0 reached 1000 at 15k steps with KLPER and at 17k with uniform
replay (seeds 1 and 2 of uniform at 15k and 20k); the TD3 paper's curves reach 1000 by 25k steps
with 1k random start steps.
"""

import pytest

from klperbench.train import Trainer


@pytest.mark.slow
def test_td3_learns_inverted_pendulum(compose, tmp_path):
    cfg = compose([
        "env=inverted_pendulum", "agent=td3", "buffer=klper", "seed=0", "threads=1",
        "train.total_steps=20000", "train.start_steps=1000", "train.eval_every=1000", "train.eval_episodes=5",
        "log.progress=none",
    ])
    result = Trainer(cfg, tmp_path).run()
    returns = [e["return_mean"] for e in result.evaluations]
    assert returns[0] < 100  # it starts unable to balance...
    assert max(returns) >= 900, returns  # ...and learns to within the budget
