"""The built-in tuners; importing this package registers them by name."""

from . import cmaes, de, gd, lm, ml, ukf

__all__ = ["cmaes", "de", "gd", "lm", "ml", "ukf"]
