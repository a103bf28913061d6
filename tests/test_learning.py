"""Real learning tests: TD3 (with the default KLPER replay) and SAC learn Pendulum-v1, the quick start's task.

Measured here with threads=1 (seeds 0 and 1, evaluation every 1,000 steps): the untrained policy
returns about -1500 (-1524 and -1541 at step 1000), and by 8,000 steps -182 and -222 (seed 0 passes
-400 at 6,000 steps). A swing-up solved to about -150..-200 is the usual mark for this task. It replaced
InvertedPendulum-v5, which needed 15-20k steps (over three minutes of CI) to reach 1000.

Each run stops at the first evaluation above the bar: the test has then shown what it asserts (it
started below -900 and learned within the budget), and the rest of the budget would only repeat it.
A run that never passes trains to the end of its budget and fails with its returns.
"""

import pytest

from klperbench.run.train import Trainer

BAR = -400  # a swing-up: the untrained policy returns about -1500


class Learned(BaseException):
    """Raised at the first evaluation above the bar (a BaseException: the Trainer closes the run's
    files and lets it through, as it does a Ctrl-C)."""


def evaluations_until_learned(cfg, run_dir) -> list[dict]:
    """The run's evaluations up to the first above BAR, where it stops, or to the end of its budget."""

    class StopsOnceLearned(Trainer):
        def _evaluate(self, r, done):
            super()._evaluate(r, done)
            if r.out.result.evaluations[-1]["return_mean"] > BAR:
                raise Learned

    trainer = StopsOnceLearned(cfg, run_dir)
    try:
        return trainer.run().evaluations
    except Learned:
        return trainer.runs[0].out.result.evaluations


@pytest.mark.minutes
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
    evaluations = evaluations_until_learned(cfg, tmp_path)
    returns = [e["return_mean"] for e in evaluations]
    assert evaluations[0]["env_step"] == 0 and returns[0] < -900  # it starts unable to swing up...
    assert max(returns) > BAR, returns  # ...and learns to within the budget
    assert evaluations[-1]["env_step"] <= 8000


@pytest.mark.minutes
@pytest.mark.slow
def test_sac_learns_pendulum(compose, tmp_path):
    """Measured here (seed 0, threads=1, uniform replay): -1526 untrained, -1048 at 3,000 steps, -345
    at 4,000, -174 at 5,000; with KLPER (seed 0) above -400 by 5,000 steps as well."""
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
    evaluations = evaluations_until_learned(cfg, tmp_path)
    returns = [e["return_mean"] for e in evaluations]
    assert evaluations[0]["env_step"] == 0 and returns[0] < -900  # the untrained median action cannot swing up...
    assert max(returns) > BAR, returns  # ...and SAC learns to within the budget
