"""Ensembles: K runs trained in lockstep as one stack of agents (agents/stack.py, rl.py, train.py,
hydra/launcher=ensemble). What they must hold: member k is its solo run (exactly in float64, to
rounding in fp32), each member writes its solo job's files, failures stay with their member."""

import json
import shutil

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from conftest import TINY, fake_cpu, klperbench_cli
from klperbench.agents.base import ActionSpec
from klperbench.agents.ddpg import DDPG, DDPGConfig
from klperbench.agents.sac import SAC, SACConfig
from klperbench.agents.td3 import TD3, TD3Config
from klperbench.replay.storage import Transitions, stack_transitions

OBS, ACT, B = 7, 3, 16
SPEC = ActionSpec(-torch.ones(ACT), torch.ones(ACT))


def make(cls, config, seed, dtype):
    torch.manual_seed(seed)
    agent = cls(OmegaConf.structured(config), OBS, SPEC, torch.device("cpu"), torch.Generator().manual_seed(seed))
    if dtype is torch.float64:
        agent.to_dtype(torch.float64)
    return agent


def batch(seed, dtype=torch.float32):
    g = torch.Generator().manual_seed(1000 + seed)
    return Transitions(torch.randn(B, OBS, generator=g, dtype=dtype), torch.rand(B, ACT, generator=g, dtype=dtype) * 2 - 1,
                       torch.randn(B, generator=g, dtype=dtype), torch.randn(B, OBS, generator=g, dtype=dtype),
                       (torch.rand(B, generator=g) < 0.2).to(dtype))


@pytest.mark.parametrize("cls,config", [(TD3, TD3Config(hidden=[32, 32], policy_delay=2)),
                                        (DDPG, DDPGConfig(hidden=[32, 24], critic_weight_decay=1e-2)),
                                        (SAC, SACConfig(hidden=[32, 32]))])
def test_float64_member_update_equals_its_solo_update(cls, config):
    """Three updates of a stack of 3 (one member with PER-like weights) against each agent updated
    alone: parameters, TD errors, metrics and the exported optimizer state agree to 1e-12."""
    solo = [make(cls, config, s, torch.float64) for s in range(3)]
    members = [make(cls, config, s, torch.float64) for s in range(3)]
    stack = cls.stack_members(members)
    w = torch.rand(B, generator=torch.Generator().manual_seed(5), dtype=torch.float64) + 0.5
    for it in range(3):
        data = [batch(10 * it + s, torch.float64) for s in range(3)]
        alone = [a.update(d, w if s == 1 else None) for s, (a, d) in enumerate(zip(solo, data))]
        weights = torch.stack([torch.ones(B, dtype=torch.float64), w, torch.ones(B, dtype=torch.float64)])
        together = cls.update_stack(stack, stack_transitions(data), weights)
        for k, r in enumerate(alone):
            assert torch.allclose(r.td_error, together.td_error[k], rtol=0, atol=1e-12)
            assert set(r.metrics) == set(together.metrics)
            for name, v in r.metrics.items():
                assert abs(float(v) - float(together.metrics[name][k])) < 1e-12, name
    for a, m in zip(solo, members):
        sa, sm = a.state_dict(), m.state_dict()
        for name in sa["modules"]:
            for key, v in sa["modules"][name].items():
                assert sm["modules"][name][key].shape == v.shape  # a solo agent's layout, not the stack's
                assert torch.allclose(v, sm["modules"][name][key], rtol=0, atol=1e-12), (name, key)
        for name in sa["optimizers"]:
            for i, slot in sa["optimizers"][name]["state"].items():
                for key, v in slot.items():
                    assert torch.allclose(v.double(), sm["optimizers"][name]["state"][i][key].double(), rtol=0, atol=1e-12)
        assert sa["total_updates"] == sm["total_updates"] == 3


def test_fp32_members_differ_from_solo_by_rounding_only():
    solo = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(3)]
    members = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(3)]
    stack = TD3.stack_members(members)
    for it in range(4):
        data = [batch(10 * it + s) for s in range(3)]
        for a, d in zip(solo, data):
            a.update(d, None)
        TD3.update_stack(stack, stack_transitions(data), None)
    for a, m in zip(solo, members):
        for p, q in zip(a.actor.parameters(), m.actor.parameters()):
            assert torch.allclose(p, q, rtol=0, atol=1e-5)


def test_bf16_keeps_the_last_layer_in_full_precision():
    """Under bf16 autocast the hidden layers run in bf16 and the last Linear in float32: Q values are
    not rounded to bf16's 8 significant bits (which drowned Hopper's per-step reward and collapsed TD3
    there). The output equals a float32 last layer over the bf16 hidden activations, computed here
    independently with torch.nn.functional."""
    from torch.nn import functional as F

    from klperbench.agents.stack import Stack

    agents = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(2)]
    st = Stack(agents, {"critic": (["critic1", "critic2"], 1e-3, 0.0)}, precision="bf16")
    obs, act = torch.randn(2, 64, OBS) * 5, torch.rand(2, 64, ACT) * 2 - 1
    with st.autocast():
        q = st.net("critic1")(obs, act)
    assert q.dtype == torch.float32
    assert (q.to(torch.bfloat16).float() != q).float().mean() > 0.9  # not bf16 values
    for k, agent in enumerate(agents):
        (w1, b1), (w2, b2), (w3, b3) = [(m.weight, m.bias) for m in agent.critic1.net if isinstance(m, torch.nn.Linear)]
        bf = lambda t: t.to(torch.bfloat16)  # noqa: E731
        x = torch.cat([obs[k], act[k]], -1)
        h = torch.relu(F.linear(bf(x), bf(w1), bf(b1)))
        h = torch.relu(F.linear(h, bf(w2), bf(b2)))
        expected = F.linear(h.float(), w3, b3).squeeze(-1)
        torch.testing.assert_close(q[k], expected, rtol=1e-5, atol=1e-5)


def test_bf16_keeps_sacs_mean_and_log_std_in_full_precision():
    """SAC's actor head (mu and log sigma) and its critics' Q heads under bf16 autocast: float32, not
    bf16 values, as TD3's last layers; log alpha stays a float32 parameter."""
    agents = [make(SAC, SACConfig(hidden=[32, 32]), s, torch.float32) for s in range(2)]
    st = SAC.stack_members(agents, "bf16")
    obs = torch.randn(2, 64, OBS) * 5
    with st.autocast():
        mu, log_std = st.net("actor")(obs)
        q = st.net("critic1")(obs, torch.tanh(mu))
    for x in (mu, log_std, q):
        assert x.dtype == torch.float32 and (x.to(torch.bfloat16).float() != x).float().mean() > 0.8
    assert st.net("log_alpha")().dtype == torch.float32


