"""The stacked networks (agents/stack.py): K members' networks as one batched computation, each member
its own network to the bit (fp32 heads, layouts, in-place activations), bf16 passes as autocast makes
them, members' modules sharing memory with the stack, each member's noise its solo draw."""

import pytest
import torch
from omegaconf import OmegaConf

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
    return Transitions(
        torch.randn(B, OBS, generator=g, dtype=dtype),
        torch.rand(B, ACT, generator=g, dtype=dtype) * 2 - 1,
        torch.randn(B, generator=g, dtype=dtype),
        torch.randn(B, OBS, generator=g, dtype=dtype),
        (torch.rand(B, generator=g) < 0.2).to(dtype),
    )


@pytest.mark.parametrize(
    "cls,config",
    [
        (TD3, TD3Config(hidden=[32, 32], policy_delay=2)),
        (DDPG, DDPGConfig(hidden=[32, 24], critic_weight_decay=1e-2)),
        (SAC, SACConfig(hidden=[32, 32])),
    ],
)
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
        pytest.skip(
            "no oneDNN fused bf16 linear here (this torch lacks it, or this CPU's oneDNN has no bf16 "
            "kernels: no AVX-512); the unfused fallback is tested below"
        )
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
    ulp = 2.0 ** (torch.floor(torch.log2(plain.float().abs().clamp_min(2**-20))) - 7)  # bf16: 8 significant bits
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
