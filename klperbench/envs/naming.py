"""Task names: near matches of a mistyped one, and the name a run is filed and reported under.

A run's task is `env.name`: its directory (`..._hopper_seed0`), its log lines and the report's task
all use it. A named preset (`env=hopper`) fixes the name and the task it stands for together; the
generic presets (`env=gymnasium`, `env=robotics`, `env=dmc`) name the task by its id or
domain-task. `renamed_task` catches a command that changes which task a named preset trains
without changing its name, which would file a Walker2d run under hopper and average it with
hopper's runs.
"""

from __future__ import annotations

import difflib

IDENTITY = ("id", "domain", "task")  # the keys that say which task a preset trains, where its family says none


def near_matches(name: str, choices: list[str], n: int = 8) -> list[str]:
    return difflib.get_close_matches(name, choices, n=n, cutoff=0.5) or sorted(choices)[:n]


def names_itself(preset: dict) -> bool:
    """A generic preset, whose name is made from its id or domain and task (`${.id}`)."""
    return "${" in str(preset.get("name"))


def changed_task(env: dict, preset: dict, identity: tuple[str, ...] = IDENTITY) -> list[str]:
    """The keys of `identity` (the task family's: TaskFamily.identity) in which the run's env config
    `env` differs from the named preset it chose."""
    return [k for k in identity if k in preset and env.get(k) != preset[k]]


def renamed_task(env: dict, choice: str, presets: dict[str, dict], identity: tuple[str, ...] = IDENTITY) -> str | None:
    """The error for `env` (the run's resolved env config) when it trains another task than its named
    preset `env=<choice>` under that preset's name, else None. `presets`: every env preset as written
    in conf/env (unresolved); `identity`: the keys that say which task (the family's)."""
    preset = presets.get(choice)
    if preset is None or names_itself(preset) or env.get("name") != preset.get("name"):
        return None
    changed = changed_task(env, preset, identity)
    if not changed:
        return None
    asked = " ".join(f"env.{k}={env.get(k)}" for k in changed)
    was = ", ".join(f"{k} {preset[k]}" for k in changed)
    same = [
        n
        for n, p in sorted(presets.items())
        if not names_itself(p) and p.get("family") == env.get("family") and all(p.get(k) == env.get(k) for k in identity)
    ]
    generic = [n for n, p in sorted(presets.items()) if names_itself(p) and p.get("family") == env.get("family")]
    ways = [f"env={n}" for n in same]
    if generic:
        keys = [k for k in identity if k in presets[generic[0]] and env.get(k) is not None]
        task = " ".join(f"env.{k}={env.get(k)}" for k in keys)
        ways.append(f"env={generic[0]} {task} (named by the task itself)")
    ways.append("or name the task: env.name=NAME")
    return (
        f"{asked} changes the task of env={choice} ({was}), but its runs would still be named '{preset['name']}' "
        f"and averaged with {choice}'s in reports; use {', '.join(ways)}"
    )