def test_stacked_mlp_overwrites_only_the_matmul_outputs_it_made():
    """stacked_mlp applies each ReLU and Tanh in place on the matmul output before it. Its values and
    gradients (weights, biases and input) equal member-by-member nn.functional out of place; the
    caller's input is left as it was when an activation comes first; two activations in a row work
    (the second may not overwrite the first's output, which the first's backward needs)."""
    from torch import nn
    from torch.nn import functional as F

    from klperbench.agents.stack import stacked_mlp

    g = torch.Generator().manual_seed(0)
    rand = lambda *shape: torch.randn(*shape, generator=g, dtype=torch.float64)  # noqa: E731
    kinds = [nn.ReLU, nn.Linear, nn.ReLU, nn.Tanh, nn.Linear, nn.Tanh]
    params = [rand(2, 5, 4), rand(2, 4), rand(2, 4, 3), rand(2, 3)]  # W^T (K, in, out), b (K, out)
    x = rand(2, 6, 5)
    before = x.clone()
    leaves = [t.clone().requires_grad_(True) for t in (*params, x)]
    out = stacked_mlp(kinds, leaves[:4], leaves[4])
    out.square().sum().backward()
    assert torch.equal(x, before) and torch.equal(leaves[4].detach(), before)
    for k in range(2):
        mine = [t[k].clone().requires_grad_(True) for t in (*params, x)]
        w1, b1, w2, b2, xk = mine
        expected = torch.tanh(F.linear(torch.tanh(torch.relu(F.linear(torch.relu(xk), w1.t(), b1))), w2.t(), b2))
        expected.square().sum().backward()
        torch.testing.assert_close(out[k], expected, rtol=1e-12, atol=1e-12)
        for leaf, m in zip(leaves, mine):
            torch.testing.assert_close(leaf.grad[k], m.grad, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("outputs", [1, 3, 15, 16, 20])
def test_stacked_linear_is_each_members_linear_in_either_layout(k, outputs):
    """stacked_linear's forms (the batched matmul on W^T stored or on a stored W's transposed view; a
    product and sum for one output and several members) give each member's F.linear, values and
    gradients, in float64 to 1e-12. stack_parameter stores a layer as W below NARROW outputs, else W^T,
    and the member's own weight is its slice either way."""
    from torch.nn import functional as F

    from klperbench.agents.stack import NARROW, member_slice, stack_parameter, stacked_linear

    g = torch.Generator().manual_seed(outputs)
    weights = [torch.randn(outputs, 9, generator=g, dtype=torch.float64) for _ in range(k)]
    stacked, transposed = stack_parameter(weights)
    assert transposed == (outputs >= NARROW)
    assert stacked.is_contiguous() and stacked.shape == ((k, 9, outputs) if transposed else (k, outputs, 9))
    for m in range(k):
        assert torch.equal(member_slice(stacked, m, transposed), weights[m])
    bias = torch.randn(k, outputs, generator=g, dtype=torch.float64, requires_grad=True)
    x = torch.randn(k, 11, 9, generator=g, dtype=torch.float64, requires_grad=True)
    out = stacked_linear(x, stacked if transposed else stacked.transpose(1, 2), bias)
    out.square().sum().backward()
    for m in range(k):
        mine = [t.detach()[m].clone().requires_grad_(True) for t in (x, bias)]
        w = weights[m].clone().requires_grad_(True)
        expected = F.linear(mine[0], w, mine[1])
        expected.square().sum().backward()
        torch.testing.assert_close(out[m], expected, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(x.grad[m], mine[0].grad, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(bias.grad[m], mine[1].grad, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(member_slice(stacked.grad, m, transposed), w.grad, rtol=1e-12, atol=1e-12)


def test_a_one_output_head_under_autocast_is_autocasts_matmul():
    """Under bf16 autocast (a ranking pass of a one-action actor, InvertedPendulum's) the head stays
    autocast's batched matmul, which accumulates in fp32 and rounds once, not a product rounded to bf16
    term by term and then summed."""
    from klperbench.agents.stack import stacked_linear

    g = torch.Generator().manual_seed(0)
    x, weight, bias = (torch.randn(*shape, generator=g).to(torch.bfloat16) for shape in ((3, 64, 256), (3, 256, 1), (3, 1)))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = stacked_linear(x, weight, bias)
        expected = torch.baddbmm(bias.unsqueeze(-2), x, weight)
    assert out.dtype == torch.bfloat16 and torch.equal(out, expected)


def test_an_actors_action_head_is_stored_as_w_and_its_members_share_it():
    """An actor's narrow head (3 actions) is stacked as W (K, out, in), its hidden layers as W^T; the
    members' nn.Linear weights are views of the stack (an update is seen in them), and a stacked
    pass equals each member's own module."""
    agents = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float64) for s in range(3)]
    st = TD3.stack_members(agents)
    actor = st.net("actor")
    assert actor.transposed == [True, False, True, False, False, False]
    head = actor.params[4]
    assert head.shape == (3, ACT, 32) and head.is_contiguous()
    assert agents[1].actor.net[4].weight.data_ptr() == head[1].data_ptr()
    obs = torch.randn(3, 5, OBS, dtype=torch.float64)
    with torch.no_grad():
        head.add_(0.5)
        stacked = actor(obs)
    for m in range(3):
        torch.testing.assert_close(stacked[m], agents[m].act(obs[m]), rtol=1e-12, atol=1e-12)


def test_the_scoring_pass_runs_the_whole_actor_in_bf16():
    """KLPER's scoring pass (act_stack) only ranks candidates: under bf16 autocast the actor's last
    Linear runs in bf16 too, as the actor module does under autocast (what
    benchmarks/klper_bf16_agreement.py measured against fp32 scoring); training passes keep it in
    float32 (the test above). In fp32 the pass is the member's own `act`."""
    from klperbench.agents.stack import Stack

    agents = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(3)]
    obs = torch.randn(3, 64, OBS) * 3
    fp32 = TD3.act_stack(TD3.stack_members(agents), obs)
    for k, agent in enumerate(agents):
        torch.testing.assert_close(fp32[k], agent.act(obs[k]), rtol=1e-6, atol=1e-6)
    st = Stack(agents, {"actor": (["actor"], 1e-3, 0.0)}, precision="bf16")
    with st.autocast():
        every = TD3.act_stack(st, obs)
        some = TD3.act_stack(st, obs[[2, 0]], torch.tensor([2, 0]))
        trained = st.net("actor")(obs)
        alone = [agent.actor(obs[k]) for k, agent in enumerate(agents)]
    bf16_values = lambda t: (t.to(torch.bfloat16).float() == t).float().mean()  # noqa: E731  (scale 1, center 0)
    assert bf16_values(every) == 1.0 and bf16_values(trained) < 0.1
    for k in range(3):
        torch.testing.assert_close(every[k], alone[k], rtol=2e-2, atol=2e-2)  # bf16 rounding: 8 bits
    torch.testing.assert_close(some, every[[2, 0]], rtol=0, atol=0)


def test_the_fused_scoring_pass_is_the_bf16_ranking_pass():
    """On a CPU the bf16 ranking pass runs each Linear with its activation fused (fused_ranking_mlp):
    its hidden layers equal autocast's baddbmm then relu bit for bit, and its outputs differ from
    the unfused pass by at most one bf16 ulp (a Tanh rounded once, not twice). It is used only
    without gradients under bf16 autocast, and not for layers it cannot fuse."""
    from torch import nn

    from klperbench.agents import stack as stack_module
    from klperbench.agents.stack import fused_layers, fused_ranking_mlp, linear_pointwise, stacked_mlp

    assert fused_layers([nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear, nn.Tanh]) == ["relu", "relu", "tanh"]
    assert fused_layers([nn.Linear, nn.ReLU, nn.Linear]) == ["relu", "none"]
    assert fused_layers([nn.Linear, nn.ReLU, nn.ReLU, nn.Linear]) is None and fused_layers([nn.Linear, nn.LayerNorm]) is None
    if linear_pointwise() is None:
        pytest.skip("no oneDNN fused bf16 linear here (this torch lacks it, or this CPU's oneDNN has no bf16 "
                    "kernels: no AVX-512); the unfused fallback is tested below")
    agents = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(3)]
    st = TD3.stack_members(agents)
    ranking, obs = st.net("actor").ranking(), torch.randn(3, 300, OBS) * 3
    hidden, params = [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU], ranking.oriented(ranking.params)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        fused_hidden = fused_ranking_mlp(["relu", "relu"], params[:4], obs)
        plain_hidden = stacked_mlp(hidden, params[:4], obs, fp32_head=False)
        fused = fused_ranking_mlp(ranking.activations, params, obs)
        plain = stacked_mlp(ranking.kinds, params, obs, fp32_head=False)
        through_the_module = ranking.mlp(obs)
    assert fused_hidden.dtype == plain_hidden.dtype == torch.bfloat16 and torch.equal(fused_hidden, plain_hidden)
    assert torch.equal(through_the_module, fused)
    ulp = 2.0 ** (torch.floor(torch.log2(plain.float().abs().clamp_min(2 ** -20))) - 7)  # bf16: 8 significant bits
    assert ((fused.float() - plain.float()).abs() <= ulp).all()
    calls = []
    real = stack_module.fused_ranking_mlp
    stack_module.fused_ranking_mlp = lambda *a: calls.append(1) or real(*a)
    try:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            ranking.mlp(obs)  # gradients on: the unfused pass
        with torch.no_grad():
            ranking.mlp(obs)  # no autocast: fp32
            st.net("actor").mlp(obs)
        assert calls == []
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            ranking.mlp(obs)
        assert calls == [1]
    finally:
        stack_module.fused_ranking_mlp = real


