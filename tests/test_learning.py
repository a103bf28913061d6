"""Real learning tests: TD3 (with the default KLPER replay) and SAC learn Pendulum-v1, the quick start's task.

Both train networks of 64-64 (the defaults are 256-256): a width the update code does not special-case,
and a third of the time per step. Measured here with threads=1, evaluation every 1,000 steps (Zen 5,
2026-12-25): the untrained policy returns about -1300..-1500, and the first evaluation above -400 came at

| agent | 64-64, seeds 0 / 1 / 2 | the defaults (256-256), seed 0 |
|---|---|---|
| TD3 + KLPER | 7,000 / 5,000 / 5,000 steps (30 / 18 / 14 s) | 6,000 steps (77 s) |
| SAC + KLPER | 6,000 / 6,000 / 6,000 steps (30 / 26 / 31 s) | 5,000 steps (60 s) |

so each budget leaves 2,000-3,000 steps above the slowest seed. A swing-up solved to about -150..-200 is
the usual mark for this task. It replaced InvertedPendulum-v5, which needed 15-20k steps to reach 1000.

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
            "agent.hidden=[64,64]",
            "buffer=klper",
            "seed=0",
            "threads=1",
            "train.total_steps=10000",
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
    assert evaluations[-1]["env_step"] <= 10000


@pytest.mark.minutes
@pytest.mark.slow
def test_sac_learns_pendulum(compose, tmp_path):
    cfg = compose(
        [
            "env=pendulum",
            "agent=sac",
            "agent.hidden=[64,64]",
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
    assert evaluations[0]["env_step"] == 0 and returns[0] < -900  # the untrained median action cannot swing up...
    assert max(returns) > BAR, returns  # ...and SAC learns to within the budget
