"""The built-in tuners; importing this package registers them by name."""

from . import gd, lm, ml, ukf

__all__ = ["gd", "lm", "ml", "ukf"]
