"""The capability record (klperbench/capabilities.py): what each built-in agent offers and each
strategy needs, read from their declarations; declarations that contradict themselves are refused
naming what is missing; check_pairing refuses what a pairing lacks (the plugin agent's cases, through
the command line and the Python API, are in test_agent_plugin.py)."""

import pytest
from conftest import AGENTS

from klperbench import capabilities, registry
from klperbench.agents.base import Agent
from klperbench.errors import ConfigError
from klperbench.replay.base import Series, Strategy

ALL = {"stacked", "custom_losses", "td_errors", "exploration_std", "n_step_returns"}


@pytest.mark.parametrize("name", AGENTS)
def test_the_built_in_agents_offer_everything(name):
    record = capabilities.of_agent(registry.get("agents", name))
    assert record.offers == ALL and record.precisions == ("fp32", "bf16", "fp64")


def test_each_strategy_needs_what_it_declares():
    needs = {name: capabilities.of_strategy(registry.get("strategies", name)).needs for name in registry.discover()["strategies"]}
    assert needs["lap"] == needs["pal"] == {"custom_losses"} and needs["laber"] == {"td_errors"}
    assert all(not v for k, v in needs.items() if k not in ("lap", "pal", "laber"))
    proposes = {n for n in needs if capabilities.of_strategy(registry.get("strategies", n)).proposes}
    assert {"klper", "klper_max", "klper_random", "klper_true_noise"} <= proposes and "uniform" not in proposes


class Bare(Agent):
    """The required methods only (inherited stubs): offers nothing."""


def test_a_bare_agent_offers_nothing_and_each_need_is_refused_by_name():
    from omegaconf import OmegaConf

    assert capabilities.of_agent(Bare).offers == frozenset()
    for buffer, said in (
        ("lap", "buffer=lap trains the critics on its own loss, which agent 'bare' (test) does not take"),
        ("laber", "buffer=laber scores candidates by the critics' TD errors, which agent 'bare' (test) does not give"),
    ):
        cfg = OmegaConf.create({"agent": {"name": "bare"}, "buffer": {"name": buffer}, "precision": "fp32"})
        with pytest.raises(ConfigError, match=said.replace("(", r"\(").replace(")", r"\)")):
            capabilities.check_pairing(Bare, registry.get("strategies", buffer), cfg, agent="agent 'bare' (test)")
    fine = OmegaConf.create({"agent": {"name": "bare"}, "buffer": {"name": "uniform", "n_step": 1}, "precision": "fp32"})
    capabilities.check_pairing(Bare, registry.get("strategies", "uniform"), fine)  # nothing asked: nothing refused


@pytest.mark.parametrize(
    ("attributes", "said"),
    [
        (
            {"update_stack": classmethod(lambda cls, *a: None)},
            "Half declares a stacked update (update_stack) but lacks stack_members, explore_stack",
        ),
        ({"custom_losses": "yes"}, "Half.custom_losses must be True or False, got 'yes'"),
        ({"precisions": ("fp16",)}, "Half.precisions must be a tuple holding fp32 and any of fp32, bf16, fp64"),
        ({"precisions": ("fp32", "fp64")}, "Half declares precision fp64 but lacks the method to_dtype"),
    ],
)
def test_a_declaration_that_contradicts_itself_marks_the_plugin_broken(attributes, said):
    half = type("Half", (Agent,), {**attributes, "__qualname__": "Half"})
    with pytest.raises(capabilities.DeclarationError, match=said.replace("(", r"\(").replace(")", r"\)")):
        capabilities.of_agent(half)
    assert said in registry._check_interface("agents", half)


@pytest.mark.parametrize(
    ("attributes", "said"),
    [
        ({"needs_td_errors": 1}, "Odd.needs_td_errors must be True or False, got 1"),
        (
            {"diagnostics": classmethod(lambda cls: [{"path": "odd"}])},
            "Odd.diagnostics() declares {'path': 'odd'}, which is neither of klperbench.replay.base's Series and Histogram",
        ),
        (
            {"diagnostics": classmethod(lambda cls: [Series("odd/x", "x", "median")])},
            "Odd.diagnostics() raised ValueError: Series('odd/x'): against_median is 'ratio', 'difference' or None, not 'median'",
        ),
    ],
)
def test_a_strategy_whose_declarations_do_not_hold_is_a_broken_plugin(attributes, said):
    """Its line names the class and what is wrong (the registry lists it as broken; the others stay)."""
    odd = type("Odd", (Strategy,), {**attributes, "__qualname__": "Odd", "sample": lambda self, n, ctx: None})
    with pytest.raises(capabilities.DeclarationError) as e:
        capabilities.of_strategy(odd)
    assert str(e.value) == said and registry._check_interface("strategies", odd) == said


def test_an_actor_critic_that_writes_no_stacked_update_or_td_errors_does_not_offer_them():
    """ActorCritic's stacked methods raise NotImplementedError: a subclass that leaves update_stack
    out is a broken stacked declaration, one that leaves td_errors_stack out does not offer td_errors
    (so buffer=laber is refused before it starts, not by a NotImplementedError mid-run)."""
    from klperbench.agents.base import DeterministicActorCritic

    no_update = type("NoUpdate", (DeterministicActorCritic,), {"__qualname__": "NoUpdate"})
    with pytest.raises(
        capabilities.DeclarationError, match="NoUpdate declares a stacked update .* but lacks update_stack, td_errors_stack"
    ):
        capabilities.of_agent(no_update)
    no_td = type("NoTD", (DeterministicActorCritic,), {"__qualname__": "NoTD", "update_stack": classmethod(lambda cls, *a: None)})
    with pytest.raises(capabilities.DeclarationError, match="NoTD declares a stacked update .* but lacks td_errors_stack"):
        capabilities.of_agent(no_td)
    td3 = capabilities.of_agent(registry.get("agents", "td3"))
    assert td3.has("td_errors") and td3.has("stacked")


@pytest.mark.parametrize(
    ("base", "attribute", "said"),
    [
        (
            Agent,
            "n_step_return",
            "Typo.n_step_return is not a declaration klperbench reads (did you mean n_step_returns?); the declarations: ",
        ),
        (Agent, "custom_loss", "Typo.custom_loss is not a declaration klperbench reads (did you mean custom_losses?)"),
        (Strategy, "need_td_errors", "Typo.need_td_errors is not a declaration klperbench reads (did you mean needs_td_errors?)"),
    ],
)
def test_a_misspelt_declaration_marks_the_plugin_broken_naming_the_declarations(base, attribute, said):
    """A typo would otherwise declare nothing, silently (the agent would be refused LAP, the strategy
    would never get its TD errors): the registry lists the plugin broken with the valid names."""
    extra = {"sample": lambda self, n, ctx: None} if base is Strategy else {}
    typo = type("Typo", (base,), {attribute: True, "__qualname__": "Typo", "__module__": "a_plugin", **extra})
    kind = "strategies" if base is Strategy else "agents"
    assert said in registry._check_interface(kind, typo)
    words = capabilities.AGENT_DECLARATIONS if base is Agent else capabilities.STRATEGY_DECLARATIONS
    assert registry._check_interface(kind, typo).endswith(", ".join(words))
