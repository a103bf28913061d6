"""What an agent offers and a strategy needs of it, read once per class from what it declares, and
the one check of a pairing (`check_pairing`), which the preflight and `TrainingRun` both call: composing a
config and building a `Trainer` refuses the pairs the command line refuses, with the same message.

| capability | an agent offers it by | who needs it |
|---|---|---|
| stacked | the class methods of STACK_METHODS (agents/stack.py) | an ensemble trains it batched (member.Group), else one by one |
| custom_losses | `custom_losses = True` (update's per_sample argument) | a strategy with its own `critic_loss` (LAP, PAL) |
| td_errors | the method `td_errors` | a strategy with `needs_td_errors = True` (LaBER) |
| exploration_std | overriding the `exploration_std` property | `buffer.reference=exploration_noise` (klper_true_noise) |
| n_step_returns | `n_step_returns = True` | `buffer.n_step` > 1 |
| precisions | `precisions = ("fp32", ...)` | `precision=`, `scoring_precision=` |

A strategy's side: `needs_td_errors`, an own `critic_loss`, `propose`/`choose` (its scoring pass runs
batched over a group), and its declared `diagnostics()` and `views()`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from klperbench.agents.base import ActorCritic, Agent
from klperbench.agents.stack import PRECISIONS
from klperbench.errors import ConfigError
from klperbench.replay.base import Histogram, Series, Strategy

STACK_METHODS = ("stack_members", "update_stack", "explore_stack", "act_stack", "td_errors_stack")
AGENT_CAPABILITIES = ("stacked", "custom_losses", "td_errors", "exploration_std", "n_step_returns")


@dataclass(frozen=True)
class AgentRecord:
    """An agent class's declarations: what it offers (AGENT_CAPABILITIES), its precisions, its KLPER defaults."""

    name: str
    offers: frozenset
    precisions: tuple
    klper_defaults: dict | None

    def has(self, capability: str) -> bool:
        return capability in self.offers


@dataclass(frozen=True)
class StrategyRecord:
    """A strategy class's declarations: what it needs of the agent, whether it splits its sampling into
    propose/choose, and the series and views it declares (replay/base.py)."""

    name: str
    needs: frozenset
    proposes: bool
    diagnostics: tuple
    views: tuple


class DeclarationError(ValueError):
    """A class that declares a capability inconsistently (the registry marks its plugin broken)."""


# What an agent or a strategy may declare (beyond its interface's methods): a class attribute a letter
# or two from one of these is a misspelt declaration, which would silently declare nothing.
AGENT_DECLARATIONS = ("custom_losses", "n_step_returns", "precisions", "klper_defaults", "exploration_std", "to_dtype", "td_errors")
STRATEGY_DECLARATIONS = ("needs_td_errors", "diagnostics", "views", "critic_loss", "propose", "choose", "batched_info")


def check_spelling(cls: type, declarations: tuple[str, ...]) -> None:
    """DeclarationError for a class attribute of `cls` (its own classes', not its bases') that is not a
    declaration but nearly one (`n_step_return`, `need_td_errors`), naming the valid declarations."""
    import difflib

    bases = ("klperbench.agents.base", "klperbench.replay.base", "builtins")  # the base classes' own names are their interface
    own = {k for c in cls.__mro__ if c.__module__ not in bases for k in vars(c) if not k.startswith("_")}
    for key in sorted(own - set(declarations)):
        near = difflib.get_close_matches(key, declarations, n=1, cutoff=0.85)
        if near:
            raise DeclarationError(
                f"{cls.__qualname__}.{key} is not a declaration klperbench reads (did you mean {near[0]}?); "
                f"the declarations: {', '.join(declarations)}"
            )


def _defined_by(cls: type, method: str) -> type | None:
    return next((c for c in cls.__mro__ if method in vars(c)), None)


def _stub(cls: type, method: str) -> bool:
    """Whether `method` is ActorCritic's own, which raises NotImplementedError: a subclass that does not
    write it does not offer what it stands for."""
    return _defined_by(cls, method) is ActorCritic and method in ("update_stack", "act_stack", "explore_stack", "td_errors_stack")


