"""klperbench: experience-replay strategies for deterministic actor-critic agents, benchmarked."""

__version__ = "0.1.0"
