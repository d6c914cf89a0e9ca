"""How the engine's sentences count: one formatter for "1 iteration", "2 iterations", so
that the CLI, the app and the exported files say it alike."""

from __future__ import annotations


def plural(count: int, noun: str) -> str:
    """``1 iteration``, ``2 iterations``."""
    return f"{count} {noun}{'' if count == 1 else 's'}"
