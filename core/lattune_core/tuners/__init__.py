"""The built-in tuners, each module's ``TUNER``; the project's pyproject files register
them as entry points of the group ``lattune.tuners``, exactly as a plugin registers its own
(:mod:`.registry` finds them)."""

from . import cmaes, de, gd, lm, ml, ukf

BUILT_IN = tuple(m.TUNER for m in (cmaes, de, gd, lm, ml, ukf))

# The global method to reach for first: on the sample test track it finds the best basin
# known (J = 30.06) from p₀ with either seed tried, where CMA-ES stops at 31.5 (de.py).
GLOBAL_DEFAULT = "de"

__all__ = ["BUILT_IN", "GLOBAL_DEFAULT", "cmaes", "de", "gd", "lm", "ml", "ukf"]