def test_without_onednn_bf16_the_ranking_pass_runs_unfused(monkeypatch):
    """Where oneDNN cannot run bf16 (linear_pointwise() is None: an AVX2-only CPU), the bf16 ranking
    pass is stacked_mlp under autocast, the last Linear in bf16 too; the same values over some members."""
    from klperbench.agents import stack as stack_module
    from klperbench.agents.stack import stacked_mlp

    monkeypatch.setattr(stack_module, "linear_pointwise", lambda: None)
    monkeypatch.setattr(stack_module, "fused_ranking_mlp", lambda *a: pytest.fail("the fused pass ran"))
    st = TD3.stack_members([make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(3)])
    ranking, obs = st.net("actor").ranking(), torch.randn(3, 50, OBS) * 3
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = ranking.mlp(obs)
        expected = stacked_mlp(ranking.kinds, [p.to(torch.bfloat16) for p in ranking.oriented(ranking.params)], obs, fp32_head=False)
        some = TD3.act_stack(st, obs[[2, 0]], torch.tensor([2, 0]))
        every = TD3.act_stack(st, obs)
    assert out.dtype == torch.bfloat16 and torch.equal(out, expected)
    assert torch.equal(some, every[[2, 0]])


def test_cached_bf16_weights_train_exactly_as_autocast_casts():
    """Passes without gradients under bf16 (the targets, the scoring pass) take their weights from a
    cache cast again only when the weights change (StackedModule.bf16_params). Two identical bf16
    stacks, one with the cache and one casting at every pass as autocast does, give bit-identical
    parameters after TD3 updates (actor, targets and soft updates included) and identical scoring
    passes, also over some members and after a member's load_state_dict: a stale cast would differ."""
    from klperbench.agents import stack as stack_module

    def stacks():
        agents = [make(TD3, TD3Config(hidden=[32, 32]), s, torch.float32) for s in range(3)]
        return agents, TD3.stack_members(agents, "bf16")

    (cached_agents, cached), (plain_agents, plain) = stacks(), stacks()
    obs, some = torch.randn(3, 40, OBS), torch.tensor([2, 0])
    real = stack_module.StackedModule.pass_params, stack_module.StackedModule.bf16_params

    def cast_every_pass(self, x):
        """Passes without gradients get the fp32 parameters detached, which autocast casts at every pass.
        (Not the leaves themselves: autocast keeps its own casts of leaves that require grad until its
        region ends, so they would go stale at the load below.)"""
        if not stack_module.bf16_without_grad(x):
            return real[0](self, x)
        index = None if self.members is None else torch.tensor(self.members)
        return self.oriented([p.detach() if index is None else p.detach().index_select(0, index) for p in self.params])

    uncached = (cast_every_pass, lambda self: self.whole.params)

    def step(st, agents, k, use_cache):
        stack_module.StackedModule.pass_params, stack_module.StackedModule.bf16_params = real if use_cache else uncached
        try:
            TD3.update_stack(st, stack_transitions([batch(k + 10 * m) for m in range(3)]), None)
            with st.autocast():
                out = [TD3.act_stack(st, obs), TD3.act_stack(st, obs[some], some)]
                if k == 3:  # a load between two passes, with no update between them
                    agents[1].load_state_dict(agents[2].state_dict())
                    out.append(TD3.act_stack(st, obs))
            return out
        finally:
            stack_module.StackedModule.pass_params, stack_module.StackedModule.bf16_params = real

    for k in range(6):
        assert all(torch.equal(a, b) for a, b in zip(step(cached, cached_agents, k, True), step(plain, plain_agents, k, False)))
    for name in cached.modules:
        assert all(torch.equal(a, b) for a, b in zip(cached.params(name), plain.params(name))), name
    assert cached.net("critic1_target").casts["key"] != () and plain.net("critic1_target").casts == {}


def test_member_modules_share_memory_with_the_stack_and_load_into_it():
    members = [make(TD3, TD3Config(hidden=[32]), s, torch.float32) for s in range(2)]  # 32 wide: stored as W^T
    stack = TD3.stack_members(members)
    saved = members[1].state_dict()
    TD3.update_stack(stack, stack_transitions([batch(0), batch(1)]), None)
    w = stack.params("critic1")[0]  # W^T, (K, in, out)
    assert stack.net("critic1").transposed[0] and w.shape[1:] == members[1].critic1.net[0].weight.shape[::-1]
    assert torch.equal(members[1].critic1.net[0].weight, w[1].t())  # the update is visible in the member's module
    members[1].load_state_dict(saved)  # and loading a member writes its slice of the stack
    assert torch.equal(w[1].t(), saved["modules"]["critic1"]["net.0.weight"])
    assert saved["modules"]["critic1"]["net.0.weight"].untyped_storage().nbytes() == w[1].numel() * 4  # a copy, not the stack


def test_stacked_noise_is_each_members_solo_draw():
    members = [make(TD3, TD3Config(hidden=[8]), s, torch.float32) for s in range(3)]
    stack = TD3.stack_members(members)
    std = torch.full((ACT,), 0.3)
    drawn = stack.noise((3, 5, ACT), std)
    for k in range(3):
        g = torch.Generator().manual_seed(k)
        assert torch.equal(drawn[k], torch.randn((5, ACT), generator=g) * std)


