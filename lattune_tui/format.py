"""Numbers, durations and paths as the app shows them: short, exact where it matters,
and names and paths broken after their separators where a column ends, never cut."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console, ConsoleOptions, RenderResult
from rich.measure import Measurement
from rich.text import Text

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


def sized(value: float, width: int = 7) -> str:
    """``value`` in at most ``width`` characters, as many significant digits as fit.

    Positional between 0.01 and 10⁴ (``63.2``, ``0.0253``), else with a short exponent
    (``8.93e-3``, ``1.0e5``): a weight is told apart from its neighbours in a column of
    fixed width without being cut. ``width`` below 5 still gives the shortest form.
    """
    if not math.isfinite(value):
        return number(value)
    if value == 0:
        return "0"
    magnitude = abs(value)
    if 0.01 <= magnitude < 1e4:
        places = width - len(f"{value:.0f}") - 1  # the integer part and the point
        text = f"{value:.{max(places, 0)}f}"
        if "." in text:
            text = text.rstrip("0").rstrip(".")
        if text not in ("0", "-0") and len(text) <= width:
            return text
    for digits in range(max(width - 4, 1), -1, -1):  # d.ddd + e + exponent
        mantissa, exponent = f"{value:.{digits}e}".split("e")
        if "." in mantissa:
            mantissa = mantissa.rstrip("0")
            mantissa += "0" if mantissa.endswith(".") else ""  # 1.0e5 reads as a float
        text = f"{mantissa}e{int(exponent)}"
        if len(text) <= width:
            return text
    return text


# the header's cells around its title at any width: its icon, padding and "lattune — "
HEADER_CELLS = 28


def titled_path(path: str | Path, width: int, before: str = "") -> str:
    """The path for a header of ``width`` cells after ``before``: :func:`display_path`, or
    the file's name where that would not fit (Textual cuts a long title with ``…``)."""
    text = display_path(path)
    return text if len(before) + len(text) <= width - HEADER_CELLS else Path(path).name


def wrap_name(name: str, width: int, after: str = "_") -> str:
    """``name`` in lines of at most ``width`` cells, broken after each ``after`` (its
    underscores; a path's slashes), a part longer than a line folded: nothing left out."""
    width = max(width, 1)
    lines: list[str] = []
    line = ""
    for part in name.replace(after, after + "\0").split("\0"):
        if line and len(line) + len(part) > width:
            lines.append(line)
            line = ""
        line += part
        while len(line) > width:
            lines.append(line[:width])
            line = line[width:]
    return "\n".join([*lines, line] if line else lines)


@dataclass(frozen=True)
class Wrapped:
    """A name or path broken after its separators at the width it is drawn at."""

    text: str
    after: str = "/"

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        yield Text(wrap_name(self.text, options.max_width, self.after))

    def __rich_measure__(self, console: Console, options: ConsoleOptions) -> Measurement:
        parts = self.text.replace(self.after, self.after + "\0").split("\0")
        return Measurement(max(len(p) for p in parts), len(self.text))
