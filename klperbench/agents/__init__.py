"""Deterministic actor-critic agents: TD3 and DDPG, each readable top to bottom in one file."""
