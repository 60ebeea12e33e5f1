"""Exceptions for mistakes a user can fix.

Every exception here carries a message that names the offending thing and how
to fix it. The CLI prints that message on one line and exits with status 2.
"""


class MjrlError(Exception):
    """Base class: a user-fixable problem, reported without a traceback."""


class UnknownTaskError(MjrlError):
    """A task name that no built-in task or plugin provides."""


class ConfigError(MjrlError):
    """A malformed config file, an unknown key or an out-of-range value."""


class PluginError(MjrlError):
    """A task plugin that fails to load or violates the Task contract."""


class CheckpointError(MjrlError):
    """A checkpoint that is missing, unreadable or incompatible."""


class RunDirError(MjrlError):
    """A run directory that cannot be used (exists, not writable, ...)."""


class TrainingError(MjrlError):
    """Training cannot go on (for example, repeated non-finite gradients)."""


class RecordingError(MjrlError):
    """A recording (.rrd) that is missing or unreadable, or a replay that cannot render."""