def recorded_series(run_dir) -> dict:
    from klperbench.logging.read import read_recording

    return {name: (list(steps), list(values)) for name, (steps, values) in read_recording(run_dir / "recording.rrd").scalars.items()
            if not name.startswith("perf/")}


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["td3", "sac"])
def test_fp32_members_are_bit_identical_to_their_solo_runs_in_groups_of_1_3_and_8(compose, tmp_path, agent):
    """Issue 39: a member's numbers do not depend on its group. Eight jobs of every kind of strategy
    (its own sampling, loss, scoring pass or nothing) train solo, as one group of 8, and three of them
    as a group of 3, in fp32 at one thread: every member's eval.csv and every recorded series (the
    losses, Q values, KL diagnostics, priorities) equal its solo run's bit for bit. What made them
    differ: the one-output layer's matmul for K = 1 (stack.stacked_linear), the fused Adam kernel's
    vector tail (adam.py, per_member), and the per-sample loss form of LAP's companions (base.critic_loss)."""
    from klperbench.train import Trainer

    base = ["env=inverted_pendulum", f"agent={agent}", "train.total_steps=600", "train.start_steps=200", "train.eval_every=300",
            "train.eval_episodes=2", "agent.batch_size=64", "agent.hidden=[64,64]", "log.progress=none", "threads=1"]
    jobs = ["uniform", "per", "klper", "lap", "pal", "laber", "ere", "cer"]
    cfgs = [compose([*base, f"buffer={b}", f"seed={i}"]) for i, b in enumerate(jobs)]
    solo = [Trainer(c, tmp_path / f"solo_{b}").run() for c, b in zip(cfgs, jobs)]
    assert all(r.error is None for r in solo)
    groups = {8: list(range(8)), 3: [1, 2, 5], 1: [3]}
    for size, members in groups.items():
        results = Trainer.group([(cfgs[i], tmp_path / f"g{size}_{jobs[i]}") for i in members]).run_all()
        for i, r in zip(members, results):
            assert r.error is None, (size, jobs[i], r.error)
            alone, member = tmp_path / f"solo_{jobs[i]}", tmp_path / f"g{size}_{jobs[i]}"
            assert (member / "eval.csv").read_text() == (alone / "eval.csv").read_text(), (size, jobs[i])
            assert recorded_series(member) == recorded_series(alone), (size, jobs[i])
    assert len({(tmp_path / f"solo_{b}" / "eval.csv").read_text() for b in jobs}) > 1  # the runs did differ


@pytest.mark.parametrize("agent", ["td3", "sac"])
def test_fp64_ensemble_reproduces_the_solo_runs(compose, tmp_path, agent):
    """uniform, PER and KLPER members of one InvertedPendulum-v5 ensemble, in float64, give exactly
    the evaluation returns of their solo runs (every random stream is the member's own)."""
    from klperbench.train import Trainer

    base = ["env=inverted_pendulum", "train.total_steps=900", "train.start_steps=300", "train.eval_every=300",
            "train.eval_episodes=2", "agent.batch_size=64", "log.progress=none", "precision=fp64", "seed=2", f"agent={agent}"]
    strategies = ["buffer=uniform", "buffer=per", "buffer=klper"]
    solo = [Trainer(compose([*base, s]), tmp_path / f"solo{i}").run() for i, s in enumerate(strategies)]
    group = Trainer.group([(compose([*base, s]), tmp_path / f"member{i}") for i, s in enumerate(strategies)]).run_all()
    for alone, member in zip(solo, group):
        assert member.error is None
        assert [e["return_mean"] for e in member.evaluations] == [e["return_mean"] for e in alone.evaluations]
        assert json.loads((member.run_dir / "status.json").read_text())["members_together"] == 3
    assert len({tuple(e["return_mean"] for e in r.evaluations) for r in solo}) > 1  # the strategies did differ


def test_a_diverging_member_leaves_and_the_others_finish(compose, tmp_path):
    from klperbench.train import Trainer

    jobs = [(compose([*TINY, f"seed={s}", "buffer=uniform", "precision=fp64"]), tmp_path / f"m{s}") for s in range(3)]
    trainer = Trainer.group(jobs)
    bad = trainer.runs[1].member.strategy
    plain = bad.sample

    def poisoned(batch_size, ctx):
        b = plain(batch_size, ctx)
        if ctx.step >= 400:
            b.weights = torch.full((batch_size,), float("nan"))
        return b

    bad.sample = poisoned
    results = trainer.run_all()
    assert results[0].error is None and results[2].error is None
    assert "diverged" in str(results[1].error)
    statuses = [json.loads((d / "status.json").read_text()) for _, d in jobs]
    assert [s["status"] for s in statuses] == ["finished", "failed", "finished"]
    assert "loss/critic" in statuses[1]["error"] and statuses[1]["env_step"] <= 500
    solo = Trainer(compose([*TINY, "seed=2", "buffer=uniform", "precision=fp64"]), tmp_path / "solo2").run()
    assert [e["return_mean"] for e in results[2].evaluations] == [e["return_mean"] for e in solo.evaluations]  # unaffected


def test_a_member_whose_strategy_raises_leaves_and_the_others_finish(compose, tmp_path):
    """Strategies that raise (in sample, in KLPER's choose, in their feedback) or hand back an index
    their storage does not have fail their members alone, each with its error in status.json at
    that step; the clean member finishes and equals its solo run (float64)."""
    from klperbench.train import Trainer

    broken_in = [None, "sample", "indices", "choose", "update"]  # member k's fault (None: clean)
    buffers = ["klper" if where == "choose" else "uniform" for where in broken_in]
    jobs = [(compose([*TINY, f"seed={k}", f"buffer={b}", "precision=fp64"]), tmp_path / f"m{k}") for k, b in enumerate(buffers)]
    trainer = Trainer.group(jobs)

    def breaking(where, plain):
        def broken(*args):
            step = trainer.step if where == "update" else args[-1].step
            if step < 400:
                return plain(*args)
            if where == "indices":
                b = plain(*args)
                b.indices = b.indices + 10**6
                return b
            raise RuntimeError(f"plugin bug in {where}")
        return broken

    for k, where in enumerate(broken_in):
        if where is not None:
            name = "sample" if where == "indices" else where
            strategy = trainer.runs[k].member.strategy
            setattr(strategy, name, breaking(where, getattr(strategy, name)))
    results = trainer.run_all()
    statuses = [json.loads((d / "status.json").read_text()) for _, d in jobs]
    assert [s["status"] for s in statuses] == ["finished", "failed", "failed", "failed", "failed"]
    assert results[0].error is None and all(r.error is not None for r in results[1:])
    for where, status in zip(broken_in[1:], statuses[1:]):
        assert status["env_step"] == 400
        assert ("IndexError" if where == "indices" else f"RuntimeError: plugin bug in {where}") in status["error"], status
    solo = Trainer(compose([*TINY, "seed=0", "buffer=uniform", "precision=fp64"]), tmp_path / "solo0").run()
    assert [e["return_mean"] for e in results[0].evaluations] == [e["return_mean"] for e in solo.evaluations]  # unaffected


