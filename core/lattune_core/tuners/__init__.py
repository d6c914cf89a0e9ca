"""The built-in tuners; importing this package registers them by name."""

from . import cmaes, de, gd, lm, ml, ukf

# The global method to reach for first: on the sample test track it finds the best basin
# known (J = 30.06) from p₀ with either seed tried, where CMA-ES stops at 31.5 (de.py).
GLOBAL_DEFAULT = "de"

__all__ = ["GLOBAL_DEFAULT", "cmaes", "de", "gd", "lm", "ml", "ukf"]
