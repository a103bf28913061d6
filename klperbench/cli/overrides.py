"""The command line's own syntax, rewritten into Hydra overrides before Hydra parses argv.

- `seed=A-B` -> `seed=range(A,B+1)` (A..B inclusive; Hydra alone would read "0-4" as a string).
- `train.total_steps=1e6` -> `train.total_steps=1000000` (exact integers in scientific notation).
- `resume=DIR` -> the overrides that made DIR, pointed at DIR.
- flags anywhere (`klperbench env=walker2d -m seed=0-4`) -> flags first, as Hydra's parser needs them.
"""

from __future__ import annotations

import re
from pathlib import Path

from omegaconf import ListConfig, OmegaConf

from klperbench.errors import KlperbenchError

_SEED_KEY = re.compile(r"^(\+{0,2})(seed)=(.*)$")
_RANGE = re.compile(r"^(-?\d+)-(-?\d+)$")
_INT = re.compile(r"^-?\d+$")
_HYDRA_RANGE = re.compile(r"^range\(\s*-?\d+\s*(,\s*-?\d+\s*){0,2}\)$")


def rewrite_seed_ranges(argv: list[str]) -> list[str]:
    """Rewrite `seed=A-B` to `seed=range(A,B+1)`; reject seeds that are not integers.

    Accepted: seed=3, seed=0-4, seed=0,1,2, seed=0-2,7 (expanded to a list), seed=range(0,5).
    Raises KlperbenchError for seed=4-0, seed=a-b, seed=1.5 and the like.
    """
    out = []
    for arg in argv:
        m = _SEED_KEY.match(arg)
        if not m:
            out.append(arg)
            continue
        prefix, key, value = m.groups()
        value = value.strip()
        if _HYDRA_RANGE.match(value):
            out.append(arg)
            continue
        items = [v.strip() for v in value.split(",")]
        seeds: list[str] = []
        ranges = 0
        for item in items:
            r = _RANGE.match(item)
            if r:
                a, b = int(r.group(1)), int(r.group(2))
                if a > b:
                    raise KlperbenchError(f"seed={value}: the range {item} is empty ({a} > {b}); write seed=A-B with A <= B")
                seeds += [str(s) for s in range(a, b + 1)]
                ranges += 1
            elif _INT.match(item):
                seeds.append(item)
            else:
                raise KlperbenchError(
                    f"seed={value}: {item!r} is not an integer; seeds are integers: seed=3, seed=0-4 "
                    "(0 to 4 inclusive), seed=0,1,2 or seed=range(0,5)"
                )
        if len(items) == 1 and ranges == 1:
            a, b = (int(x) for x in _RANGE.match(items[0]).groups())
            out.append(f"{prefix}{key}=range({a},{b + 1})")
        else:
            out.append(f"{prefix}{key}={','.join(seeds)}")
    return out


# Hydra's flags that take the next argument as their value (--info only when it names what to show).
FLAG_VALUE = {
    "--cfg",
    "-c",
    "--package",
    "-p",
    "--config-path",
    "-cp",
    "--config-name",
    "-cn",
    "--config-dir",
    "-cd",
    "--experimental-rerun",
}
_INFO_FLAG, _INFO_CHOICES = {"--info", "-i"}, {"all", "config", "defaults", "defaults-tree", "plugins", "searchpath"}
# Hydra's flags that take no value; with the two sets above, every flag Hydra's parser knows.
_FLAG_ALONE = {"-m", "--multirun", "-h", "--help", "--hydra-help", "--version", "-r", "--run", "--resolve", "-sc", "--shell-completion"}
# Flags after which Hydra prints or does something other than composing klperbench's jobs (a config
# path or name of the user's own, a rerun): the preflight checks no job (cli/preflight.py).
NOT_A_RUN = (
    (FLAG_VALUE - {"--cfg", "-c", "--package", "-p"}) | _INFO_FLAG | (_FLAG_ALONE - {"-m", "--multirun", "-r", "--run", "--resolve"})
)


def check_flags(argv: list[str], keys: list[str]) -> None:
    """Every argument that starts with '-' is one of Hydra's flags; anything else gets one message
    before Hydra's argparse usage (which names no override): `--resume DIR` and `--seed=3` are the
    overrides resume=DIR and seed=3 written as options. `keys`: the top-level config keys."""
    known = FLAG_VALUE | _INFO_FLAG | _FLAG_ALONE
    for i, arg in enumerate(argv):
        flag, eq, value = arg.partition("=")
        if not arg.startswith("-") or flag in known or (i and argv[i - 1] in FLAG_VALUE):
            continue
        key = flag.lstrip("-").replace("-", "_")
        if key in keys:
            value = value or (argv[i + 1] if i + 1 < len(argv) and "=" not in argv[i + 1] and not argv[i + 1].startswith("-") else "")
            example = f"{key}={value}" if value else f"{key}=VALUE"
            if key == "resume":
                example = f"resume={value or 'DIR'} (DIR: a run directory, or a sweep directory to resume all its jobs)"
            raise KlperbenchError(f"{flag} is not an option: {key} is a config key, given as {example}")
        raise KlperbenchError(
            f"unknown option {flag}: klperbench takes KEY=VALUE overrides (klperbench --help lists them) and Hydra's flags "
            f"{', '.join(sorted(f for f in known if f.startswith('--')))}"
        )


def flags_first(argv: list[str]) -> list[str]:
    """The flags (with their values) first, then every override in its order: Hydra's parser takes its
    overrides as one run of arguments, so `klperbench env=walker2d -m seed=0-4` stopped at
    'unrecognized arguments: seed=0-4'."""
    flags, overrides, i = [], [], 0
    while i < len(argv):
        arg = argv[i]
        takes = arg in FLAG_VALUE or (arg in _INFO_FLAG and i + 1 < len(argv) and argv[i + 1] in _INFO_CHOICES)
        if arg.startswith("-"):
            flags += argv[i : i + 2] if takes else [arg]
            i += 2 if takes else 1
        else:
            overrides.append(arg)
            i += 1
    return flags + overrides


