"""The KPI table of ``--batch`` and of the app's results: start · tuned · recorded and the
change, in 80 columns; the app's marks each change better or worse (every KPI is a
magnitude: lower is better)."""

from __future__ import annotations

from typing import Any

from rich.table import Table
from rich.text import Text

NOISE_MARK = "~"
NOISE_NOTE = f"{NOISE_MARK}: the change is within the KPI's sampling noise (2 standard errors)"


def _number(value: float | None) -> str:
    return "—" if value is None else f"{value:.3g}"


def _change(change: dict[str, Any]) -> str:
    """ "+12.3 %" ("+2434 %" from 100 % on, to fit), with the noise mark where the change is
    within the noise."""
    percent = change["percent"]
    if percent is None:
        return "—"
    mark = NOISE_MARK if change["within_noise"] else " "
    return f"{percent:+.{1 if abs(percent) < 100 else 0}f} %{mark}"


def limit_state(entry: dict[str, Any]) -> str:
    """A limit of the result's ``limits`` in one word: VIOLATED, active (the tuned run is at
    it, or it shaped the tuning) or inactive."""
    return "VIOLATED" if entry["violated"] else "active" if entry["active"] else "inactive"


# how the app marks a limited KPI: a broken limit as a failure, one at its bound as a warning
LIMIT_STYLES = {"VIOLATED": "bold red", "active": "bold yellow", "inactive": "green"}


def limit_line(name: str, entry: dict[str, Any]) -> str:
    """One limit of the result's ``limits`` in words: "limit lateral_jerk_max ≤ 2.5 m/s³:
    2.49, active"."""
    state = limit_state(entry)
    return f"limit {name} ≤ {entry['limit']:.4g} {entry['unit']}: {entry['value']:.4g}, {state}"


def mark(change: dict[str, Any]) -> Text:
    """ "better" or "worse" for a change start → tuned outside the noise, else nothing."""
    delta = change["delta"]
    if delta is None or change["within_noise"] or delta == 0:
        return Text("")
    return Text("better", style="green") if delta < 0 else Text("worse", style="bold red")


ROWS = ("start", "tuned", "recorded", "change")


def kpi_table(
    kpis: dict[str, Any],
    title: str | None = "KPIs",
    marks: bool = False,
    heads: tuple[str, str, str, str] = ROWS,
    limits: dict[str, Any] | None = None,
) -> Table:
    """One row per KPI of a result document's ``kpis`` section (docs/kpis.md), with a
    better/worse mark per change where ``marks`` asks; ``heads`` titles the start, tuned,
    recorded and change columns (a comparison's: run a, run b). A KPI that ``limits`` (the
    result's section) limits has its name styled by the limit's state (:data:`LIMIT_STYLES`)."""
    table = Table(title=title, show_edge=False, pad_edge=False, caption=NOISE_NOTE)
    if marks:  # the app's pane: no rules, as its other tables, to leave 80 columns room
        table.box, table.padding = None, (0, 0, 0, 1)
    table.add_column("KPI", no_wrap=True)
    table.add_column("unit", no_wrap=True)
    for name in heads:
        table.add_column(name, justify="right", no_wrap=True)
    if marks:
        table.add_column("", no_wrap=True)
    for name, unit in kpis["units"].items():
        limit = (limits or {}).get(name)
        row = [
            name if limit is None else Text(name, style=LIMIT_STYLES[limit_state(limit)]),
            unit,
            _number(kpis["start"][name]),
            _number(kpis["tuned"][name]),
            _number(kpis["recorded"][name]),
            _change(kpis["change"][name]),
        ]
        table.add_row(*row, *([mark(kpis["change"][name])] if marks else []))
    return table