def test_grouping_by_task_and_agent_config(compose):
    from klperbench.grouping import groups

    jobs = [(compose(["env=pendulum", f"buffer={b}", f"seed={s}"]), f"{b}{s}") for b in ("klper", "per") for s in range(3)]
    jobs += [(compose(["env=hopper", "seed=0"]), "hopper"), (compose(["env=pendulum", "agent=ddpg", "seed=0"]), "ddpg"),
             (compose(["env=pendulum", "agent.actor_lr=3e-4", "seed=0"]), "lr")]
    planned = groups(jobs, max_members=4, at_once=1)  # 6 pendulum jobs need 2 groups, dealt 0, 1, 1, 0, 0, 1
    assert [[d for _, d in g] for g in planned] == [["klper0", "per0", "per1"], ["klper1", "klper2", "per2"], ["hopper"], ["ddpg"], ["lr"]]
    automatic = groups(jobs, max_members=None, at_once=2)  # each task's jobs split evenly over 2 processes
    assert [[d for _, d in g] for g in automatic] == [["klper0", "per0", "per1"], ["klper1", "klper2", "per2"], ["hopper"], ["ddpg"], ["lr"]]
    assert [[d for _, d in g] for g in groups(jobs, max_members=2, at_once=1)][:3] == [["klper0", "per2"], ["klper1", "per1"], ["klper2", "per0"]]
    mission = [(compose(["env=walker2d", f"buffer={b}", f"seed={s}"]), f"{b}{s}") for b in ("klper", "per", "uniform") for s in range(5)]
    planned = [[d for _, d in g] for g in groups(mission, None, 2)]
    assert [len(g) for g in planned] == [7, 8]
    assert sorted(d for g in planned for d in g) == sorted(d for _, d in mission)  # every job once
    for strategy in ("klper", "per", "uniform"):  # each strategy's seeds spread over both groups, not one group's
        assert sorted(sum(d.startswith(strategy) for d in g) for g in planned) == [2, 3]
    from klperbench.errors import ConfigError

    with pytest.raises(ConfigError, match="max_members must be >= 1"):
        groups(jobs, 0, 1)


def test_processes_at_once_follow_the_cores_and_threads(compose, monkeypatch):
    from klperbench import grouping

    monkeypatch.setattr(grouping.os, "cpu_count", lambda: 8)
    assert grouping.processes_at_once(None, compose([])) == 8
    assert grouping.processes_at_once(None, compose(["threads=2"])) == 4
    assert grouping.processes_at_once(3, compose([])) == 3


def test_precision_bf16_refused_without_bf16_instructions(monkeypatch):
    from klperbench import validation
    from klperbench.errors import ConfigError

    monkeypatch.setattr(validation, "cpu_has_bf16", lambda: False)
    monkeypatch.setattr(validation, "cpu_name", lambda: "AMD EPYC (family 25 model 1)")
    with pytest.raises(ConfigError, match=r"precision=bf16 needs a CPU with bf16 instructions \(avx512_bf16 or AMX\), "
                       r"which this one \(AMD EPYC \(family 25 model 1\)\) lacks"):
        validation.check_precision("bf16", torch.device("cpu"))
    validation.check_precision("bf16", torch.device("cuda"))  # GPUs: no CPU check
    with pytest.raises(ConfigError, match="choose one of fp32, bf16, fp64"):
        validation.check_precision("fp16", torch.device("cpu"))


def test_scoring_precision_is_checked(monkeypatch):
    from klperbench import validation
    from klperbench.errors import ConfigError

    validation.check_precision("fp32", torch.device("cpu"), None)
    with pytest.raises(ConfigError, match=r"scoring_precision='fp16'; choose one of fp32, bf16 \(or leave it unset"):
        validation.check_precision("fp32", torch.device("cpu"), "fp16")
    with pytest.raises(ConfigError, match="scoring_precision=fp32 with precision=fp64: fp64 is the verification mode"):
        validation.check_precision("fp64", torch.device("cpu"), "fp32")
    monkeypatch.setattr(validation, "cpu_has_bf16", lambda: False)
    with pytest.raises(ConfigError, match="scoring_precision=bf16 needs a CPU with bf16 instructions .* leave it unset"):
        validation.check_precision("fp32", torch.device("cpu"), "bf16")
    validation.check_precision("fp32", torch.device("cpu"), "fp32")


@pytest.mark.parametrize("vendor, flags, cap, warned", [
    ("GenuineIntel", "avx512f avx512_bf16", None, True),                      # Cooper Lake: no AMX
    ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", None, False),   # Sapphire Rapids and later
    ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", "AVX512_CORE_BF16", True),  # oneDNN capped below AMX
    ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", "avx512_core_amx", False),
    ("GenuineIntel", "avx512f avx512_bf16 amx_tile amx_bf16", "DEFAULT", False),
    ("AuthenticAMD", "avx512f avx512_bf16", None, False),                     # Zen 4, Zen 5: measured faster
    ("AuthenticAMD", "avx512f avx512_bf16", "AVX512_CORE_BF16", False),
    ("AuthenticAMD", "avx512f avx512_bf16", "AVX2", True),                    # oneDNN capped below bf16
])
def test_bf16_without_amx_is_warned_about(monkeypatch, vendor, flags, cap, warned):
    """bf16 where oneDNN has no AMX (the CPU lacks it, or ONEDNN_MAX_CPU_ISA caps it) and the CPU is not an
    AMD one running avx512_bf16 (measured faster there): a warning that names what was asked, the measured
    slowdown and the benchmark to run; nothing for fp32 or a GPU."""
    from klperbench import validation

    fake_cpu(monkeypatch, flags, cap, vendor)
    cpu = torch.device("cpu")
    assert validation.cpu_has_bf16()
    message = validation.bf16_speed_warning("bf16", None, cpu)
    assert (message is not None) == warned
    if warned:
        assert message.startswith("precision=bf16 on a CPU without AMX") and "benchmarks/interleaved_speed.py" in message
        assert validation.bf16_speed_warning("fp32", "bf16", cpu).startswith("scoring_precision=bf16 on a CPU without AMX")
        assert validation.bf16_speed_warning("bf16", "bf16", cpu).startswith("precision=bf16 and scoring_precision=bf16")
    assert validation.bf16_speed_warning("fp32", None, cpu) is None
    assert validation.bf16_speed_warning("fp32", "fp32", cpu) is None
    assert validation.bf16_speed_warning("bf16", "bf16", torch.device("cuda")) is None


def test_a_run_logs_the_bf16_warning(compose, tmp_path, monkeypatch, caplog):
    """The warning reaches the run's log (a warning, once per group), where a user starting a sweep sees it."""
    import logging

    from klperbench.train import Trainer

    fake_cpu(monkeypatch, "avx512f avx512_bf16", None)  # Cooper Lake, whatever this CPU is (the check reads cpuinfo)
    jobs = [(compose([*TINY, f"seed={s}", "buffer=klper", "scoring_precision=bf16"]), tmp_path / f"r{s}") for s in range(2)]
    with caplog.at_level(logging.WARNING, logger="klperbench"):
        Trainer.group(jobs)
    warnings = [r for r in caplog.records if "without AMX" in r.getMessage()]
    assert len(warnings) == 1 and warnings[0].levelno == logging.WARNING
    assert warnings[0].getMessage().startswith("scoring_precision=bf16 on a CPU without AMX")


@pytest.mark.parametrize("precision,scoring,ranks_in", [("fp32", None, "fp32"), ("fp32", "bf16", "bf16"),
                                                        ("bf16", None, "bf16"), ("bf16", "fp32", "fp32")])
