"""Typed schema of a run, stored in Hydra's ConfigStore; conf/config.yaml builds on it. The bottom
of the configuration layers: it imports no klperbench module above the components (envs, replay).

The public keys (those a user is expected to set) are listed once, in PUBLIC_KEYS below, and rendered
into `klperbench --help` and README.md's table (tests/cli/test_cli.py checks both).
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import II, MISSING, OmegaConf, open_dict

from klperbench.envs.family import EnvConfig
from klperbench.errors import ConfigError
from klperbench.replay.relabel import RelabelConfig


@dataclass
class TrainConfig:
    total_steps: int = 1_000_000
    # Uniform-random actions before learning starts; follows the agent (DDPG 10k, TD3 25k) unless the
    # env config sets its own.
    start_steps: int = II("kb_first:${env.start_steps},${agent.start_steps}")
    eval_every: int = 5_000
    eval_episodes: int = 5
    # Checkpoints (checkpoint.py): every this many env steps (0: never) and at least every this many
    # minutes (0: no time limit); the newest `checkpoint_keep` are kept, and all are deleted once the
    # run finishes. A preemption signal (SIGTERM, SIGUSR1, SIGUSR2) always writes one.
    checkpoint_every: int = 50_000
    checkpoint_every_minutes: float = 30.0
    checkpoint_keep: int = 1


@dataclass
class LogConfig:
    flush_every: int = 1_000  # environment steps between buffered writes to the recording
    histogram_every: int = 1_000  # updates per KLPER candidate-KL histogram (scores pooled over them)
    histogram_bins: int = 30
    # Reference variance of the KL diagnostic logged for every strategy: 0.1 for every agent, the
    # reference both of the paper's KL figures state ("KL to N(0, 0.1 I)", Figs. 2 and 4), so TD3 runs
    # can be set beside the paper's TD3 figure. (KLPER's own TD3 reference, sigma=0.2, is another.)
    kl_sigma: float = 0.1
    progress: str = "auto"  # auto (bar on a terminal, log lines otherwise), bar, lines, none
    progress_every_s: float = 30.0  # seconds between log lines when not on a terminal


@dataclass
class RunConfig:
    defaults: list[Any] = field(default_factory=lambda: ["_self_"])
    seed: int = 0
    device: str = "cpu"  # cpu, cuda or auto
    # torch threads. 1 by default for every run: TD3's 256-wide layers gain little from a second thread
    # on an idle 2-core machine and lose several-fold when other work shares the cores
    # (benchmarks/README.md, "Threads"). null: torch's default (one per core).
    threads: int | None = 1
    # fp32, or bf16: autocast on the update's forward passes (weights, Adam state and the KL scores
    # stay fp32/float64). Off by default: it needs bf16 instructions, and its learning is compared with fp32
    # at 3 seeds only, which shows no equivalence (docs/ensembles.md). fp64: every
    # network in float64, the verification mode (an ensemble member equals its solo run).
    precision: str = "fp32"
    # The precision of the policy passes that only rank candidates (KLPER's scoring pass over its N*b
    # states; a strategy's SampleContext.policy): null = `precision`. bf16 under precision=fp32 almost
    # always picks the candidate fp32 scoring picks, at a fraction of the pass's cost, while every pass
    # that trains stays fp32 (docs/ensembles.md); needs bf16 instructions, as precision=bf16.
    scoring_precision: str | None = None
    deterministic: bool = True  # torch.use_deterministic_algorithms (same seed, same run)
    # A run directory (or a sweep directory) to continue: its own overrides are used (klperbench/cli/overrides.py)
    resume: str | None = None
    agent: Any = MISSING
    buffer: Any = MISSING
    # hindsight relabelling of goal tasks' rows (replay/relabel.py): `none`, or `her` (replay/her.py)
    relabel: Any = MISSING
    # the task family's Config (envs/family.py): each env preset starts from its family's (conf/env/*.yaml:
    # /env_family/<family>, which registry.register_configs stores)
    env: Any = MISSING
    train: TrainConfig = field(default_factory=TrainConfig)
    log: LogConfig = field(default_factory=LogConfig)

    @property
    def strategy(self) -> Any:
        """The replay strategy's typed config (its Config dataclass). The command line names the group
        `buffer` (`buffer=klper`, `buffer.capacity=...`: the user's word, kept); the code says strategy
        for what chooses the rows and Storage (replay/storage.py) for what holds them."""
        return self.buffer


PUBLIC_KEYS: tuple[tuple[str, str], ...] = (
    ("seed", "the run's seed; under -m, seed=A-B (inclusive) or A,B,C"),
    ("device", "cpu, cuda, cuda:N or auto"),
    ("threads", "torch threads per run: 1 by default (on a shared 2-core machine a second thread loses several-fold); null: one per core"),
    ("train.total_steps", "environment steps (1e6 works)"),
    ("train.start_steps", "uniform random actions before the first update"),
    ("train.eval_every", "environment steps between evaluations"),
    ("train.eval_episodes", "episodes per evaluation"),
    ("train.checkpoint_every", "environment steps between checkpoints (0: off)"),
    ("train.checkpoint_every_minutes", "minutes between checkpoints, whichever comes first"),
    ("train.checkpoint_keep", "checkpoints kept"),
    ("agent.batch_size", "transitions per update"),
    ("buffer.capacity", "transitions the replay buffer holds"),
    ("buffer.n_candidates", "KLPER's candidate batches per update (N)"),
    ("buffer.sigma", "KLPER's reference N(0, sigma I) for A_dot = pi(s) - a: sigma is a variance per action dimension"),
    ("buffer.n_step", "n-step returns for every strategy: rewards summed over n rows of an episode (1: one-step)"),
    ("relabel", "none, or her: hindsight relabelling on goal tasks (klperbench-tasks lists them)"),
    ("relabel.goal_selection", "under relabel=her: future (default), final or episode"),
    ("relabel.fraction", "under relabel=her: share of sampled rows given an achieved goal (0.8: k = 4)"),
    ("precision", "fp32 (default); bf16: forward passes under autocast (bf16 instructions or a GPU); fp64: verification"),
    ("scoring_precision", "unset: as precision; bf16: KLPER's scoring pass alone in bf16"),
    ("resume", "a run directory, or a sweep directory, to continue from its newest checkpoints"),
    ("hydra.launcher.max_members", "under hydra/launcher=ensemble: runs per group at most"),
    ("hydra.launcher.groups_at_once", "under hydra/launcher=ensemble: groups training at once"),
)


def public_keys_text(indent: str = "  ") -> str:
    """PUBLIC_KEYS for `klperbench --help`: one key a line."""
    width = max(len(k) for k, _ in PUBLIC_KEYS)
    return "\n".join(f"{indent}{k.ljust(width)}  {what}" for k, what in PUBLIC_KEYS)


def public_keys_markdown() -> str:
    """PUBLIC_KEYS as README.md's table."""
    return "\n".join(["| key | what it sets |", "|---|---|", *(f"| `{k}` | {what} |" for k, what in PUBLIC_KEYS)])


def top_level_keys() -> list[str]:
    """The keys a command line sets at the top: RunConfig's fields and the config groups it composes."""
    return [f.name for f in dataclasses.fields(RunConfig) if f.name != "defaults"] + ["experiment", "klper_reference", "budget"]


def scoring_precision(run: Any) -> str:
    """The precision candidates are ranked in: `scoring_precision`, or the run's `precision` where unset."""
    return run.scoring_precision or run.precision


def _first_set(*values):
    """Resolver kb_first: the first value that is not None."""
    return next((v for v in values if v is not None), None)


def _job_tag(override_dirname: str) -> str:
    """Resolver kb_tag: '_<overrides>' of the agent/buffer/relabel/env keys, for run directory names.

    The run's strategy, env and seed are always in the name; overrides of their parameters (an
    ablation's buffer.n_candidates=4, say) are appended so that sweep jobs are told apart by eye.
    """
    parts: list[str] = []
    for token in override_dirname.split(","):
        if "=" in token or not parts:
            parts.append(token)
        else:
            parts[-1] += "," + token  # a comma inside a value, e.g. a list
    kept = [p for p in parts if p.split("=", 1)[0].lstrip("+~").startswith(("agent.", "buffer.", "env.", "relabel."))]
    tag = ",".join(kept).replace("/", "_")
    return f"_{tag[:96]}" if tag else ""


# Each agent's `klper_defaults` by agent name ({"n_candidates": N, "sigma": sigma}, or None where it
# declares none), filled by registry.discover; read by the resolver kb_klper_default.
AGENT_KLPER_DEFAULTS: dict[str, dict | None] = {}
AGENT_DISCOVERY: list = []  # registry.discover, put here when registry is imported: a job process resolves
# its config before anything else has discovered the agents


def klper_default(key: str, agent_name: str):
    """Resolver kb_klper_default: the agent's declared KLPER value of `key` (n_candidates, sigma),
    never another agent's; a ConfigError naming the keys to set where it declares none."""
    if str(agent_name) not in AGENT_KLPER_DEFAULTS:
        for discover in AGENT_DISCOVERY:
            discover()
    defaults = AGENT_KLPER_DEFAULTS.get(str(agent_name))
    if not defaults or key not in defaults:
        raise ConfigError(
            f"agent {agent_name!r} declares no KLPER default for {key} (its class attribute klper_defaults): "
            "set buffer.n_candidates and buffer.sigma"
        )
    return defaults[key]


JOB_DIGITS = "KLPERBENCH_JOB_DIGITS"  # set by the preflight: the digits of a sweep's largest job number


def _job_number(num) -> str:
    """Resolver kb_job_num: a sweep job's number zero-padded to the sweep's width (00 ... 14), so its
    directories list in job order; unpadded where the variable is unset (a sweep begun before it)."""
    return str(num).zfill(int(os.environ.get(JOB_DIGITS) or 1))


def _relabel_part(name: str) -> str:
    """Resolver kb_relabel: '_<name>' of a relabeller in run directory names, '' for none."""
    return "" if str(name) == "none" else f"_{_path_safe(name)}"


def _path_safe(name: str) -> str:
    """Resolver kb_safe: a name usable as one path component (env ids may hold '/')."""
    return str(name).replace("/", "_").replace(" ", "_")


def register_resolvers() -> None:
    """The resolvers the run config uses (conf/*.yaml and the schema's defaults)."""
    resolvers = (
        ("kb_first", _first_set),
        ("kb_tag", _job_tag),
        ("kb_safe", _path_safe),
        ("kb_klper_default", klper_default),
        ("kb_relabel", _relabel_part),
        ("kb_job_num", _job_number),
    )
    for name, fn in resolvers:
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


register_resolvers()


def typed_run(
    cfg: Any, agent_config: type, strategy_config: type, relabel_config: type | None = None, env_config: type | None = None
) -> RunConfig:
    """The run config as dataclass instances (RunConfig, the agent's, the strategy's and the task
    family's Config), interpolations resolved and every value checked against its declared type.

    `cfg` may be the composed config or one loaded back from YAML (a sweep job's): it is merged onto
    the schema, so either way components receive the same typed objects. A config written before task
    families declared their own keys (a resumed run's) holds every family's keys: those another family
    has, at the value they were written with when unused, are dropped.
    """
    relabel = (relabel_config or RelabelConfig)()
    composed = OmegaConf.get_type(cfg, "env") if "env" in cfg else None  # a composed config's env is its family's Config
    env = (env_config or (composed if dataclasses.is_dataclass(composed) else EnvConfig))()
    schema = OmegaConf.structured(RunConfig(agent=agent_config(), buffer=strategy_config(), relabel=relabel, env=env))
    if "relabel" not in cfg:  # a config written before relabelling (a resumed run's): none
        cfg = OmegaConf.merge(cfg, {"relabel": {"name": "none"}})
    written = "env" in cfg and not dataclasses.is_dataclass(OmegaConf.get_type(cfg, "env"))  # loaded from YAML, untyped
    fields = {f.name for f in dataclasses.fields(env)}
    unused = [k for k in cfg.env if k not in fields and UNUSED_ENV_KEYS.get(k, ()) == cfg.env[k]] if written else []
    if unused:
        cfg = copy.deepcopy(cfg)
        with open_dict(cfg):
            for key in unused:
                cfg.env.pop(key)
    return OmegaConf.to_object(OmegaConf.merge(schema, cfg))


# The keys of one flat env schema, before families had their own, at the value a run of another
# family wrote them with.
UNUSED_ENV_KEYS = {"id": None, "domain": None, "task": None, "kwargs": {}, "action_repeat": 1, "obs_keys": ["observation", "desired_goal"]}


def store_schemas() -> None:
    """The run schema as the ConfigStore entry `klperbench_run` (conf/config.yaml's first default)."""
    ConfigStore.instance().store(name="klperbench_run", node=RunConfig)
