"""The errors klperbench reports to users as one clear line instead of a traceback."""


class KlperbenchError(Exception):
    """A problem with the user's input or environment: printed as one message, exit status 2."""

    exit_code = 2


class ConfigError(KlperbenchError):
    """An impossible or unknown configuration value."""


class PluginError(KlperbenchError):
    """A third-party strategy or agent that failed to load or does not implement the interface."""


class DivergenceError(KlperbenchError):
    """A loss or KL score became NaN or infinite during training."""

    exit_code = 3


class CheckpointError(KlperbenchError):
    """A checkpoint that cannot be used: unreadable, corrupt, or from a different run."""


class RecordingError(KlperbenchError):
    """A recording (.rrd) that cannot be read: truncated, corrupt, or holding no recording."""


class DiskFullError(KlperbenchError):
    """The disk (or the quota) filled while a run wrote its files: the run stopped, its newest complete
    checkpoint and the results written before intact, to resume once space is freed."""

    exit_code = 74  # sysexits.h's EX_IOERR: neither bad input (2) nor a bug (1)
