"""A benchmark's run configs from its own options, checked as the command line checks them.

A bad name in an option (`--env hoper`, `--arms klpr`) then ends the benchmark before it measures
anything, with the command line's one-line message (the valid choices, a near match) after the option
it came from, and exit status 1 instead of Hydra's traceback.
"""

from __future__ import annotations

import sys

from omegaconf import DictConfig


def checked_compose(overrides: list[str], option: str) -> DictConfig:
    """`compose(overrides)` after klperbench's preflight has checked them; on a ConfigError, exit
    with `option: <the message>`."""
    from klperbench.cli import preflight
    from klperbench.cli.compose import compose
    from klperbench.errors import ConfigError

    try:
        preflight.check_command(list(overrides))
    except ConfigError as e:
        sys.exit(f"{option}: {e}")
    return compose(overrides)


def run_cli(cmd: list[str]) -> None:
    """A klperbench command line as a subprocess; if it fails (it has said why on stderr), exit with its status."""
    import subprocess

    returncode = subprocess.run(cmd).returncode
    if returncode != 0:
        sys.exit(returncode)
