"""The text of `klperbench --help`: Hydra's template with klperbench's registry filled in."""

from __future__ import annotations

from omegaconf import OmegaConf

from klperbench import registry
from klperbench.config import public_keys_text

USAGE = """\
klperbench: benchmark experience-replay strategies (uniform, PER, KLPER, ...) for TD3, DDPG and SAC.

Usage: klperbench [-m] [KEY=VALUE ...]
  klperbench                                          TD3 + KLPER on Hopper-v5 (the default experiment)
  klperbench env=pendulum train.total_steps=8000 train.start_steps=1000 train.eval_every=1000   the quick start
  klperbench -m buffer=klper,per,uniform env=walker2d seed=0-4      15 runs; seed=A-B is inclusive
  klperbench -m buffer=klper buffer.n_candidates=1,2,4,8,16         ablation over N
  klperbench -m hydra/launcher=joblib buffer=klper,per,uniform seed=0-2   parallel local jobs
  klperbench -m hydra/launcher=ensemble buffer=klper,per,uniform seed=0-4   the same 15 runs as ensembles:
                                                      K runs per process in lockstep, one stacked update
  klperbench --cfg job                                print the composed config
  klperbench-tasks                                    every task: family, observation/action sizes
  klperbench -m experiment=paper_td3 budget=laptop    a preset grid (paper_td3, paper_ddpg, ablation_n, ...)
  klperbench-report outputs/multirun/<time>           figures, tables and statistics of a sweep
  klperbench resume=outputs/runs/<run>                continue a killed run from its newest checkpoint
  klperbench resume=outputs/multirun/<time>           re-run a sweep's unfinished jobs (finished ones are skipped)
  klperbench -m hydra/launcher=slurm hydra.launcher.partition=P ...   SLURM via submitit (extra: slurm)
  klperbench -m hydra/launcher=ray ...                Ray (extra: ray)

Public keys:
{public_keys}
Ctrl-C makes a run checkpoint and stop (a second Ctrl-C stops at once); run the same command again to
continue. SIGTERM, SIGUSR1 or SIGUSR2 make it checkpoint and exit with status 75 (requeue me).
Each run writes recording.rrd (open with `rerun RUN_DIR/recording.rrd`), eval.csv and status.json
into its directory under outputs/.
"""


def _registry_section() -> str:
    lines = []
    for kind, (group, option) in registry.GROUPS.items():
        title = registry.KIND_WORDS[kind][1]
        lines.append(f"== {title} ({option}=NAME, entry-point group {group}) ==")
        entries = registry.discover()[kind]
        width = max((len(n) for n in entries), default=0)
        for name, e in entries.items():
            lines.append(f"  {name.ljust(width)}  {e.summary}  [{e.distribution}]")
        lines.append("")
    return "\n".join(lines)


def help_template() -> str:
    """Resolver kb_help: returns a string.Template for Hydra ($APP_CONFIG_GROUPS etc. are Hydra's)."""
    body = _registry_section().replace("$", "$$")
    return (
        USAGE.format(public_keys=public_keys_text()).replace("$", "$$")
        + "\n== Config groups (GROUP=OPTION) ==\n$APP_CONFIG_GROUPS\n"
        + body
        + "\n== Config (override any key as KEY=VALUE) ==\n$CONFIG\n"
        + "Hydra's own flags: klperbench --hydra-help\n"
    )


def register_resolver() -> None:
    """Resolver kb_help, which conf/config.yaml's hydra.help.template uses."""
    if not OmegaConf.has_resolver("kb_help"):
        OmegaConf.register_new_resolver("kb_help", help_template)