def test_scoring_precision_is_the_precision_candidates_are_ranked_in(compose, tmp_path, monkeypatch, precision, scoring, ranks_in):
    """The loop's scoring pass (rl.policy_actions) and a strategy's ctx.policy run the actor in the
    scoring precision (scoring_precision, else precision); the update keeps `precision`."""
    from klperbench import rl, validation
    from klperbench.agents.base import full
    from klperbench.member import Group
    from klperbench.train import Trainer

    if not validation.cpu_has_bf16():  # bf16 is refused on this CPU (tested above); what is tested here is the routing
        fake_cpu(monkeypatch, "avx512f avx512_bf16 amx_tile amx_bf16", None)  # so bf16 runs emulated, and unfused
    args = [*TINY, "buffer=klper", f"precision={precision}"] + ([f"scoring_precision={scoring}"] if scoring else [])
    run = Trainer(compose(args), tmp_path).runs[0]
    group = Group([run.member], run.run_cfg.precision)
    agent = run.member.agent
    states = torch.randn(256, run.member.obs_dim) * 2
    with torch.no_grad():
        ranked = rl.policy_actions(group, {0: states})[0]
        through_ctx = run.member.context(0).policy(states)
        exact = agent.act(states)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = full(agent.act(states))
    assert group.stack.precision == precision and ranked.dtype == through_ctx.dtype == torch.float32
    if ranks_in == "fp32":
        torch.testing.assert_close(ranked, exact, rtol=1e-6, atol=1e-6)
        assert torch.equal(through_ctx, exact)
    else:
        assert not torch.allclose(ranked, exact, rtol=1e-5, atol=1e-5)  # bf16 rounding shows
        torch.testing.assert_close(ranked, bf16, rtol=2e-2, atol=3e-2)  # 8 significant bits, action scale 3
        assert torch.equal(through_ctx, bf16)


