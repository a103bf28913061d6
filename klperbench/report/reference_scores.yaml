# Fixed per-task normalisation of klperbench-report: (return - random) / (reference - random).
# Written by benchmarks/reference_scores.py (10 random-policy episodes per task,
# seeds 0, 1, ...); reference: null where no published reference or known maximum exists.
adroit-door:
  random: -45.789
  reference: null
  reference_source: null
adroit-hammer:
  random: -268.711
  reference: null
  reference_source: null
adroit-pen:
  random: -689.869
  reference: null
  reference_source: null
adroit-relocate:
  random: 11.658
  reference: null
  reference_source: null
ant-maze:
  random: 45.818
  reference: 700.0
  reference_source: 'the maximum: the dense reward exp(-distance) is at most 1 per step over 700 steps'
ball_in_cup-catch:
  random: 88.8
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
cartpole-swingup:
  random: 21.889
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
cheetah-run:
  random: 3.467
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
fetch-push:
  random: -9.181
  reference: 0.0
  reference_source: 'the maximum: the dense reward is minus the distance to the goal'
fetch-reach:
  random: -9.396
  reference: 0.0
  reference_source: 'the maximum: the dense reward is minus the distance to the goal'
finger-spin:
  random: 1.1
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
halfcheetah:
  random: -278.41
  reference: 4800.0
  reference_source: Gymnasium 1.4's registered reward_threshold (the return at which the task counts as solved)
hopper:
  random: 16.999
  reference: 3800.0
  reference_source: Gymnasium 1.4's registered reward_threshold (the return at which the task counts as solved)
hopper-hop:
  random: 0.012
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
hopper-stand:
  random: 1.871
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
humanoid-walk:
  random: 0.932
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
inverted_pendulum:
  random: 5.2
  reference: 950.0
  reference_source: Gymnasium 1.4's registered reward_threshold (the return at which the task counts as solved)
lunarlander:
  random: -200.27
  reference: 200.0
  reference_source: Gymnasium 1.4's registered reward_threshold (the return at which the task counts as solved)
pendulum:
  random: -1154.414
  reference: 0.0
  reference_source: 'the maximum: Pendulum''s reward is at most 0, reached upright at rest'
point-maze:
  random: 81.915
  reference: 300.0
  reference_source: 'the maximum: the dense reward exp(-distance) is at most 1 per step over 300 steps'
quadruped-run:
  random: 201.616
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
reacher:
  random: -43.809
  reference: -3.75
  reference_source: Gymnasium 1.4's registered reward_threshold (the return at which the task counts as solved)
reacher-easy:
  random: 37.8
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
reacher-hard:
  random: 2.1
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
walker-run:
  random: 23.098
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
walker-walk:
  random: 33.067
  reference: 1000.0
  reference_source: 'the maximum: dm-control rewards lie in [0, 1] per step over a 1,000-step episode'
walker2d:
  random: 4.324
  reference: 4592.3
  reference_source: D4RL's expert reference return for Walker2d (Fu et al. 2020); Gymnasium registers no threshold
