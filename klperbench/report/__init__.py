"""Reports from sweeps: the paper's figures and a statistically sound comparison (`klperbench-report`)."""
