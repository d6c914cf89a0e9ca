"""The engine's own error types, so callers can tell bad input from bugs."""


class LattuneError(Exception):
    """Base class: an error the user can act on; its message is meant to be shown as is."""


class DriveLogError(LattuneError):
    """A file that is not a usable lattune drive log; the message names file, channel, sample."""


class ConfigError(LattuneError):
    """A configuration value that is missing, malformed or out of range."""


class SolverError(LattuneError):
    """The QP solver failed or reported the problem infeasible."""
