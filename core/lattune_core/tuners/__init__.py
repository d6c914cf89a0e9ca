"""The built-in tuners; importing this package registers them by name."""

from . import gd, ml, ukf

__all__ = ["gd", "ml", "ukf"]
