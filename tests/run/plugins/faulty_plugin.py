"""faulty: uniform replay with bugs on request, for the fault-isolation tests. buffer.build_fails_for=S:
its constructor raises in the run with seed S; buffer.fails_at=N with buffer.fails_for=S: sample raises
from env step N in the run with seed S (-1: every seed)."""

from dataclasses import dataclass

from klperbench.replay.base import StrategyConfig
from klperbench.replay.uniform import Uniform


@dataclass
class FaultyConfig(StrategyConfig):
    name: str = "faulty"
    build_fails_for: int = -2  # seed whose run cannot be built; -2: none
    fails_at: int = -1  # env step from which sample raises; -1: never
    fails_for: int = -1  # seed whose run raises; -1: every seed


class Faulty(Uniform):
    Config = FaultyConfig

    def __init__(self, cfg, storage, generator, seed):
        if seed == cfg.build_fails_for:
            raise RuntimeError(f"faulty plugin: cannot build seed {seed}")
        super().__init__(cfg, storage, generator, seed)
        self.seed = seed

    def sample(self, batch_size, ctx):
        if 0 <= self.cfg.fails_at <= ctx.step and self.cfg.fails_for in (-1, self.seed):
            raise RuntimeError(f"faulty plugin: bug at step {ctx.step}")
        return super().sample(batch_size, ctx)
