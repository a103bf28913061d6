import numpy as np
import pytest
import torch

from klperbench.replay.storage import Storage


def fill(storage, n, start=0):
    for i in range(start, start + n):
        storage.add(np.full(3, i, dtype=np.float64), np.full(2, -i), float(i), np.full(3, i + 1), i % 7 == 0)


def test_fifo_wraps_and_overwrites_oldest():
    s = Storage(5, 3, 2)
    fill(s, 7)
    assert len(s) == 5 and s.ptr == 2
    rows = s.get(torch.arange(5))
    # rows 0, 1 were overwritten by transitions 5, 6
    assert rows.reward.tolist() == [5.0, 6.0, 2.0, 3.0, 4.0]
    assert rows.obs[:, 0].tolist() == [5.0, 6.0, 2.0, 3.0, 4.0]
    assert rows.action[:, 1].tolist() == [-5.0, -6.0, -2.0, -3.0, -4.0]
    assert rows.next_obs[:, 0].tolist() == [6.0, 7.0, 3.0, 4.0, 5.0]
    assert rows.terminated.tolist() == [0.0, 0.0, 0.0, 0.0, 0.0]
    assert s.newest_indices(3).tolist() == [4, 0, 1]


def test_writes_go_into_preallocated_float32_tensors():
    s = Storage(4, 3, 2)
    obs_before = s.field("obs").data_ptr()
    fill(s, 6)
    assert s.field("obs").data_ptr() == obs_before
    assert s.field("obs").dtype == torch.float32 and s.field("obs").shape == (4, 3)


def test_state_dict_round_trip():
    s = Storage(8, 3, 2)
    fill(s, 11)
    t = Storage(8, 3, 2)
    t.load_state_dict(s.state_dict())
    assert (t.ptr, t.size) == (s.ptr, s.size)
    idx = torch.arange(8)
    for k in ("obs", "action", "reward", "next_obs", "terminated"):
        assert torch.equal(getattr(t.get(idx), k), getattr(s.get(idx), k))
    with pytest.raises(ValueError, match="capacity"):
        Storage(9, 3, 2).load_state_dict(s.state_dict())
