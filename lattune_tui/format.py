"""Numbers, durations and paths as the app shows them: short, exact where it matters."""

from __future__ import annotations

import math
from pathlib import Path

from lattune_core.words import plural as plural  # the engine's, for the screens


def number(value: float, digits: int = 4) -> str:
    """A compact number with ``digits`` significant digits (``-`` for non-finite)."""
    if not math.isfinite(value):
        return "inf" if value > 0 else "-inf" if value < 0 else "nan"
    text = f"{value:.{digits}g}"
    mantissa, _, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if exponent else mantissa


def exact(value: float | int) -> str:
    """A value for an input field: short when that reads back exactly, else ``repr``."""
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    short = f"{value:g}"
    return short if float(short) == value else repr(value)


def editable(value: float, width: int = 12) -> str:
    """A value for a narrow input field: exact when that fits in ``width``, else 7 digits.

    A field scrolls a long ``repr`` such as ``3.1982267046259905e-05`` so that
    the exponent is out of sight and the value reads as 3.2; the short form
    always keeps the exponent.
    """
    text = exact(value)
    return text if len(text) <= width else f"{value:.7g}"


def duration(seconds: float) -> str:
    """``42.1 s``, ``3m05s`` or ``2h10m``: precise when short, coarse when long."""
    if not math.isfinite(seconds) or seconds < 0:
        return "-"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes}m{secs:02d}s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m"


def change(before: float, after: float) -> str:
    """Relative change as a signed percentage."""
    if not (math.isfinite(before) and math.isfinite(after)) or before == 0:
        return "-"
    return f"{100.0 * (after - before) / abs(before):+.1f}%"


def display_path(path: str | Path) -> str:
    """A path relative to the working directory when inside it, with ``~`` for home."""
    target = Path(path).expanduser()
    if not target.is_absolute():
        return str(target)
    for base, prefix in ((Path.cwd(), ""), (Path.home(), "~/")):
        try:
            return prefix + str(target.relative_to(base))
        except ValueError:
            continue
    return str(target)
