"""Where a run's numbers go: a Rerun recording, a plain evaluation table, a progress display."""
