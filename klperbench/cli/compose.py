"""`compose(overrides)`: the run config a command line would build, for scripts, notebooks and tests.

    from klperbench.cli.compose import compose
    cfg = compose(["env=walker2d", "buffer=per", "seed=3"])
    Trainer(cfg, "outputs/mine").run()

It rewrites the command line's own syntax (seed ranges, 1e6) and registers every strategy and agent
entry point first, as anything calling `hydra.compose` must.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from hydra import compose as hydra_compose
from hydra import initialize_config_module
from omegaconf import DictConfig

from klperbench import private_apis, registry
from klperbench.cli import help_text
from klperbench.cli.overrides import rewrite_exact_integers, rewrite_seed_ranges


def compose(overrides: list[str] | None = None, return_hydra_config: bool = False) -> DictConfig:
    with _configs():
        overrides = rewrite_exact_integers(rewrite_seed_ranges(list(overrides or [])))
        return hydra_compose(config_name="config", overrides=overrides, return_hydra_config=return_hydra_config)


@contextmanager
def env_configs() -> Iterator:
    """`env_config(name)`: the `env` node that `compose(["env=NAME"])` gives (the preset over its task
    family's schema, no other override applied), composed from the env group alone rather than as part of
    a whole run config, for commands that go through every task (klperbench-tasks)."""
    with _configs():
        yield lambda name: hydra_compose(config_name=f"env/{name}").env


@contextmanager
def _configs() -> Iterator[None]:
    help_text.register_resolver()
    registry.register_configs()
    private_apis.share_config_store()  # as the command line does: no copy of the whole store per composition
    private_apis.clear_hydra()
    with initialize_config_module(config_module="klperbench.conf", version_base="1.3"):
        yield
