"""The engine's own error types, so callers can tell bad input from bugs."""


class LattuneError(Exception):
    """Base class: an error the user can act on; its message is meant to be shown as is."""


class DriveLogError(LattuneError):
    """A file that is not a usable lattune drive log; the message names file, channel, sample."""


class DamagedLogError(DriveLogError):
    """A drive log with damaged parts, refused until the caller asks for its intact parts.

    ``damage`` says what is damaged and where, without the how-to that ends the
    message, so that an app can offer its own way to use the intact parts.
    """

    def __init__(self, damage: str, how_to: str) -> None:
        super().__init__(f"{damage}: {how_to}")
        self.damage = damage


class ConfigError(LattuneError):
    """A configuration value that is missing, malformed or out of range."""


class SolverError(LattuneError):
    """The QP solver failed or reported the problem infeasible."""


class LattuneWarning(UserWarning):
    """Something the user should know and may act on (a setting read but not simulated): the
    command line says it in one ``warning:`` line, the app in a notification."""
