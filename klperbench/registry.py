"""Entry-point registry of replay strategies, agents, relabellers and task families.

Built-ins and third-party packages register the same way, through the entry-point groups
`klperbench.strategies`, `klperbench.agents`, `klperbench.relabellers` and `klperbench.families`
(see this project's pyproject.toml). An entry point names a class with a dataclass `Config`
attribute; `register_configs()` stores each of the first three as the Hydra config option
`buffer=<name>` / `agent=<name>` / `relabel=<name>`, and a family's presets as `env=<name>` options
(a family is chosen by `env.family`), so a pip-installed plugin is selectable, its parameters
settable from the command line, and listed by `klperbench --help`.

A plugin that fails to import or does not implement the interface is recorded, not fatal: every other
entry keeps working, and selecting the broken one fails with a message naming it and its distribution.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore

import klperbench
from klperbench import capabilities
from klperbench.agents.base import REQUIRED_METHODS as AGENT_METHODS
from klperbench.agents.base import AgentConfig
from klperbench.config import AGENT_DISCOVERY, AGENT_KLPER_DEFAULTS, store_schemas
from klperbench.envs.family import REQUIRED_METHODS as FAMILY_METHODS
from klperbench.envs.family import EnvConfig, TaskFamily
from klperbench.errors import PluginError
from klperbench.replay.base import REQUIRED_METHODS as STRATEGY_METHODS
from klperbench.replay.base import Strategy, StrategyConfig
from klperbench.replay.relabel import REQUIRED_METHODS as RELABELLER_METHODS
from klperbench.replay.relabel import RelabelConfig, Relabeller

GROUPS = {
    "strategies": ("klperbench.strategies", "buffer"),
    "agents": ("klperbench.agents", "agent"),
    "relabellers": ("klperbench.relabellers", "relabel"),
    "families": ("klperbench.families", "env.family"),
}
KIND_WORDS = {
    "strategies": ("strategy", "Replay strategies"),
    "agents": ("agent", "Agents"),
    "relabellers": ("relabeller", "Relabellers"),
    "families": ("task family", "Task families"),
}
BASE_CONFIGS = {"strategies": StrategyConfig, "agents": AgentConfig, "relabellers": RelabelConfig, "families": EnvConfig}
OPTION_GROUPS = ("strategies", "agents", "relabellers")  # the kinds a Hydra group selects (buffer=, agent=, relabel=)


@dataclass
class Entry:
    kind: str  # "strategies", "agents" or "relabellers"
    name: str
    value: str  # the entry point's "module:attr"
    distribution: str  # "name version" of the package that declared it
    cls: type | None = None
    error: str | None = None  # why it cannot be used, if broken

    @property
    def summary(self) -> str:
        if self.error:
            return f"BROKEN: {self.error}"
        doc = inspect.cleandoc(vars(self.cls).get("__doc__") or "")
        return " ".join(doc.split("\n\n")[0].split())  # the first paragraph, whole: a line cut mid-sentence says less


_entries: dict[str, dict[str, Entry]] | None = None
_stored: dict[str, dict[str, Entry]] | None = None  # the entries register_configs last stored


def _distribution(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "unknown distribution"
    return f"{dist.metadata['Name']} {dist.version}"


def _check_interface(kind: str, cls: Any) -> str | None:
    """None if `cls` implements the interface of `kind`, else what is missing."""
    if not inspect.isclass(cls):
        return f"it names {type(cls).__name__} {cls!r}, not a class"
    config = getattr(cls, "Config", None)
    if config is None or not dataclasses.is_dataclass(config):
        return f"{cls.__qualname__} has no dataclass attribute `Config` for its parameters"
    if "name" not in {f.name for f in dataclasses.fields(config)}:
        return f"{cls.__qualname__}.Config has no field `name`"
    required = {"strategies": STRATEGY_METHODS, "agents": AGENT_METHODS, "relabellers": RELABELLER_METHODS, "families": FAMILY_METHODS}[
        kind
    ]
    missing = [m for m in required if not callable(getattr(cls, m, None))]
    if missing:
        return f"{cls.__qualname__} lacks the method(s) {', '.join(missing)}"
    if kind == "strategies":
        if "sample" not in {k for c in cls.__mro__ if c is not Strategy for k in vars(c)}:
            return f"{cls.__qualname__} does not implement `sample`"
        return _check_declarations(capabilities.of_strategy, cls)
    elif kind == "agents":
        return _check_declarations(capabilities.of_agent, cls)
    elif kind == "families":
        return _check_family(cls)
    elif not issubclass(cls, Relabeller):
        return f"{cls.__qualname__} does not subclass klperbench.replay.relabel.Relabeller"
    return None


def _check_family(cls: type) -> str | None:
    """None if a task family declares what envs/family.py asks of one, else what it lacks."""
    if not issubclass(cls, TaskFamily):
        return f"{cls.__qualname__} does not subclass klperbench.envs.family.TaskFamily"
    own = {k for c in cls.__mro__ if c is not TaskFamily for k in vars(c)}
    if any(m not in own for m in FAMILY_METHODS):  # TaskFamily's own raise NotImplementedError
        return f"{cls.__qualname__} does not implement {', '.join(m for m in FAMILY_METHODS if m not in own)}"
    if not issubclass(cls.Config, EnvConfig):
        common = ", ".join(f.name for f in dataclasses.fields(EnvConfig))
        return f"{cls.__qualname__}.Config does not subclass klperbench.envs.family.EnvConfig (the keys every family has: {common})"
    if not isinstance(cls.identity, tuple) or not set(cls.identity) <= {f.name for f in dataclasses.fields(cls.Config)}:
        return f"{cls.__qualname__}.identity must be a tuple of its Config's fields, got {cls.identity!r}"
    try:
        presets = cls.presets()
    except Exception as e:
        return f"{cls.__qualname__}.presets() raised {type(e).__name__}: {e}"
    fields = {f.name for f in dataclasses.fields(cls.Config)}
    for name, preset in presets.items():
        unknown = sorted(set(preset) - fields)
        if unknown:
            return f"{cls.__qualname__}.presets() gives env={name} the key(s) {', '.join(unknown)}, which its Config does not have"
    return None


def _check_declarations(record, cls: type) -> str | None:
    """None if a class's optional capabilities and diagnostics are declared consistently (capabilities.py:
    `of_agent`, `of_strategy`), else what is wrong."""
    try:
        record(cls)
    except capabilities.DeclarationError as e:
        return str(e)
    return None


def discover(refresh: bool = False) -> dict[str, dict[str, Entry]]:
    """All entries of both groups, keyed by kind then name; loads each entry point once."""
    global _entries
    if _entries is not None and not refresh:
        return _entries
    if refresh:
        klperbench._library_versions.cache_clear()  # the plugins' versions, as status.json records them
    found: dict[str, dict[str, Entry]] = {}
    for kind, (group, _) in GROUPS.items():
        found[kind] = {}
        for ep in sorted(entry_points(group=group), key=lambda e: e.name):
            entry = Entry(kind, ep.name, ep.value, _distribution(ep))
            if ep.name in found[kind]:
                other = found[kind][ep.name]
                entry.error = f"the name {ep.name!r} is also declared by {other.distribution}"
                other.error = entry.error
            else:
                try:
                    entry.cls = ep.load()
                except Exception as e:  # a plugin's import error must not break the others
                    entry.error = f"importing {ep.value} failed: {type(e).__name__}: {e}"
                else:
                    entry.error = _check_interface(kind, entry.cls)
            found[kind][ep.name] = entry
    AGENT_KLPER_DEFAULTS.clear()
    AGENT_KLPER_DEFAULTS.update({n: getattr(e.cls, "klper_defaults", None) for n, e in found["agents"].items() if not e.error})
    _entries = found
    return found


def get(kind: str, name: str) -> type:
    """The class registered as `name`; a clear PluginError if it is unknown or broken."""
    entries = discover()[kind]
    group, option = GROUPS[kind]
    if name not in entries:
        valid = ", ".join(n for n, e in entries.items() if not e.error)
        raise PluginError(f"unknown {option} {name!r}; valid choices: {valid} (entry-point group {group})")
    entry = entries[name]
    if entry.error:
        raise PluginError(f"{option} {name!r} from {entry.distribution} ({entry.value}) is broken: {entry.error}")
    return entry.cls


def find_own_launcher() -> None:
    """Hydra loads launchers from the namespace package hydra_plugins by listing its directories. A
    wheel puts hydra_plugins/klperbench_ensemble_launcher into site-packages; an editable install
    (pip install -e .) maps it through an import hook that this listing does not see, so the
    checkout's directory is added to the namespace's path. Every composition needs it: the ensemble
    launcher is the project's default for multiruns (conf/config.yaml)."""
    import hydra_plugins

    own = Path(__file__).resolve().parent.parent / "hydra_plugins"
    if (own / "klperbench_ensemble_launcher").is_dir() and str(own) not in list(hydra_plugins.__path__):
        hydra_plugins.__path__.append(str(own))


