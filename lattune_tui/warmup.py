"""Compile (or load from numba's cache) a component's kernels before the first run needs them.

The first run after installation would otherwise wait about 30 s for numba; started when
the app starts, that happens while the user looks at the drive summary and the set-up.
What is compiled is the component's own warm-up (the contract's ``warmup``).
"""

from __future__ import annotations

from lattune_core.components import get_component

_warm: set[str] = set()  # the components whose kernels this process has compiled or loaded


def warm_component(name: str) -> None:
    """Call the component's warm-up (seconds on a cold cache; nothing if it has none)."""
    get_component(name).warm()
    _warm.add(name)


def needs_warming(name: str) -> bool:
    """Whether the component has a warm-up this process has not done yet."""
    return name not in _warm and get_component(name).warmup is not None
