"""Real learning tests: TD3 (with the default KLPER replay) and SAC learn Pendulum-v1, the quick start's task.

Measured here with threads=1 (seeds 0 and 1, evaluation every 1,000 steps): the untrained policy
returns about -1500 (-1524 and -1541 at step 1000), and by 8,000 steps -182 and -222 (seed 0 passes
-400 at 6,000 steps). A swing-up solved to about -150..-200 is the usual mark for this task. It replaced
InvertedPendulum-v5, which needed 15-20k steps (over three minutes of CI) to reach 1000.
"""

import pytest

from klperbench.run.train import Trainer


@pytest.mark.slow
def test_td3_learns_pendulum(compose, tmp_path):
    cfg = compose(
        [
            "env=pendulum",
            "agent=td3",
            "buffer=klper",
            "seed=0",
            "threads=1",
            "train.total_steps=8000",
            "train.start_steps=1000",
            "train.eval_every=1000",
            "train.eval_episodes=5",
            "log.progress=none",
        ]
    )
    result = Trainer(cfg, tmp_path).run()
    returns = [e["return_mean"] for e in result.evaluations]
    assert result.evaluations[0]["env_step"] == 0 and returns[0] < -900  # it starts unable to swing up...
    assert max(returns) > -400, returns  # ...and learns to within the budget


@pytest.mark.slow
def test_sac_learns_pendulum(compose, tmp_path):
    """Measured here (seed 0, threads=1, uniform replay): -1526 untrained, -1048 at 3,000 steps, -345
    at 4,000, -174 at 5,000, -169 at 8,000; with KLPER (seed 0) below -400 by 5,000 steps as well."""
    cfg = compose(
        [
            "env=pendulum",
            "agent=sac",
            "buffer=klper",
            "seed=0",
            "threads=1",
            "train.total_steps=5000",
            "train.start_steps=1000",
            "train.eval_every=1000",
            "train.eval_episodes=5",
            "log.progress=none",
        ]
    )
    result = Trainer(cfg, tmp_path).run()
    returns = [e["return_mean"] for e in result.evaluations]
    assert returns[0] < -900  # the untrained mean action cannot swing up...
    assert max(returns) > -400, returns  # ...and SAC learns to within the budget
