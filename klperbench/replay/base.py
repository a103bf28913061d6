"""The Strategy interface: which stored transitions each update trains on, with what loss weights.

A strategy sees the storage (read-only) and a SampleContext (what it may know about the agent), never
the agent itself. The training loop calls, in order, per environment step and update:

    storage.add(...)                 -> row index i
    strategy.on_add(i)               # e.g. PER: new rows enter at the maximum priority
    batch = strategy.sample(b, ctx)  # Batch(indices, weights, info, data, policy_actions)
    result = agent.update(storage.get(batch.indices), batch.weights)
    strategy.update(batch.indices, result.td_error)   # e.g. PER: new priorities |delta| + eps

and, inside the update, `strategy.critic_loss(td)` for the per-sample critic loss (LAP, PAL; default
the squared TD error).

Each strategy declares its parameters as a dataclass `Config` (a `name` field plus its own), which
becomes the Hydra config node `buffer=<entry-point name>`; its fields are settable from the command
line as `buffer.<field>=...`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import InitVar, dataclass, field
from typing import Any, ClassVar

import torch

from klperbench.replay.storage import Storage, Transitions


@dataclass
class StrategyConfig:
    """Fields every strategy config has. Subclass it to add a strategy's own parameters."""

    name: str = "uniform"
    capacity: int = 1_000_000
    # n-step returns: each sampled row's target sums the rewards of the next n rows of its episode
    # and bootstraps with gamma^n (replay/rows.py); 1 is the one-step target of every paper here.
    n_step: int = 1


@dataclass
class SampleContext:
    """What a strategy may use from the agent and the run at sampling time.

    policy: the current deterministic actor (a stochastic policy's median action), obs (n, m) -> actions
        (n, l) in the environment's action units, called without gradients.
    exploration_std: (l,) the spread of the behaviour action around the policy's action per dimension,
        in action units (TD3, DDPG: the exploration noise's std; SAC: its policy's spread on the last
        trained batch, agents/sac.py), or None where the agent declares none.
    diagnostic_var: (l,) reference variance of the KL diagnostic logged for every strategy.
    step, total_steps: the environment step now and the run's budget (for schedules such as PER's beta).
    action_scale: (l,) half the action range per dimension (TD3's max_action), for strategies that
        measure actions in units of it; None where the caller does not know it (ones are then assumed).
    td_errors: the agent's max_j |Q_j(s, a) - y| of transitions (n rows) -> (n,), without gradients
        (agents/base.py, `td_errors`), or None where the agent declares none.
    warmup_steps: the run's random-action steps (train.start_steps): the rows stored at env steps below
        it hold uniform-random actions.
    """

    policy: Callable[[torch.Tensor], torch.Tensor]
    exploration_std: torch.Tensor | None
    diagnostic_var: torch.Tensor
    step: int
    total_steps: int
    action_scale: torch.Tensor | None = None
    td_errors: Callable[[Transitions], torch.Tensor] | None = None
    warmup_steps: int = 0


@dataclass
class Batch:
    """A strategy's choice for one update.

    indices: (b,) long tensor of storage rows.
    weights: (b,) loss weights, or None for equal weights.
    info: tensors to log (scalars, or 1-D like KLPER's candidate scores), keyed by name.
    data: the trained rows if the strategy gathered them already (`storage.get(indices, obs=...)`);
        None makes the loop gather them. Either way each row is gathered once.
    policy_actions: (b, l) ctx.policy(obs) of the trained rows if the strategy computed it (a strategy
        that scores candidates by the policy's actions, as KLPER does); the loop's KL diagnostic then
        uses it instead of the update's actor pass, so every update has a point.
    deferred: the inputs of scalar series the strategy computes later, for many updates at once, with
        its `batched_info` (at the run's next flush): for diagnostics of a few dozen small tensor ops,
        which cost several times less per update batched (recording/metrics.MetricBuffer). None: none.
    kl: accepted for plugins written against the earlier interface (`Batch(indices, kl=None)`) and
        ignored: the loop computes every trained batch's KL diagnostic itself.
    """

    indices: torch.Tensor
    weights: torch.Tensor | None = None
    info: dict[str, torch.Tensor] = field(default_factory=dict)
    kl: InitVar[torch.Tensor | None] = None
    data: Transitions | None = None
    policy_actions: torch.Tensor | None = None
    deferred: tuple | None = None

    def __post_init__(self, kl: torch.Tensor | None) -> None:
        pass  # `kl` is not kept (see the class doc)


