"""Off-policy actor-critic agents: TD3 and DDPG (deterministic policies) and SAC (a squashed Gaussian), each
readable top to bottom in one file; base.py holds what they share, stack.py and adam.py the stacked form
an ensemble trains (docs/writing_an_agent.md)."""
