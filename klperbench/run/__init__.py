"""A run's lifecycle: the trainer (train.py) over the RL step, a run's live state (training_run.py) and
directory (rundir.py: status, results, locks), checkpoints, preemption signals, evaluation and the
fault injection the tests use."""
