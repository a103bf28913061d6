"""Checks of a composed run config that its types cannot express, shared by the command line's
preflight (every job of a command, before anything is written) and the run itself.

- `unknown_keys`: keys that the schema of their node does not declare (a `+buffer.sigmaa=0.1`
  that Hydra's own hint suggests would otherwise be stored and silently ignored).
- `check_numbers`: impossible budgets, sizes and schedules.
- `check_precision`: precision names, and bf16 refused where the CPU has no bf16 instructions
  (hardware.py says what the machine has).
- `near_key`, `declared_elsewhere`: the near matches of a mistyped key.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from klperbench import hardware
from klperbench.config import RunConfig
from klperbench.errors import ConfigError

PRECISIONS = ("fp32", "bf16", "fp64")  # fp64: verification (ensemble == solo runs)
SCORING_PRECISIONS = ("fp32", "bf16")  # scoring_precision, where set


def check_precision(precision: str, device: torch.device, scoring: str | None = None) -> None:
    """precision=fp32|bf16|fp64 and scoring_precision=null|fp32|bf16 (`check_precision_names`); bf16
    refused on a CPU without bf16 instructions (it would emulate bf16 and run several times slower
    than fp32, not faster)."""
    check_precision_names(precision, scoring)
    for key, value in (("precision", precision), ("scoring_precision", scoring)):
        if value == "bf16" and device.type == "cpu" and not hardware.cpu_has_bf16():
            raise ConfigError(
                f"{key}=bf16 needs a CPU with bf16 instructions (avx512_bf16 or AMX), which this "
                f"one ({hardware.cpu_name()}) lacks: bf16 would be emulated and slower than fp32; use {key}=fp32"
                + (" (the default)" if key == "precision" else " or leave it unset")
            )


def check_precision_names(precision: str, scoring: str | None = None) -> None:
    """The precision names alone, and no scoring precision under fp64, the verification mode in which
    every pass is float64."""
    if precision not in PRECISIONS:
        raise ConfigError(f"precision={precision!r}; choose one of {', '.join(PRECISIONS)}")
    if scoring is not None and scoring not in SCORING_PRECISIONS:
        raise ConfigError(
            f"scoring_precision={scoring!r}; choose one of {', '.join(SCORING_PRECISIONS)} (or leave it unset: the run's precision)"
        )
    if scoring is not None and precision == "fp64":
        raise ConfigError(
            f"scoring_precision={scoring} with precision=fp64: fp64 is the verification mode, every "
            "pass in float64; leave scoring_precision unset"
        )


def check_numbers(cfg: Any) -> None:
    """The numbers of a run that must hold before it starts; ConfigError naming the first that fails."""
    t, a, b = cfg.train, cfg.agent, cfg.buffer
    checks = [
        (t.total_steps >= 1, f"train.total_steps must be >= 1, got {t.total_steps}"),
        (t.start_steps >= 0, f"train.start_steps must be >= 0, got {t.start_steps}"),
        (
            t.total_steps > t.start_steps,
            f"train.total_steps={t.total_steps} is not above train.start_steps={t.start_steps}: the run would end "
            "before its first update (the first start_steps steps take random actions and do not learn); "
            f"raise train.total_steps or lower train.start_steps (e.g. train.start_steps={min(1000, t.total_steps // 10)})",
        ),
        (t.eval_every > 0, f"train.eval_every must be > 0, got {t.eval_every}"),
        (t.eval_episodes >= 1, f"train.eval_episodes must be >= 1, got {t.eval_episodes}"),
        (t.checkpoint_every >= 0, f"train.checkpoint_every must be >= 0 (0: no step schedule), got {t.checkpoint_every}"),
        (
            t.checkpoint_every_minutes >= 0,
            f"train.checkpoint_every_minutes must be >= 0 (0: no time limit), got {t.checkpoint_every_minutes}",
        ),
        (t.checkpoint_keep >= 1, f"train.checkpoint_keep must be >= 1, got {t.checkpoint_keep}"),
        (a.batch_size >= 2, f"agent.batch_size must be >= 2 (a covariance needs two samples), got {a.batch_size}"),
        (b.capacity >= 1, f"buffer.capacity must be >= 1, got {b.capacity}"),
        (
            isinstance(b.get("n_step", 1), int) and b.get("n_step", 1) >= 1,
            f"buffer.n_step must be an integer >= 1 (the rewards each target sums; 1: one-step targets), got {b.get('n_step', 1)}",
        ),
        (a.batch_size <= b.capacity, f"agent.batch_size={a.batch_size} exceeds buffer.capacity={b.capacity}"),
        (cfg.log.flush_every >= 1, f"log.flush_every must be >= 1, got {cfg.log.flush_every}"),
        (cfg.log.histogram_every >= 1, f"log.histogram_every must be >= 1, got {cfg.log.histogram_every}"),
        (cfg.log.kl_sigma > 0, f"log.kl_sigma must be > 0, got {cfg.log.kl_sigma}"),
        (cfg.log.progress in ("auto", "bar", "lines", "none"), f"log.progress={cfg.log.progress!r}; choose one of auto, bar, lines, none"),
        (cfg.seed >= 0, f"seed must be >= 0, got {cfg.seed}"),
        *env_checks(cfg.env),
        (cfg.threads is None or cfg.threads >= 1, f"threads must be >= 1 (or null: torch's default), got {cfg.threads}"),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)


def env_checks(env: Any) -> list[tuple[bool, str]]:
    """The task settings' ranges, each with its message: a time limit below 1 would never end an episode
    of a task that only truncates (Pendulum's evaluation would run forever), an empty name files runs
    under 'td3/klper//seed0'."""
    name, limit = env.get("name"), env.get("max_episode_steps")
    return [
        (
            isinstance(name, str) and name.strip() != "",
            f"env.name={name!r}: a run's task needs a name (its directory and report line use it): env.name=NAME",
        ),
        (limit is None or limit >= 1, f"env.max_episode_steps must be >= 1 (or null: the task's own time limit), got {limit}"),
    ]


def _schema_fields(schema: type) -> dict[str, Any]:
    """Field name -> the dataclass type of that field if it is a nested schema, else None."""
    try:
        hints = typing.get_type_hints(schema)
    except Exception:  # a plugin's annotation that does not resolve: check its top-level keys only
        hints = {}
    out = {}
    for f in dataclasses.fields(schema):
        t = hints.get(f.name)
        out[f.name] = t if isinstance(t, type) and dataclasses.is_dataclass(t) else None
    return out


def key_paths(tree: Any, prefix: str = "") -> list[str]:
    """Every dotted key of a config given as nested dicts (`OmegaConf.to_container`): nodes and leaves."""
    if not isinstance(tree, dict):
        return []
    paths = []
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        paths += [path, *key_paths(value, path)]
    return paths


def near_key(key: str, siblings: list[str], tree: dict | None = None) -> str:
    """'did you mean X? ' for a dotted `key` that does not exist, or ''. X is, in this order: a close
    match of its last part among `siblings` (the keys beside it), the siblings with that last part as a
    word (lr -> actor_lr or critic_lr), a key elsewhere in `tree` with the same last part
    (train.batch_size -> agent.batch_size), or a close match of the whole dotted path (eval.episodes ->
    train.eval_episodes)."""
    parent, _, leaf = key.rpartition(".")
    prefix = f"{parent}." if parent else ""
    near = difflib.get_close_matches(leaf, siblings, n=1, cutoff=0.6)
    near = near or [k for k in siblings if leaf in k.split("_")][:3]
    near = [prefix + k for k in near]
    if not near:
        elsewhere = [p for p in key_paths(tree or {}) if p.rpartition(".")[0] != parent and not _on_one_path(p, key)]
        same_leaf = [p for p in elsewhere if p.rpartition(".")[2] == leaf]
        near = same_leaf[:3] or difflib.get_close_matches(key, elsewhere, n=1, cutoff=0.7)
    return f"did you mean {' or '.join(near)}? " if near else ""


def _on_one_path(a: str, b: str) -> bool:
    """Whether dotted keys a and b are the same key or one lies under the other."""
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def declared_elsewhere(key: str, others: dict[str, dict[str, type]] | None) -> str:
    """'did you mean buffer=per (it has alpha)? ' for a buffer.K, agent.K or env.K that other options'
    (or task families') Config dataclasses declare (`others`: group -> name -> Config), else ''."""
    group, _, name = key.partition(".")
    if not name or "." in name:
        return ""
    choose = "env.family" if group == "env" else group  # a family is chosen by env.family, an option by its group
    having = [
        f"{choose}={n}" for n, config in (others or {}).get(group, {}).items() if name in {f.name for f in dataclasses.fields(config)}
    ]
    if not having:
        return ""
    return f"did you mean {' or '.join(having[:3])} ({'it has' if len(having) == 1 else 'they have'} {name})? "


def unknown_keys(
    node: Any, schema: type, path: str, tree: dict | None = None, others: dict[str, dict[str, type]] | None = None
) -> list[str]:
    """Messages for keys of `node` (a DictConfig) that dataclass `schema` does not declare, each with
    a near match (`near_key`; `tree`: the whole config, to look for the key elsewhere; `others`: the
    other strategies' and agents' Configs, `declared_elsewhere`).

    Nested dataclass fields are checked recursively; free-form dict fields (env.kwargs) are not.
    """
    fields = _schema_fields(schema)
    shown = [f for f in fields if f != "defaults"]  # Hydra's defaults list: not a setting
    problems = []
    for key in node.keys():
        key = str(key)
        where = f"{path}.{key}" if path else key
        if key not in fields:
            named = _first_leaf(node[key], where)  # +eval.episodes=2 is named so, not as 'eval'
            hint = near_key(where, shown, tree) or (near_key(named, [], tree) if named != where else "")
            hint = hint or declared_elsewhere(where, others)
            problems.append(f"unknown key {named}: {hint}{path or 'the config'} has {', '.join(shown)}")
        elif fields[key] is not None and isinstance(node[key], DictConfig):
            problems.extend(unknown_keys(node[key], fields[key], where, tree, others))
    return problems


def _first_leaf(value: Any, path: str) -> str:
    """The dotted path of the first leaf under `value` (a DictConfig or a leaf) at `path`."""
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=False)  # unresolved: an interpolation is a leaf
    while isinstance(value, dict) and value:
        key = str(next(iter(value)))
        value, path = value[key], f"{path}.{key}"
    return path


def check_schema(
    cfg: Any,
    agent_config: type | None,
    strategy_config: type | None,
    others: dict[str, dict[str, type]] | None = None,
    env_config: type | None = None,
) -> None:
    """ConfigError for the first key that no schema declares (top level, train, log, env, agent, buffer).

    agent_config/strategy_config/env_config: the selected plugin's (or task family's) Config dataclass,
    or None when it is broken (its own error is reported when the run starts). others: every option's
    Config by group (`registry.option_configs`), for a key that another strategy or agent has.
    """
    tree = OmegaConf.to_container(cfg, resolve=False)
    problems = unknown_keys(cfg, RunConfig, "", tree)  # agent, buffer and env are free (Any) here
    if env_config is not None:
        problems += unknown_keys(cfg.env, env_config, "env", tree, others)
    if agent_config is not None:
        problems += unknown_keys(cfg.agent, agent_config, "agent", tree, others)
    if strategy_config is not None:
        problems += unknown_keys(cfg.buffer, strategy_config, "buffer", tree, others)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ConfigError(problems[0] + more)
