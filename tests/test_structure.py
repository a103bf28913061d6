"""The layout of a run: KLPER's defaults declared by each agent, typed configs handed to components,
each trained row gathered once, the KL diagnostic in one helper."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from klperbench.agents.base import AgentConfig, DeterministicConfig
from klperbench.agents.ddpg import DDPGConfig
from klperbench.agents.td3 import TD3Config
from klperbench.errors import ConfigError
from klperbench.replay.base import SampleContext
from klperbench.replay.kl import kl_score, mean_term, offpolicy_measure, trained_batch_diagnostics
from klperbench.replay.klper import KLPER, KLPERConfig
from klperbench.replay.storage import Storage
from klperbench.rl import diagnose


@pytest.mark.parametrize("agent,n,sigma", [("td3", 8, 0.2), ("ddpg", 4, 0.1), ("sac", 8, 0.2)])
def test_klper_defaults_follow_the_agent_from_the_strategy_side(compose, agent, n, sigma):
    cfg = compose([f"agent={agent}", "buffer=klper"])
    assert (cfg.buffer.n_candidates, cfg.buffer.sigma, cfg.log.kl_sigma) == (n, sigma, 0.1)  # the figures' reference
    assert not [k for k in cfg.agent if str(k).startswith("klper")]  # agents carry no KLPER fields
    assert compose([f"agent={agent}", "buffer=klper", "buffer.n_candidates=2"]).buffer.n_candidates == 2


def test_an_agent_without_klper_defaults_gets_no_other_agents_values(monkeypatch):
    from klperbench import config, registry

    registry.discover()
    assert config.klper_default("sigma", "ddpg") == 0.1  # each agent's own declaration
    monkeypatch.setitem(config.AGENT_KLPER_DEFAULTS, "plain", None)
    for key in ("n_candidates", "sigma"):
        with pytest.raises(
            ConfigError, match=f"agent 'plain' declares no KLPER default for {key} .*set buffer.n_candidates and buffer.sigma"
        ):
            config.klper_default(key, "plain")


def test_shared_agent_fields_are_declared_once():
    def defaults(cls):
        return {f.name: f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default for f in dataclasses.fields(cls)}

    base = defaults(AgentConfig)
    assert set(base) == {"name", "batch_size", "start_steps", "gamma", "tau", "hidden", "actor_lr", "critic_lr"}
    assert set(vars(DeterministicConfig)["__annotations__"]) == {"expl_noise"}  # TD3's and DDPG's, not SAC's
    base = defaults(DeterministicConfig)
    # TD3 declares only its own fields; DDPG only the shared fields whose defaults differ (the paper's)
    assert set(vars(TD3Config)["__annotations__"]) == {"name", "policy_noise", "noise_clip", "policy_delay"}
    ddpg_own = set(vars(DDPGConfig)["__annotations__"]) - {"name", "critic_weight_decay"}
    assert ddpg_own == {"hidden", "actor_lr", "critic_lr", "batch_size", "start_steps"}
    assert all(defaults(DDPGConfig)[k] != base[k] for k in ddpg_own)


def test_components_receive_typed_configs(compose, tmp_path):
    from klperbench.run.train import Trainer

    trainer = Trainer(compose(["env=pendulum", "buffer=klper", "buffer.capacity=1000", "agent.batch_size=8"]), tmp_path)
    try:
        assert type(trainer.agent.cfg) is TD3Config and type(trainer.strategy.cfg) is KLPERConfig
        assert isinstance(trainer.strategy.cfg.n_candidates, int) and isinstance(trainer.agent.cfg.gamma, float)
    finally:
        trainer.close_envs()


def test_klper_hands_over_the_trained_rows_gathered_once():
    rng = np.random.default_rng(0)
    s = Storage(200, 3, 2)
    for _ in range(200):
        s.add(rng.normal(size=3), rng.normal(size=2), float(rng.normal()), rng.normal(size=3), bool(rng.random() < 0.1))
    cfg = KLPERConfig(n_candidates=4, sigma=0.2, capacity=200)
    var = torch.full((2,), 0.2, dtype=torch.float64)
    ctx = SampleContext(lambda o: o[:, :2] * 0.1, torch.full((2,), 0.1), var, 0, 10)
    batch = KLPER(cfg, s, torch.Generator().manual_seed(1), seed=0).sample(16, ctx)
    again = s.get(batch.indices)
    for field in ("obs", "action", "reward", "next_obs", "terminated"):
        assert torch.equal(getattr(batch.data, field), getattr(again, field)), field
    # the diagnostics: KLPER's policy actions on the trained rows are used as they are (no actor pass)
    expl = torch.full((2,), 0.1)
    a_dot = ctx.policy(again.obs) - again.action
    assert torch.equal(batch.policy_actions, ctx.policy(again.obs))
    (inputs,) = diagnose([batch], [batch.data], [None], [SimpleNamespace(agent=SimpleNamespace(exploration_std=expl))])
    assert torch.equal(inputs[0], a_dot) and inputs[1] is expl
    expected = kl_score(a_dot.unsqueeze(0), var)[0]
    e = {k: v[0] for k, v in trained_batch_diagnostics(a_dot.unsqueeze(0), var, expl).items()}
    assert torch.equal(e["kl/trained_batch"], expected)
    assert batch.info["klper/selected_kl"].item() == pytest.approx(expected.item(), rel=1e-6)  # its own score, the same kappa
    mu = a_dot.double().mean(0)
    assert e["kl/trained_batch_mean_term"].item() == pytest.approx(0.5 * float((mu**2 / 0.2).sum()), rel=1e-12)
    assert (e["kl/trained_batch_mean_term"] + e["kl/trained_batch_spread_term"]).item() == pytest.approx(expected.item())
    assert e["offpolicy/trained_batch"].item() == pytest.approx(float((a_dot.double() ** 2 / expl.double() ** 2).mean()), rel=1e-12)


def test_offpolicy_measure_grows_with_the_mismatch_where_kl_does_not():
    """On-policy data (A_dot = -exploration noise) measures about 1; drifted data more, though the KL
    rule against sigma = 0.2 prefers it (docs/strategies.md, "What the KL rule prefers")."""
    g = torch.Generator().manual_seed(0)
    on_policy = 0.1 * torch.randn(1, 4096, 3, generator=g, dtype=torch.float64)
    drifted = 0.3 * torch.randn(1, 4096, 3, generator=g, dtype=torch.float64)
    std = torch.full((3,), 0.1, dtype=torch.float64)
    assert offpolicy_measure(on_policy, std).item() == pytest.approx(1.0, abs=0.05)
    assert offpolicy_measure(drifted, std).item() == pytest.approx(9.0, rel=0.05)
    var = torch.full((3,), 0.2, dtype=torch.float64)
    assert kl_score(drifted, var).item() < kl_score(on_policy, var).item()  # the rule picks the drifted batch
    assert mean_term(on_policy, var).item() == pytest.approx(0.0, abs=1e-3)


def test_storage_get_uses_fields_already_gathered():
    s = Storage(10, 2, 1)
    for i in range(10):
        s.add(np.full(2, i), np.full(1, -i), float(i), np.full(2, i + 1), False)
    idx = torch.tensor([3, 7])
    given = torch.zeros(2, 2)
    t = s.get(idx, obs=given)
    assert t.obs is given and t.reward.tolist() == [3.0, 7.0] and t.action[:, 0].tolist() == [-3.0, -7.0]


def test_a_batch_written_against_the_earlier_interface_still_builds():
    """Plugins wrote `Batch(indices, weights, info, kl)` (README before the strategy interface left
    KLPER's fields); `kl` is accepted in its old place and ignored, and the generic fields stay unset."""
    from klperbench.replay.base import Batch

    idx = torch.arange(4)
    for batch in (Batch(idx, None, {}, torch.tensor(0.5)), Batch(indices=idx, kl=None)):
        assert torch.equal(batch.indices, idx) and batch.weights is None and batch.info == {}
        assert batch.data is None and batch.policy_actions is None
        assert "kl" not in {f.name for f in dataclasses.fields(batch)}


@pytest.mark.parametrize(
    ("preset", "family_config"),
    [("hopper", "GymnasiumConfig"), ("cheetah-run", "DMCConfig"), ("fetch-reach-sparse", "RoboticsConfig")],
)
def test_each_env_is_typed_as_its_familys_config_composed_or_written_before_families(compose, preset, family_config):
    """A composed config's env is its family's Config; so is one loaded back from a config.yaml written
    when every family's keys stood in one flat schema (a resumed run's), the other families' unused keys
    dropped. A value another family's key was given (not its unused default) is still refused."""
    from omegaconf import OmegaConf

    from klperbench import registry
    from klperbench.config import typed_run
    from klperbench.envs import builtin

    cfg = compose([f"env={preset}"])
    classes = [registry.get(k, n) for k, n in (("agents", "td3"), ("strategies", "klper"), ("relabellers", "none"))]
    typed = typed_run(cfg, *(c.Config for c in classes))
    assert type(typed.env) is getattr(builtin, family_config)
    flat = {"id": None, "domain": None, "task": None, "kwargs": {}, "action_repeat": 1, "obs_keys": ["observation", "desired_goal"]}
    old = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    old.env = {**flat, **OmegaConf.to_container(cfg.env, resolve=False)}  # as config.yaml held it
    family = registry.get("families", cfg.env.family)
    assert typed_run(old, *(c.Config for c in classes), family.Config) == typed
    key, value = {"hopper": ("action_repeat", 2), "cheetah-run": ("id", "Walker2d-v5"), "fetch-reach-sparse": ("domain", "walker")}[preset]
    old.env[key] = value  # a key of another family, set: not an unused default, so not dropped
    with pytest.raises(Exception, match=key):
        typed_run(old, *(c.Config for c in classes), family.Config)