def register_configs() -> None:
    """Store every entry's Config as a Hydra config option; call before `hydra.compose` or the main.

    A broken entry is stored with the fields common to its kind, so that selecting it (with the usual
    overrides) reaches `get`, whose message names the plugin and why it is broken, instead of
    Hydra's 'config not found'. Calls after the first store nothing again (the command line's
    preflight and main both call it) until `discover(refresh=True)` finds the entries anew.
    """
    global _stored
    find_own_launcher()
    entries = discover()
    if _stored is entries:
        return
    store_schemas()
    cs = ConfigStore.instance()
    for kind in OPTION_GROUPS:
        option, base = GROUPS[kind][1], BASE_CONFIGS[kind]
        for name, entry in entries[kind].items():
            if entry.error:
                cs.store(group=option, name=name, node=base(name=name))
            else:
                cs.store(group=option, name=name, node=entry.cls.Config(name=name))
    for name, entry in entries["families"].items():  # a family's keys, which its presets start from, and its own presets
        if entry.error:
            continue
        cs.store(group="env_family", name=name, node=entry.cls.Config(family=name))
        for preset, keys in entry.cls.presets().items():
            cs.store(group="env", name=preset, node=entry.cls.Config(**{"name": preset, "family": name, **keys}))
    _stored = entries


def option_configs() -> dict[str, dict[str, type]]:
    """The Config dataclass of every usable entry, by option group: {"buffer": {"per": ...}, "agent": {...},
    "env": {"dmc": ...}} (a task family's under "env", the keys it declares)."""
    usable = lambda found: {n: e.cls.Config for n, e in found.items() if e.cls is not None and not e.error}  # noqa: E731
    out = {GROUPS[kind][1]: usable(discover()[kind]) for kind in OPTION_GROUPS}
    return {**out, "env": usable(discover()["families"])}


AGENT_DISCOVERY[:] = [discover]


def broken_entries() -> list[Entry]:
    return [e for kind in discover().values() for e in kind.values() if e.error]
