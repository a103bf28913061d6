"""The command line: `klperbench` (main.py), its argv rewrites (overrides.py), the checks of every job
before anything is written (preflight.py), Hydra's errors said in one line (composition_errors.py),
the help text, `compose()` for scripts and `klperbench-tasks`."""