@dataclass(frozen=True)
class Series:
    """A strategy's scalar series, declared: every 0-d `Batch.info` key under `path` ("per" for
    "per/beta", ...) is recorded, and the recording's layout draws them in one view titled `title`.
    The report draws them too, per task with their seed spread: one panel per key, or, with
    `against_median` ("ratio" or "difference"), `<path>/selected` against `<path>/median` in one
    figure with its level of no difference (1 or 0) and `reading`, what a value below it means."""

    path: str
    title: str
    against_median: str | None = None
    reading: str = ""

    def __post_init__(self) -> None:
        if self.against_median not in (None, "ratio", "difference"):
            raise ValueError(f"Series({self.path!r}): against_median is 'ratio', 'difference' or None, not {self.against_median!r}")


@dataclass(frozen=True)
class Histogram:
    """A strategy's 1-D `Batch.info` key, declared: its values are pooled over log.histogram_every
    updates and recorded as a histogram (`<key>_hist`) with its 5/25/50/75/95% quantiles
    (`<key>_quantiles/qNN`), drawn in two views titled `title` and `quantiles_title`; the report draws
    the quantiles, one panel each, with their seed spread."""

    key: str
    title: str
    quantiles_title: str


@dataclass
class Proposal:
    """The first half of a sample that scores candidates: `states` (n, m) to run the policy on (KLPER),
    or `transitions` (n rows) for the agent's critics to score by their TD errors (LaBER), and whatever
    the strategy needs to finish (`payload`). The group scores every member's proposal in one batched
    pass (rl.sample) and hands the scores to `choose`: the policy's actions (n, l), or the TD errors (n,)."""

    states: torch.Tensor | None = None
    payload: dict = field(default_factory=dict)
    transitions: Transitions | None = None


class Strategy:
    """Base class of replay strategies. Subclasses implement `sample`; the hooks default to no-ops.

    A strategy that scores candidates it drew may split `sample` into `propose` (returns a Proposal)
    and `choose(proposal, scores, ctx)`: scores = ctx.policy(proposal.states) for states, or
    ctx.td_errors(proposal.transitions) for transitions, with sample = choose(propose(...), scores).
    An ensemble then scores all such members in one batched pass (rl.py); a strategy with `sample`
    alone works everywhere.
    """

    Config: ClassVar[type] = StrategyConfig

    def __init__(self, cfg: Any, storage: Storage, generator: torch.Generator, seed: int):
        self.cfg = cfg
        self.storage = storage
        self.generator = generator  # torch generator on the storage's device, seeded from the run seed
        self.seed = seed  # for strategies that keep their own (e.g. numpy) generators

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Raise klperbench.errors.ConfigError for impossible parameter values (default: none).

        Called once by each door a run comes through: the command line's preflight, for every job
        before any run starts (so a bad value in a sweep is refused before anything is written), and
        TrainingRun, before the run is built (compose + Trainer in Python). `__init__` need not repeat it.
        """

    @classmethod
    def diagnostics(cls) -> list:
        """This strategy's own series, declared (`Series`, `Histogram`): what to record beyond its 0-d
        info keys and how the recording's layout shows them; the logging layer makes the views."""
        return []

    @classmethod
    def views(cls) -> list:
        """Rerun blueprint views for this strategy's series: the older way to lay them out, still
        honoured beside `diagnostics` (a plugin's views are added to the layout as they are)."""
        return []

    @staticmethod
    def batched_info(deferred: list[tuple]) -> dict[str, torch.Tensor]:
        """The series of n updates' `Batch.deferred` inputs, computed at once: {name: (n,) tensor},
        recorded at those updates' steps as 0-d `info` values would be (default: none)."""
        return {}

    def on_add(self, index: int) -> None:
        """Called after each transition is written at row `index`."""

    def sample(self, batch_size: int, ctx: SampleContext) -> Batch:
        raise NotImplementedError

    def update(self, indices: torch.Tensor, td_error: torch.Tensor) -> None:
        """Called after each update with the per-sample TD errors of the trained batch."""

    def critic_loss(self, td: torch.Tensor) -> torch.Tensor:
        """The per-sample critic loss of the trained batch: td (C, b), Q_j(s_i, a_i) - y_i of the agent's
        C critics (TD3 and SAC 2, DDPG 1), -> (b,), summed over the critics; the agent minimises
        mean_i w_i loss_i (SAC with its 1/2). The default, sum_j td_ji^2, is the squared TD error; a
        strategy that overrides it (LAP's Huber loss, PAL's) changes the loss, and only for its own member."""
        return td.pow(2).sum(0)

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])


def uniform_indices(storage: Storage, n: int, generator: torch.Generator) -> torch.Tensor:
    """n row indices drawn uniformly with replacement from the filled part of the storage."""
    return torch.randint(0, len(storage), (n,), generator=generator, device=storage.device)


REQUIRED_METHODS = ("sample", "on_add", "update", "state_dict", "load_state_dict")