_EXACT_FLOAT_INT = re.compile(r"^[+-]?\d+(\.\d*)?[eE]\+?\d+$")


def rewrite_exact_integers(argv: list[str]) -> list[str]:
    """`train.total_steps=1e6` -> `train.total_steps=1000000`: scientific notation that is an exact
    integer is written as one, so integer keys accept budgets written the way RL papers write them
    (float keys take the integer as the same number). `2.5e5` becomes 250000; `1.5e0` stays (an
    integer key then refuses it by name)."""
    out = []
    for arg in argv:
        key, eq, value = arg.partition("=")
        if not eq or arg.startswith("-") or key.lstrip("+~").startswith("hydra") or any(c in value for c in "()[]{}'\"$"):
            out.append(arg)
            continue
        items = value.split(",")
        for i, item in enumerate(items):
            s = item.strip()
            if _EXACT_FLOAT_INT.match(s):
                f = float(s)
                if f.is_integer() and abs(f) < 2**53:
                    items[i] = str(int(f))
        out.append(f"{key}={','.join(items)}")
    return out


_RESUME = re.compile(r"^\+{0,2}resume=(.*)$")


def hydra_quoted(path: Path) -> str:
    """A path as one value of Hydra's override grammar: quoted where it holds what the grammar reads
    (klperbench's own run directories hold `=` and `,`: ..._seed0_agent.batch_size=32,buffer.capacity=5000)."""
    text = str(path)
    if not any(c in text for c in "=,[]{}()'\" \\:$*?<>|~#!"):
        return text
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def expand_resume(argv: list[str]) -> list[str]:
    """`resume=DIR`: the command that made DIR, pointed at DIR, plus any other arguments given.

    DIR is a run directory (it has .hydra/overrides.yaml: the run's own overrides are replayed with
    hydra.run.dir=DIR) or a sweep directory (it has multirun.yaml: the sweep's overrides, launcher
    included, are replayed with -m and hydra.sweep.dir=DIR). The run then continues from its newest
    checkpoint; finished jobs are reported and skipped. An argument given beside resume= that changes
    the config is refused by the checkpoint check, naming the difference.
    """
    found = [(i, m.group(1)) for i, a in enumerate(argv) if (m := _RESUME.match(a))]
    if not found:
        return argv
    if len(found) > 1 or ("," in found[0][1] and not Path(found[0][1]).expanduser().is_dir()):  # klperbench's run dirs hold commas
        raise KlperbenchError("resume= takes one directory (a run or a whole sweep), e.g. resume=outputs/multirun/2026-01-01_12-00-00")
    i, value = found[0]
    rest = argv[:i] + argv[i + 1 :]
    where = Path(value).expanduser()
    if not where.is_dir():
        raise KlperbenchError(
            f"resume={value}: no such directory; name a run directory (with .hydra/) or a sweep directory (with multirun.yaml)"
        )
    if (where / ".hydra" / "overrides.yaml").exists():
        saved = _saved_overrides(where / ".hydra" / "overrides.yaml", lambda cfg: cfg)
        rest = [a for a in rest if a not in ("-m", "--multirun")]
        return [*saved, *rest, f"hydra.run.dir={hydra_quoted(where)}"]
    if (where / "multirun.yaml").exists():
        task = _saved_overrides(where / "multirun.yaml", lambda cfg: cfg.hydra.overrides.task)
        hydra = _saved_overrides(where / "multirun.yaml", lambda cfg: cfg.hydra.overrides.hydra)
        launcher = [o for o in hydra if not o.startswith(("hydra.sweep.dir=", "hydra.mode="))]
        rest = [a for a in rest if a not in ("-m", "--multirun")]
        return ["-m", *task, *launcher, *rest, f"hydra.sweep.dir={hydra_quoted(where)}"]
    raise KlperbenchError(
        f"resume={value}: {where} is neither a run directory (no .hydra/overrides.yaml) nor a sweep directory (no multirun.yaml); "
        + resumable_below(where)
    )


def resumable_below(where: Path, shown: int = 5, depth: int = 3) -> str:
    """The run and sweep directories below `where` (newest first, at most `shown`), said as the
    directories that resume= takes; a run inside a sweep is left to its sweep."""
    found, frontier = [], [where]
    for _ in range(depth):
        below = []
        for d in frontier:
            for child in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
                if (child / "multirun.yaml").exists() or (child / ".hydra" / "overrides.yaml").exists():
                    found.append(child)
                else:
                    below.append(child)
        frontier = below
    if not found:
        return f"no run or sweep directory is below it either (looked {depth} levels down)"
    found.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    more = f" and {len(found) - shown} more" if len(found) > shown else ""
    return "these below it would work, newest first: " + ", ".join(f"resume={p}" for p in found[:shown]) + more


def _saved_overrides(path: Path, select) -> list[str]:
    """The list of override strings that `select` picks from the YAML file `path` (what Hydra saved);
    KlperbenchError naming the file if it is damaged."""
    try:
        found = select(OmegaConf.load(path))
        if not isinstance(found, ListConfig) or not all(isinstance(o, str) for o in found):
            raise ValueError(f"that is not a list of overrides (KEY=VALUE strings): {found!r}")
    except Exception as e:  # a YAML error, a missing key, another type: Hydra wrote it, something else changed it
        why = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise KlperbenchError(f"resume: {path} cannot be read ({why}); the command that made this directory is not known") from None
    return [str(o) for o in found]
