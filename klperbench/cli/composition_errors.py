"""Hydra's composition errors and unknown keys, said in klperbench's one-line form: what is wrong, the
valid choices, and a near match (`checks.near_key`) where there is one.

    unknown buffer 'klpr': did you mean buffer=klper? valid choices: ...
    unknown key eval.episodes: did you mean train.eval_episodes? the config has seed, device, ...
    unknown key buffer.alpha: did you mean buffer=per (it has alpha)? buffer has name, capacity, ...
    unknown key hydra.launcher.max_members: did you mean hydra/launcher=ensemble (it has max_members)? ...

`hydra` below is Hydra's own instance (private_apis.HydraSession) inside preflight's
initialize_config_module, used to compose the command without the offending override.
"""

from __future__ import annotations

import difflib
import re
from typing import Any

from hydra.errors import MissingConfigException, OverrideParseException
from hydra.types import RunMode
from omegaconf import OmegaConf

from klperbench import registry
from klperbench.checks import declared_elsewhere, near_key

# Options that were built, measured and left out: a user who tries one is told why, not only that it is unknown.
NOT_OPTIONS = {
    "compile": "there is no compile option: torch.compile made every update slower on the CPUs measured, "
    "before its compile time (benchmarks/compile_update.py; the figures: benchmarks/README.md); ",
}
_CANNOT_OVERRIDE = re.compile(r"Could not override '([^']+)'")  # Hydra 1.3's words (tests/test_private_apis.py)
_MERGING = re.compile(r"^Error merging override (\S+)$")
_NEEDS_MULTIRUN = re.compile(r"^Sweep parameters '([^=']+)=(.*)' requires --multirun$")
_SEED_RANGE = re.compile(r"^range\((-?\d+),(-?\d+)\)$")
_BOILERPLATE = (
    "Set the environment variable HYDRA_FULL_ERROR",
    "full_key:",
    "object_type=",
    "reference_type=",
    "Config search path",
    "provider=",
    "To append to your config use",
)


def hydra_message(e: BaseException, hydra, overrides: list[str]) -> str:
    """One line for a Hydra composition error: what is wrong, the valid choices, a near match."""
    if isinstance(e, OverrideParseException):
        return f"could not parse the argument {e.override!r}: {str(e).splitlines()[0]} (see klperbench --hydra-help)"
    if isinstance(e, MissingConfigException) and e.missing_cfg_file and "/" in e.missing_cfg_file:
        group, _, name = e.missing_cfg_file.rpartition("/")
        return _unknown_choice(group, name, list(e.options or []))
    text = str(e)
    sweep = _NEEDS_MULTIRUN.match(text.strip())
    if sweep:
        return _sweep_without_multirun(*sweep.groups())
    m = _CANNOT_OVERRIDE.search(text)
    if m and m.group(1).lstrip("+~").startswith("hydra.launcher.") and m.group(1).count(".") == 2:
        return _unknown_launcher_key(m.group(1).lstrip("+~").rpartition(".")[2], hydra, overrides)
    if m and m.group(1).lstrip("+~").startswith("hydra."):  # Hydra's own config: say its reason, and the '+' form
        cause = str(e.__cause__ or "").splitlines()[0] if e.__cause__ else "no such key"
        bare = m.group(1).lstrip("+~")
        value = next((o.partition("=")[2] for o in overrides if o.lstrip("+~").partition("=")[0] == bare), "VALUE")
        return f"could not override {bare}: {cause}; a key Hydra's config does not have yet is added with a leading '+' (+{bare}={value})"
    said = _unknown_key(m.group(1), hydra, overrides) if m else _path_through_a_value(hydra, overrides)
    if said:
        return said
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith(_BOILERPLATE)]
    cause = e.__cause__ or e.__context__
    if cause is not None:
        lines += [ln.strip() for ln in str(cause).splitlines()[:1] if ln.strip() and ln.strip() not in lines]
    merging = _MERGING.match(lines[0]) if lines else None
    if merging:  # "Error merging override K=V" + the type error: say it as "K=V: <why>"
        return f"{merging.group(1)}: {'; '.join(lines[1:])}"
    return "; ".join(lines) or type(e).__name__


def _sweep_without_multirun(key: str, value: str) -> str:
    """`seed=0-4` (Hydra sees the `seed=range(0,5)` it became) in a command without -m."""
    r = _SEED_RANGE.match(value.replace(" ", ""))
    typed = f"{key}={r.group(1)}-{int(r.group(2)) - 1}" if key.lstrip("+~") == "seed" and r else f"{key}={value}"
    return (
        f"{typed} is a sweep, one run per value: add -m (klperbench -m {typed} ...) to run them all, "
        f"or give one value ({key}={r.group(1) if r else 'VALUE'})"
    )


def _unknown_launcher_key(key: str, hydra, overrides: list[str]) -> str:
    """launcher_key_message for hydra.launcher.K, from the config composed without it."""
    rest = [o for o in overrides if o.lstrip("+~").partition("=")[0] != f"hydra.launcher.{key}"]
    try:
        launcher = hydra.compose_config("config", rest, run_mode=RunMode.MULTIRUN, from_shell=True).hydra.launcher
    except Exception:
        return f"unknown key hydra.launcher.{key}"
    return launcher_key_message(key, hydra, overrides, [str(k) for k in launcher.keys() if k != "_target_"])


