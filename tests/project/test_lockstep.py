"""benchmarks/lockstep.py: klperbench's whole training loop (its Trainer, fp64) beside stable-baselines3's
real loop and (TD3) a reference written from the TD3 paper's Algorithm 1, the same initial weights and the
same random draws routed to all three. The runs are small (64-64 networks, batch 64, 200 random steps
then 300 updates) but the tasks are the real ones: Hopper-v5 terminates, Reacher-v5 is cut every 50
steps by its time limit."""

import sys
from collections import deque

import pytest
import torch
from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
SMALL = ["agent.hidden=[64,64]", "agent.batch_size=64"]
STEPS, START = 500, 200


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["td3", "ddpg", "sac"])
@pytest.mark.parametrize("task", ["hopper", "reacher"])
def test_klperbench_computes_the_same_run_as_sb3_and_the_reference_td3(agent, task):
    """Every stored row equal, bit for bit, up to at most a float32 rounding flip of one value, and
    every parameter within 1e-10 after the updates made on them (the reference's and SB3's: 1e-15 to
    1e-14 on this machine, with all 500 rows identical)."""
    pytest.importorskip("stable_baselines3")
    import lockstep

    out = lockstep.lockstep(agent, task, STEPS, START, extra=SMALL, controls=False)
    assert set(out) == ({"sb3", "reference"} if agent == "td3" else {"sb3"})
    for name, c in out.items():
        assert c.agrees(1e-10), (name, c)
        assert c.identical >= START + 100 and c.params_at >= 100, (name, c)  # the warm-up and 100 updates at least
        assert (c.terminations > 0) if task == "hopper" else (c.truncations == STEPS // 50 and c.terminations == 0), c


@pytest.mark.slow
def test_the_controls_part_where_their_switch_differs():
    """SB3's own warm-up (its noise on the random actions) differs from the first row, by far more than
    rounding; a reference that stops bootstrapping at a time-limit cut differs at the first cut (row 49
    of Reacher's 50-step episodes), in its terminated flag; SB3's SAC with its own tanh correction
    differs at the first action after the first update."""
    pytest.importorskip("stable_baselines3")
    import lockstep

    out = lockstep.lockstep("td3", "reacher", STEPS, START, extra=SMALL, controls=True)
    noisy, cut = out["sb3, noisy warm-up (control)"], out["reference, truncation terminal (control)"]
    assert noisy.identical < 5 and noisy.first_ulps > 1e3 and not noisy.agrees(1e-10)
    assert cut.identical == 49 and not cut.flip and cut.param_difference > 1e-3
    assert lockstep.as_expected("sb3, noisy warm-up (control)", noisy, 1e-10)
    assert not lockstep.as_expected("sb3", noisy, 1e-10)
    # SAC: SB3's own log(1 - tanh^2 + 1e-6) parts from klperbench's exact form at the first update's action
    (epsilon,) = (c for n, c in lockstep.lockstep("sac", "reacher", STEPS, START, extra=SMALL).items() if "control" in n)
    assert epsilon.identical == START + 1 and epsilon.first_ulps > 1 and not epsilon.agrees(1e-10)


def test_a_loop_that_draws_in_another_order_fails_at_that_draw():
    import lockstep

    tape = lockstep.Tape(normal=deque([torch.zeros(2)]))
    with pytest.raises(AssertionError, match=r"normal draw of shape \(64, 2\) asked where klperbench drew \(2,\)"):
        tape.take("normal", (64, 2))
    with pytest.raises(AssertionError, match="drew more indices draws than klperbench made"):
        tape.take("indices", (64,))


@pytest.mark.parametrize("argv", [["--agent", "redq"], ["--task", "halfcheetah"]])
def test_an_agent_or_task_it_does_not_cover_is_one_line_saying_which_it_covers(argv, capsys):
    import lockstep

    with pytest.raises(SystemExit) as e:
        lockstep.main(argv)
    assert e.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("lockstep.py: error: the lockstep check covers agents td3, ddpg, sac on tasks hopper, reacher; got ")
