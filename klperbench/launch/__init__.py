"""Launching jobs: a sweep's fault-isolated child processes (sweep.py, job.py), the ensemble launcher
(ensemble.py) and its plan of which jobs train together (grouping.py), and groups sent to a cluster
(cluster.py, through submitit or Ray: executor.py)."""