@functools.cache
def of_agent(cls: type) -> AgentRecord:
    """The record of an agent class; DeclarationError naming what is inconsistent."""
    name = cls.__qualname__
    check_spelling(cls, AGENT_DECLARATIONS)
    stack = [m for m in STACK_METHODS if callable(getattr(cls, m, None)) and not _stub(cls, m)]
    if stack and len(stack) < len(STACK_METHODS):
        missing = ", ".join(m for m in STACK_METHODS if m not in stack)
        raise DeclarationError(f"{name} declares a stacked update ({', '.join(stack)}) but lacks {missing}")
    for flag in ("custom_losses", "n_step_returns"):
        if not isinstance(getattr(cls, flag, False), bool):
            raise DeclarationError(f"{name}.{flag} must be True or False, got {getattr(cls, flag)!r}")
    precisions = getattr(cls, "precisions", ("fp32",))
    if not isinstance(precisions, tuple) or not set(precisions) <= set(PRECISIONS) or "fp32" not in precisions:
        raise DeclarationError(f"{name}.precisions must be a tuple holding fp32 and any of {', '.join(PRECISIONS)}, got {precisions!r}")
    if "fp64" in precisions and not callable(getattr(cls, "to_dtype", None)):
        raise DeclarationError(f"{name} declares precision fp64 but lacks the method to_dtype")
    defaults = getattr(cls, "klper_defaults", None)
    if defaults is not None and (not isinstance(defaults, dict) or set(defaults) != {"n_candidates", "sigma"}):
        raise DeclarationError(f"{name}.klper_defaults must be None or a dict with n_candidates and sigma, got {defaults!r}")
    offers = {
        "stacked": bool(stack),
        "custom_losses": getattr(cls, "custom_losses", False),
        "td_errors": callable(getattr(cls, "td_errors", None))
        and not (_stub(cls, "td_errors_stack") and _defined_by(cls, "td_errors") is ActorCritic),
        "exploration_std": getattr(cls, "exploration_std", None) not in (None, Agent.exploration_std),
        "n_step_returns": getattr(cls, "n_step_returns", False),
    }
    return AgentRecord(name, frozenset(k for k, v in offers.items() if v), precisions, defaults)


@functools.cache
def of_strategy(cls: type) -> StrategyRecord:
    """The record of a strategy class (a Strategy subclass or a class with its interface)."""
    check_spelling(cls, STRATEGY_DECLARATIONS)
    own_loss = getattr(cls, "critic_loss", None) not in (None, Strategy.critic_loss)
    if not isinstance(getattr(cls, "needs_td_errors", False), bool):
        raise DeclarationError(f"{cls.__qualname__}.needs_td_errors must be True or False, got {cls.needs_td_errors!r}")
    needs = {"custom_losses": own_loss, "td_errors": cls.needs_td_errors if hasattr(cls, "needs_td_errors") else False}
    diagnostics = _declared(cls, "diagnostics")
    kinds = (Series, Histogram)
    odd = [d for d in diagnostics if not isinstance(d, kinds)]
    if odd:
        raise DeclarationError(
            f"{cls.__qualname__}.diagnostics() declares {odd[0]!r}, which is neither of klperbench.replay.base's Series and Histogram"
        )
    views = _declared(cls, "views")
    return StrategyRecord(
        cls.__qualname__, frozenset(k for k, v in needs.items() if v), callable(getattr(cls, "propose", None)), diagnostics, views
    )


def _declared(cls: type, method: str) -> tuple:
    """What the classmethod `method` returns, as a tuple; DeclarationError naming it where it raises."""
    try:
        return tuple(getattr(cls, method, lambda: [])())
    except Exception as e:
        raise DeclarationError(f"{cls.__qualname__}.{method}() raised {type(e).__name__}: {e}") from None


NEEDS_WORDS = {
    "custom_losses": (
        "trains the critics on its own loss, which",
        "does not take (its class attribute custom_losses, and update's per_sample argument)",
    ),
    "td_errors": ("scores candidates by the critics' TD errors, which", "does not give (its method td_errors)"),
}


def check_pairing(agent_cls: type, strategy_cls: type, cfg: Any, agent: str | None = None) -> None:
    """ConfigError where this run asks its agent for what it does not offer: a precision outside its
    `precisions`, a strategy's need, klper_true_noise's reference, n-step targets. `cfg` is the run's
    config (typed or a DictConfig); `agent` how messages name it (default: its name and class)."""
    a, s = of_agent(agent_cls), of_strategy(strategy_cls)
    name = agent or f"agent {cfg.agent.name!r} ({agent_cls.__name__})"
    for key in ("precision", "scoring_precision"):
        value = cfg.get(key) if hasattr(cfg, "get") else getattr(cfg, key, None)
        if value is not None and str(value) not in a.precisions:
            raise ConfigError(f"{key}={value}: {name} trains in {', '.join(a.precisions)} only (its class attribute precisions)")
    for need in sorted(s.needs - a.offers):
        does, lacks = NEEDS_WORDS[need]
        raise ConfigError(f"buffer={cfg.buffer.name} {does} {name} {lacks}")
    reference = cfg.buffer.get("reference") if hasattr(cfg.buffer, "get") else getattr(cfg.buffer, "reference", None)
    if reference == "exploration_noise" and not a.has("exploration_std"):
        raise ConfigError(
            f"buffer.reference=exploration_noise needs the agent's exploration_std, which {name} does not declare: "
            "use buffer.reference=isotropic"
        )
    n_step = int(cfg.buffer.get("n_step", 1) if hasattr(cfg.buffer, "get") else getattr(cfg.buffer, "n_step", 1))
    if n_step > 1 and not a.has("n_step_returns"):
        raise ConfigError(
            f"buffer.n_step={n_step}: {name} does not declare n-step targets (its class attribute "
            "n_step_returns: update and td_errors bootstrap with gamma ** Transitions.n_steps); use buffer.n_step=1"
        )