def test_ensemble_launcher_from_the_command_line(tmp_path):
    """Two tasks make two groups (said in the log, not an error); each member writes its solo job's
    files; the sweep summary covers all; bad launcher options are refused before anything is written."""
    sweep = tmp_path / "sweep"
    args = ["-m", *[a for a in TINY if not a.startswith(("env=", "log.progress="))], "log.progress=lines",
            "env=inverted_pendulum,pendulum", "buffer=uniform,klper",
            "seed=0", "hydra/launcher=ensemble", "hydra.launcher.max_members=2", f"hydra.sweep.dir={sweep}"]
    p = klperbench_cli(args, tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    said = p.stdout + p.stderr
    assert "4 jobs in 2 groups" in said and "2 x td3 on inverted_pendulum; 2 x td3 on pendulum" in said, said
    runs = sorted(d for d in sweep.iterdir() if d.is_dir())
    assert len(runs) == 4
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and status["members_together"] == 2
        assert (d / "recording.rrd").stat().st_size > 0 and (d / ".hydra" / "overrides.yaml").exists()
        assert len((d / "eval.csv").read_text().splitlines()) == 1 + 3  # header, steps 0, 300, 600
        labels = {o: f"td3/{o.name.split('_')[2]}/{'pendulum' if '_pendulum_' in o.name and 'inverted' not in o.name else 'inverted_pendulum'}/seed0"
                  for o in runs}
        own = (d / "klperbench.log").read_text()
        assert f"{labels[d]}: step 600/600" in own  # its progress lines, not its group's other members'
        assert not any(f"{labels[o]}: step 600/600" in own for o in runs if labels[o] != labels[d])
    assert "4 of 4 jobs finished" in p.stdout
    for bad, message in (("hydra.launcher.max_members=0", "hydra.launcher.max_members must be an integer >= 1 or null (automatic), got 0"),
                         ("hydra.launcher.groups_at_once=-1", "hydra.launcher.groups_at_once must be an integer >= 1 or null (automatic), got -1")):
        other = tmp_path / "refused"
        p = klperbench_cli([*args[:-1], f"hydra.sweep.dir={other}", bad], tmp_path)
        assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1
        assert not other.exists()


def test_sigkill_of_an_ensemble_process_every_member_resumes_exactly(tmp_path):
    """The group's process is killed after step 450 (checkpoints at 300); resume= continues both
    members from there, and their evaluations equal those of an ensemble never interrupted."""
    def args(sweep):
        return ["-m", *TINY, "buffer=uniform,per", "seed=0", "train.checkpoint_every=300", "hydra/launcher=ensemble",
                "hydra.launcher.max_members=2", f"hydra.sweep.dir={sweep}"]

    sweep = tmp_path / "sweep"
    p = klperbench_cli(args(sweep), tmp_path, env={"KLPERBENCH_FAULT": "step@450"})
    assert p.returncode != 0
    runs = sorted(d for d in sweep.iterdir() if d.is_dir())
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "failed" and "killed by SIGKILL" in status["error"] and "env step 300" in status["error"]
    p = klperbench_cli([f"resume={sweep}"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    whole = tmp_path / "whole"
    assert klperbench_cli(args(whole), tmp_path).returncode == 0
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and status["resumed_from"] == 300 and status["members_together"] == 2
        assert (d / "eval.csv").read_text() == (whole / d.name / "eval.csv").read_text()


def test_ctrl_c_checkpoints_every_member_and_resume_continues(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", *TINY, "buffer=uniform,klper", "seed=1", "train.checkpoint_every=0", "hydra/launcher=ensemble",
            "hydra.launcher.max_members=2", f"hydra.sweep.dir={sweep}"]
    from test_interrupt import run_in_session

    p = run_in_session(args, tmp_path, fault="ctrl-c:step@450")  # its own process group gets the Ctrl-C
    assert p.returncode == 130, p.stderr[-3000:]
    runs = sorted(d for d in sweep.iterdir() if d.is_dir())
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "preempted" and status["env_step"] == 450, status
    assert f"klperbench resume={sweep}" in p.stderr
    p = klperbench_cli([f"resume={sweep}"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    for d in runs:
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and status["resumed_from"] == 450


@pytest.mark.parametrize("agent", ["td3", "sac"])
def test_bf16_ensemble_trains_where_the_cpu_has_bf16(compose, tmp_path, agent):
    """precision=bf16: the update's forward passes in bf16 (the recorded losses are finite and differ
    from fp32's), weights and Adam state fp32; refused with the reason on CPUs without bf16."""
    from klperbench.errors import ConfigError
    from klperbench.train import Trainer
    from klperbench.validation import cpu_has_bf16

    jobs = lambda precision: [(compose([*TINY, f"seed={s}", "buffer=klper", f"precision={precision}", f"agent={agent}"]),  # noqa: E731
                               tmp_path / f"{precision}{s}") for s in range(2)]
    if not cpu_has_bf16():
        with pytest.raises(ConfigError, match="bf16 instructions"):
            Trainer.group(jobs("bf16"))
        return
    low = Trainer.group(jobs("bf16"))
    assert all(p.dtype == torch.float32 for p in low.runs[0].member.agent.actor.parameters())
    results = low.run_all()
    assert all(r.error is None for r in results)
    full = Trainer.group(jobs("fp32")).run_all()
    assert [e["env_step"] for e in results[0].evaluations] == [e["env_step"] for e in full[0].evaluations]
    from klperbench.logging.read import read_recording

    loss = lambda r: read_recording(r.recording).scalars["loss/critic"][1]  # noqa: E731
    low_loss, full_loss = loss(results[0]), loss(full[0])
    assert np.isfinite(low_loss).all() and low_loss.shape == full_loss.shape and not np.array_equal(low_loss, full_loss)


def test_cluster_groups_run_as_submitit_jobs_and_a_requeued_group_resumes_exactly(tmp_path):
    """hydra.launcher.cluster=local: the group is one submitit job (what a SLURM array task is under
    cluster=slurm). SLURM's pre-time-limit signal (USR2) to the job: every member checkpoints, submitit
    requeues the job, every member resumes, and the evaluations equal those of the group trained here."""
    pytest.importorskip("submitit")
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    args = ["-m", *TINY, "threads=1", "buffer=uniform,per", "seed=0", "train.total_steps=1500", "train.checkpoint_every=1000",
            "hydra/launcher=ensemble", "hydra.launcher.max_members=2"]
    here = tmp_path / "here"
    assert klperbench_cli([*args, f"hydra.sweep.dir={here}"], tmp_path).returncode == 0

    sweep = tmp_path / "sweep"
    cmd = [str(Path(sys.executable).with_name("klperbench")), *args, "hydra.launcher.cluster=local", "hydra.launcher.timeout_min=10",
           f"hydra.sweep.dir={sweep}"]
    env = {k: v for k, v in os.environ.items() if k not in ("KLPERBENCH_FAULT", "HYDRA_FULL_ERROR")}
    driver = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    job_pid, deadline = None, time.time() + 180
    while time.time() < deadline and job_pid is None:  # the submitit job, once both members have evaluated once
        tables = list(sweep.glob("*/eval.csv"))
        if len(tables) == 2 and all(len(t.read_text().splitlines()) >= 3 for t in tables):
            found = subprocess.run(["pgrep", "-f", "submitit.core._submit"], capture_output=True, text=True).stdout.split()
            job_pid = int(found[0]) if found else None
        time.sleep(0.05)
    assert job_pid is not None, "the group's submitit job never started training"
    os.kill(job_pid, signal.SIGUSR2)
    out, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err[-3000:]
    assert "2 jobs in 1 group of one task and agent config, one local job each" in out + err
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.err")) + "".join(p.read_text() for p in sweep.glob(".submitit/*_log.err"))
    assert "Caught signal SIGUSR2" in logs and "requeueing it through submitit" in logs
    for d in sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith(".")):
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "finished" and 300 <= status["resumed_from"] < 1500 and status["members_together"] == 2
        assert (d / "eval.csv").read_text() == (here / d.name / "eval.csv").read_text()


@pytest.mark.xdist_group("ray")  # one pytest-xdist worker for the local Ray instances
def test_cluster_ray_trains_each_group_as_one_ray_task_and_reruns_a_lost_one(tmp_path):
    """hydra.launcher.cluster=ray on a local Ray instance: two tasks are two groups, two Ray tasks. One
    task's worker is SIGKILLed after its members' first checkpoint: its child dies with it, Ray runs the
    task again, both its members resume from the checkpoint, and every member's evaluations equal
    those of the same groups trained here."""
    pytest.importorskip("ray")
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    args = ["-m", *TINY, "threads=1", "env=inverted_pendulum,pendulum", "buffer=uniform,per", "seed=0", "hydra/launcher=ensemble",
            "hydra.launcher.max_members=2", "train.total_steps=1500", "train.checkpoint_every=500"]
    here = tmp_path / "here"
    assert klperbench_cli([*args, f"hydra.sweep.dir={here}"], tmp_path).returncode == 0
    sweep = tmp_path / "ray"
    ray = ["hydra.launcher.cluster=ray", "+hydra.launcher.ray.num_cpus=2", "+hydra.launcher.ray.include_dashboard=false",
           "+hydra.launcher.ray._node_ip_address=127.0.0.1"]
    env = {**{k: v for k, v in os.environ.items() if k not in ("KLPERBENCH_FAULT", "HYDRA_FULL_ERROR")},
           "RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0"}
    cmd = [str(Path(sys.executable).with_name("klperbench")), *args, *ray, f"hydra.sweep.dir={sweep}"]
    driver = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    is_pendulum = lambda name: "_pendulum_" in name and "inverted" not in name  # noqa: E731
    # Ray's start and the groups' first 700 steps took up to 222 s of this window on a busy 2-core VM;
    # the wait ends as soon as the group is found, so a long window costs a passing run nothing.
    killed, deadline = None, time.time() + 480
    while killed is None and time.time() < deadline and driver.poll() is None:
        tables = sweep.glob("*/status.json") if sweep.exists() else []
        pendulum = [json.loads(t.read_text()) for t in tables if is_pendulum(t.parent.name)]
        if len(pendulum) == 2 and all(s.get("status") == "running" and s.get("env_step", 0) >= 700 for s in pendulum):
            workers = subprocess.run(["pgrep", "-f", "ray::train_group"], capture_output=True, text=True).stdout.split()
            for pid in map(int, workers):  # the pendulum group's worker: the parent of the child training it
                children = subprocess.run(["pgrep", "-a", "-P", str(pid)], capture_output=True, text=True).stdout
                if "klperbench.job" in children and "inverted" not in children:
                    os.kill(pid, signal.SIGKILL)
                    killed = pid
        time.sleep(0.05)
    assert killed is not None, "the pendulum group's Ray task was not found training"
    out, err = driver.communicate(timeout=400)
    assert driver.returncode == 0, err[-3000:]
    assert "4 jobs in 2 groups of one task and agent config, one ray job each" in out + err
    assert "2 groups submitted as Ray tasks" in out + err
    runs = sorted(d.name for d in sweep.iterdir() if d.is_dir() and not d.name.startswith("."))
    assert len(runs) == 4
    for name in runs:
        status = json.loads((sweep / name / "status.json").read_text())
        assert status["status"] == "finished" and status["members_together"] == 2
        assert (status["resumed_from"] in (500, 1000)) if is_pendulum(name) else status["resumed_from"] is None, (name, status)
        assert (sweep / name / "eval.csv").read_text() == (here / name / "eval.csv").read_text()


@pytest.mark.parametrize("bad, message", [
    ("hydra.launcher.cluster=kubernetes", "hydra.launcher.cluster must be one of local, slurm, ray or null (the groups train here), got 'kubernetes'"),
    ("hydra.launcher.timeout_min=0", "hydra.launcher.timeout_min must be an integer >= 1, got 0"),
    ("+hydra.launcher.submitit.slurm_partitoin=cpu", "Unknown argument 'partitoin' for executor 'slurm' in parameter 'slurm_partitoin'"),
    ("hydra.launcher.submitit.slurm_qos=low", "could not override hydra.launcher.submitit.slurm_qos: Key 'slurm_qos' is not in struct; "
     "a key Hydra's config does not have yet is added with a leading '+'"),
    pytest.param("hydra.launcher.cluster=slurm", 'hydra.launcher.cluster=slurm: Could not detect "srun"',
                 marks=pytest.mark.skipif(bool(shutil.which("srun")), reason="this machine is a SLURM node")),
])
def test_bad_cluster_options_are_refused_before_anything_is_written(tmp_path, bad, message):
    pytest.importorskip("submitit")
    sweep = tmp_path / "sweep"
    cluster = [] if "cluster=" in bad else ["hydra.launcher.cluster=local"]
    p = klperbench_cli(["-m", *TINY, "buffer=uniform,per", "hydra/launcher=ensemble", *cluster, bad, f"hydra.sweep.dir={sweep}"], tmp_path)
    assert p.returncode == 2 and message in p.stderr, p.stderr[-3000:]
    assert p.stderr.startswith("klperbench: error:") and not sweep.exists()


def test_groups_that_would_not_fit_in_memory_are_refused_with_the_size_that_fits(compose, monkeypatch):
    from klperbench import preflight
    from klperbench.errors import ConfigError
    from klperbench.grouping import replay_bytes
    from klperbench.replay.storage import Storage

    storage = Storage(1000, 4, 1)  # InvertedPendulum-v5's sizes: what replay_bytes counts is what Storage holds
    assert replay_bytes(compose(["buffer.capacity=1000", "train.total_steps=5000"]), 4, 1) == sum(
        t.numel() * t.element_size() for t in storage._host.values())
    assert replay_bytes(compose(["buffer.capacity=1000", "train.total_steps=400"]), 4, 1) == 400 * 4 * (2 * 4 + 1 + 2)

    monkeypatch.setattr(preflight, "available_memory", lambda: 4 * 10**9)
    argv = ["-m", "hydra/launcher=ensemble", "env=inverted_pendulum", "buffer=uniform,per", "seed=0,1,2,3",
            "train.total_steps=10000000", "buffer.capacity=10000000", "hydra.launcher.groups_at_once=1"]
    # 8 runs x 1e7 rows x 44 bytes = 3.52 GB + one process (0.5 GB) > 90% of 4 GB; (3.6 - 0.52) / 0.44 -> 6 runs fit
    with pytest.raises(ConfigError, match=r"about 4\.0 GB .* the largest 8 runs x 0\.44 GB on inverted_pendulum.*"
                                          r"4\.0 GB available; set hydra\.launcher\.max_members=6$"):
        preflight.check_command(argv)
    assert preflight.check_command([*argv, "hydra.launcher.max_members=6"]) == 8
    assert preflight.check_command([*argv, "hydra.launcher.cluster=local"]) == 8  # a cluster's nodes are not this machine


@pytest.mark.parametrize("cores,extra,note", [
    (2, [], "the basic launcher trains these 4 jobs one after another with 1 torch thread(s) each, so the sweep "
            "uses 1 of this machine's 2 cores. hydra/launcher=ensemble trains them in batched groups on every core"),
    (4, ["threads=2"], "with 2 torch thread(s) each, so the sweep uses 2 of this machine's 4 cores. "),
    (4, [], "hydra/launcher=joblib hydra.launcher.n_jobs=4 runs 4 jobs at once"),
    (1, [], None),  # one core: nothing idles
    (2, ["threads=2"], None),  # each job takes every core
    (2, ["threads=null"], None),  # torch's default: one thread per core
    (2, ["hydra/launcher=ensemble"], None),
    (2, ["hydra/launcher=joblib"], None),
    (2, ["buffer=uniform", "seed=0"], None),  # one job
    (2, ["threads=4"], "threads=4 is more than this machine's 2 cores: torch's threads would share cores and wait "
                       "for each other; threads=2 (or threads=null: one per core) uses every core once"),
    (2, ["buffer=uniform", "seed=0", "threads=3"], "threads=3 is more than this machine's 2 cores"),  # a single run too
    (8, ["threads=4"], "with 4 torch thread(s) each, so the sweep uses 4 of this machine's 8 cores"),
])
def test_a_sweep_that_would_leave_cores_idle_gets_a_note_naming_the_launchers_that_use_them(compose, monkeypatch, capsys, cores, extra, note):
    from klperbench import preflight

    monkeypatch.setattr(preflight.os, "cpu_count", lambda: cores)
    named = any(e.startswith("hydra/launcher=") for e in extra)  # the basic launcher, asked for, where none is named
    argv = ["-m", "env=inverted_pendulum", "buffer=uniform,per", "seed=0,1", *([] if named else ["hydra/launcher=basic"]), *extra]
    assert preflight.check_command(argv) == (1 if "seed=0" in extra else 4)
    err = capsys.readouterr().err
    if note is None:
        assert err == ""
    else:
        assert err.startswith("klperbench: note: ") and note in err and err.count("\n") == 1, err


def test_a_multirun_as_typed_takes_the_ensemble_launcher_and_gets_no_note(compose, monkeypatch, capsys):
    """Issue 39: the project's config makes the ensemble launcher the default for -m, so the mission
    command as typed groups its jobs over the cores; nothing idles, so nothing is said."""
    from klperbench import preflight

    monkeypatch.setattr(preflight.os, "cpu_count", lambda: 2)
    assert preflight.check_command(["-m", "env=walker2d", "buffer=klper,per,uniform", "seed=range(0,5)"]) == 15
    assert capsys.readouterr().err == ""
    cfg = compose(["buffer=uniform"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("EnsembleLauncher")
    assert compose(["buffer=uniform", "hydra/launcher=basic"], return_hydra_config=True).hydra.launcher._target_.endswith("BasicLauncher")


@pytest.mark.parametrize("finished, note", [
    (0, "trains these 4 jobs one after another"),
    (2, "trains these 2 jobs (the other 2 have finished) one after another"),
    (3, None),  # one job left: nothing idles
])
def test_the_idle_core_note_counts_only_the_jobs_left_to_train(compose, monkeypatch, capsys, tmp_path, finished, note):
    """A sweep resumed (or run again into its directory) skips its finished runs, so the note counts
    the others. A failed run and a directory without status.json are trained again: they count."""
    from klperbench import preflight

    monkeypatch.setattr(preflight.os, "cpu_count", lambda: 2)
    for i, status in enumerate(["finished"] * finished + ["failed"]):
        (tmp_path / f"{i}_run").mkdir()
        (tmp_path / f"{i}_run" / "status.json").write_text(json.dumps({"status": status}))
    (tmp_path / "9_fresh").mkdir()
    argv = ["-m", "env=inverted_pendulum", "buffer=uniform,per", "seed=0,1", "hydra/launcher=basic", f"hydra.sweep.dir={tmp_path}"]
    assert preflight.check_command(argv) == 4
    err = capsys.readouterr().err
    if note is None:
        assert err == ""
    else:
        assert err.startswith("klperbench: note: the basic launcher " + note), err


def test_a_ray_that_cannot_start_leaves_every_unfinished_member_failed_and_resumable(tmp_path, monkeypatch):
    """ray.init failing (no cluster at the address, a token it wants) is not a traceback: each group's
    unfinished members are failed with the reason and where they resume; a finished one stays."""
    import importlib.machinery
    import sys
    import types

    from omegaconf import OmegaConf

    from klperbench.groups import run_on_ray
    from klperbench.rundir import read_status, write_status

    def refuse(**kwargs):
        raise ConnectionError(f"no Ray cluster at {kwargs['address']}")

    fake = types.ModuleType("ray")
    fake.__spec__ = importlib.machinery.ModuleSpec("ray", None)  # "installed", for the extra's check
    fake.is_initialized, fake.init = (lambda: False), refuse
    monkeypatch.setitem(sys.modules, "ray", fake)
    dirs = [[tmp_path / "a", tmp_path / "b"], [tmp_path / "c"]]
    for d in sum(dirs, []):
        d.mkdir()
    write_status(tmp_path / "b", status="finished")
    finished = read_status(tmp_path / "b")
    options = OmegaConf.create({"ray": {"address": "10.0.0.1:6379"}, "max_num_timeout": 1})
    run_on_ray(dirs, options, threads=1)
    for name in ("a", "c"):
        status = read_status(tmp_path / name)
        assert status["status"] == "failed"
        assert status["error"] == ("its group's Ray start (ray.init({'address': '10.0.0.1:6379'})) failed "
                                   "(no Ray cluster at 10.0.0.1:6379); it had written no checkpoint")
    assert finished["status"] == "finished" and read_status(tmp_path / "b") == finished
