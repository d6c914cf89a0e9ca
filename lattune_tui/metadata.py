"""A drive's metadata as key/value rows that read at any width.

The metadata are strings, some of them JSON (an import's settings and actuator fit,
``{"delay_s": 0.24, "r2": 0.9999423908664546, …}``) and some numbers printed in full
(``0.6134062844390892``). Shown raw in the narrow column beside the drive's summary at 80
columns they broke mid-token. Here an object's members become rows of their own under its
key, numbers read as the app writes them (:func:`~.format.number`), and where keys and
values do not fit side by side as columns each row is ``key value`` on one line, or its
value goes under its key, wrapped at its spaces.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass

from rich.console import Console, ConsoleOptions, RenderableType, RenderResult
from rich.padding import Padding
from rich.table import Table
from rich.text import Text

from .format import number

# values narrower than this beside their keys are put under them instead
MIN_VALUE_WIDTH = 20


def shown(value: object) -> str:
    """A value as text: a float in the app's short form, whole numbers and words as they are."""
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, float):
        return number(value, 5)
    if value == "":
        return "(not set)"
    if isinstance(value, str):
        try:
            parsed = float(value)
        except ValueError:
            return value
        return value if "." not in value and "e" not in value.lower() else number(parsed, 5)
    if isinstance(value, list):
        return ", ".join(shown(v) for v in value)
    return str(value)


def entries(metadata: Mapping[str, object]) -> list[tuple[str, str | list[tuple[str, str]]]]:
    """Each key with its value, or with its members' rows when its value is a JSON object."""
    rows: list[tuple[str, str | list[tuple[str, str]]]] = []
    for key, value in sorted(metadata.items()):
        parsed: object = value
        if isinstance(value, str) and value.startswith("{"):
            try:
                parsed = json.loads(value)
            except json.JSONDecodeError:
                parsed = value
        if isinstance(parsed, Mapping):
            rows.append((key, [(str(k), shown(v)) for k, v in parsed.items()]))
        else:
            rows.append((key, shown(parsed)))
    return rows


@dataclass(frozen=True)
class KeyValues:
    """The rows as a two-column grid where it fits, else each value under its key."""

    metadata: Mapping[str, object]

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        rows = entries(self.metadata)
        keys = [k for k, _ in rows] + [
            f"  {k}" for _, v in rows if isinstance(v, list) for k, _ in v
        ]
        key_width = max((len(k) for k in keys), default=0)
        if key_width + 1 + MIN_VALUE_WIDTH <= options.max_width:
            grid = Table.grid(padding=(0, 1))
            grid.add_column(style="bold", no_wrap=True)
            grid.add_column(overflow="fold")
            for key, value in rows:
                if isinstance(value, str):
                    grid.add_row(key, value)
                    continue
                grid.add_row(key, "")
                for member, text in value:
                    grid.add_row(Text(f"  {member}", style="not bold"), text)
            yield grid
            return
        for key, value in rows:  # each row on a line where it fits, else its value under it
            if isinstance(value, str):
                yield from row(key, value, options.max_width)
                continue
            yield Text(key, style="bold", overflow="fold")
            width = options.max_width - 2
            members = Table.grid(padding=(0, 1))
            members.add_column(no_wrap=True)
            members.add_column(overflow="fold")
            for member, text in value:
                members.add_row(member, text)
            widest = max(len(m) for m, _ in value) + 1 + max(len(t) for _, t in value)
            lines = (
                [members]
                if widest <= width
                else [line for m, t in value for line in row(m, t, width, bold=False)]
            )
            for line in lines:
                yield Padding(line, (0, 0, 0, 2))


def row(key: str, value: str, width: int, *, bold: bool = True) -> list[RenderableType]:
    """``key value`` on one line when it fits in ``width``, else the value indented under it."""
    style = "bold" if bold else ""
    if len(key) + 1 + len(value) <= width:
        return [Text.assemble((key, style), " ", value)]
    return [
        Text(key, style=style, overflow="fold"),
        Padding(Text(value, overflow="fold"), (0, 0, 0, 2)),
    ]