def _path_through_a_value(hydra, overrides: list[str]) -> str | None:
    """For an error Hydra words in its own terms (seed.x=1, agent.hidden.x=3): the first override whose
    key goes through a value or a list, said so. One composition, without every such override (they
    set values; the group choices, which shape the tree, stay)."""
    keys = {o: o.partition("=")[0] for o in overrides}
    keyed = [o for o, k in keys.items() if "." in k and "/" not in k and not k.lstrip("+~").startswith("hydra.")]
    tree = _tree(hydra, [o for o in overrides if o not in keyed])
    for override in keyed if tree is not None else []:
        said = _walk(override.partition("=")[0].lstrip("+~"), tree, missing_too=False)
        if said:
            return said
    return None


def _unknown_choice(group: str, name: str, options: list[str]) -> str:
    near = difflib.get_close_matches(name, options, n=1, cutoff=0.5)
    hint = f"did you mean {group}={near[0]}? " if near else ""
    return f"unknown {group} {name!r}: {hint}valid choices: {', '.join(options)}"


def _unknown_key(key: str, hydra, overrides: list[str]) -> str | None:
    """What is wrong with the dotted `key` of an override, in the config composed without it (`_walk`);
    None if the path itself is fine or that config does not compose either."""
    bare = key.lstrip("+~")
    tree = _tree(hydra, [o for o in overrides if o.partition("=")[0].lstrip("+~") != bare])
    return None if tree is None else _walk(bare, tree, missing_too=True)


def _tree(hydra, overrides: list[str]) -> dict | None:
    """The config of `overrides` as nested dicts (interpolations unresolved, hydra's node left out)."""
    try:
        cfg = hydra.compose_config("config", overrides, run_mode=RunMode.MULTIRUN, from_shell=True)
    except Exception:
        return None
    tree = OmegaConf.to_container(cfg, resolve=False)
    tree.pop("hydra", None)
    return tree


def _walk(key: str, tree: dict, missing_too: bool) -> str | None:
    """A part of the dotted `key` that `tree` lacks ('unknown key K: ...', only if `missing_too`), or
    one that is a value or a list, not a node with keys; None if the path is fine."""
    node: Any = tree
    parts = key.split(".")
    for depth, part in enumerate(parts):
        parent = ".".join(parts[:depth])
        if not isinstance(node, dict):
            what = "a list" if isinstance(node, list) else "a value"
            return f"{key}: {parent} is {what} ({node!r}), not a config node with keys"
        if part not in node:
            return _missing_key(key, parent, node, tree) if missing_too else None
        node = node[part]
    return None


def _missing_key(key: str, parent: str, node: dict, tree: dict) -> str:
    """'unknown key K: did you mean ...? <parent> has ...' (K: the whole key; `parent`: its deepest part
    that exists, `node` that part's keys)."""
    keys = [str(k) for k in node if k != "defaults"]
    groups = [g for g in ("agent", "buffer", "env", "experiment", "budget", "klper_reference") if not parent]
    missing = key[len(parent) + 1 :].partition(".")[0] if parent else key.partition(".")[0]
    first = f"{parent}.{missing}" if parent else missing
    hint = NOT_OPTIONS.get(first) or near_key(first, keys + groups, tree) or (near_key(key, [], tree) if first != key else "")
    return (
        f"unknown key {key}: {hint or declared_elsewhere(first, registry.option_configs())}{parent or 'the config'} has {', '.join(keys)}"
    )


def launcher_key_message(key: str, hydra, overrides: list[str], declared: list[str]) -> str:
    """'unknown key hydra.launcher.K: did you mean ...? the <name> launcher has ...': another launcher
    that has K, else a close option of this one, else another launcher's close option."""
    chosen = [o.partition("=")[2] for o in overrides if o.lstrip("+~").partition("=")[0] == "hydra/launcher"]
    name = chosen[-1] if chosen else "basic"
    rest = [o for o in overrides if not o.lstrip("+~").startswith(("hydra/launcher=", f"hydra.launcher.{key}="))]
    others = {other: _launcher_options(hydra, rest, other) for other in ("ensemble", "joblib") if other != name}
    near = difflib.get_close_matches(key, declared, n=1, cutoff=0.6)
    elsewhere = [(o, m[0]) for o, opts in others.items() if (m := difflib.get_close_matches(key, opts, n=1, cutoff=0.6))]
    exact = [(o, key) for o, opts in others.items() if key in opts]
    if exact or not near:
        hint = "".join(f"did you mean hydra/launcher={o} (it has {k})? " for o, k in (exact or elsewhere)[:1])
    else:
        hint = f"did you mean hydra.launcher.{near[0]}? "
    return f"unknown key hydra.launcher.{key}: {hint}the {name} launcher has {', '.join(declared) or 'no options'}"


def _launcher_options(hydra, overrides: list[str], launcher: str) -> list[str]:
    """The option names of hydra/launcher=`launcher` for this command ([] where it does not compose)."""
    try:
        cfg = hydra.compose_config("config", [*overrides, f"hydra/launcher={launcher}"], run_mode=RunMode.MULTIRUN, from_shell=True)
    except Exception:  # that launcher is not installed, or the command does not compose with it
        return []
    return [str(k) for k in cfg.hydra.launcher.keys() if k != "_target_"]
