"""The example plugin's own tests: `pip install ./examples/klperbench-recent && pytest examples/klperbench-recent`.

What the strategy promises: every index it draws is among the newest `window` rows (across the ring's
wrap), each of them equally likely, and a window below 1 is refused naming the key."""

import pytest
import torch
from klperbench_recent import RecentConfig, RecentReplay

from klperbench.errors import ConfigError
from klperbench.replay.storage import Storage


def filled(capacity: int, rows: int) -> Storage:
    storage = Storage(capacity, 3, 1, torch.device("cpu"))
    for i in range(rows):
        obs = torch.full((3,), float(i)).numpy()
        storage.add(obs, torch.zeros(1).numpy(), 0.0, obs, False, False)
    return storage


def test_draws_only_the_newest_rows_across_the_wrap():
    storage = filled(capacity=50, rows=70)  # the ring has wrapped: rows 20..69 are kept
    strategy = RecentReplay(RecentConfig(window=10), storage, torch.Generator().manual_seed(0), 0)
    batch = strategy.sample(20_000, ctx=None)
    storage.flush()
    drawn = storage.field("obs")[batch.indices, 0].long()
    assert set(drawn.tolist()) == set(range(60, 70))  # the ten newest, every one of them
    counts = torch.bincount(drawn - 60, minlength=10).double()
    expected = 20_000 / 10
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 27.9  # uniform over the window: chi-square, 9 degrees of freedom, p = 0.001


def test_a_window_below_one_is_refused():
    with pytest.raises(ConfigError, match="buffer.window must be >= 1, got 0"):
        RecentReplay(RecentConfig(window=0), filled(10, 5), torch.Generator(), 0)
