"""The `klperbench` console script: seed ranges, plugin registration, then the Hydra main.

Before Hydra parses argv, `seed=A-B` is rewritten to `seed=range(A,B+1)` (A..B inclusive), always,
with or without -m and with every launcher (Hydra itself would read "0-4" as a string). Then every
entry point of `klperbench.strategies` / `klperbench.agents` is stored in Hydra's ConfigStore, so
plugins are selectable by name in the main process and in every launcher's workers. Code that calls
`hydra.compose` directly must call `klperbench.cli.register()` first.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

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


def register() -> None:
    """Store the schema and every registered strategy and agent in Hydra's ConfigStore."""
    from klperbench import config, registry  # noqa: F401  (config registers the resolvers)

    registry.register_configs()


def _on_parallel_launcher() -> bool:
    try:
        target = str(HydraConfig.get().launcher.get("_target_", ""))
    except Exception:
        return False
    return "joblib" in target.lower() or "ray" in target.lower()


@hydra.main(version_base="1.3", config_path="pkg://klperbench.conf", config_name="config")
def hydra_main(cfg: DictConfig) -> float | None:
    from klperbench import train
    from klperbench.train import STATUS, write_status

    run_dir = HydraConfig.get().runtime.output_dir
    if cfg.threads is None and _on_parallel_launcher():
        with open_dict(cfg):
            cfg.threads = 1  # parallel jobs must not fight over cores
    try:
        result = train.run(cfg, run_dir)
    except BaseException as e:
        status = Path(run_dir) / STATUS
        if not status.exists() or '"failed"' not in status.read_text():
            write_status(Path(run_dir), status="failed", error=f"{type(e).__name__}: {e}")
        if isinstance(e, KlperbenchError):
            print(f"klperbench: error: {e}", file=sys.stderr)
            raise SystemExit(e.exit_code) from None
        raise
    final = result.evaluations[-1]["return_mean"]
    print(f"klperbench: finished {run_dir} (final eval return {final:.2f}); recording: {result.recording}")
    return final


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        argv = rewrite_seed_ranges(argv)
        register()
    except KlperbenchError as e:
        print(f"klperbench: error: {e}", file=sys.stderr)
        raise SystemExit(e.exit_code) from None
    from klperbench import registry

    for entry in registry.broken_entries():
        print(
            f"klperbench: warning: {'strategy' if entry.kind == 'strategies' else 'agent'} plugin {entry.name!r} from {entry.distribution} is unusable: {entry.error}",
            file=sys.stderr,
        )
    sys.argv = [sys.argv[0], *argv]
    hydra_main()


if __name__ == "__main__":
    main()
