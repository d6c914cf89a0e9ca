"""The KPI table of ``--batch``: start · tuned · recorded and the change, in 80 columns."""

from __future__ import annotations

from typing import Any

from rich.table import Table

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


def limit_line(name: str, entry: dict[str, Any]) -> str:
    """One limit of the result's ``limits`` in words: "limit lateral_jerk_max ≤ 2.5 m/s³:
    2.49, active"."""
    state = "VIOLATED" if entry["violated"] else "active" if entry["active"] else "inactive"
    return f"limit {name} ≤ {entry['limit']:.4g} {entry['unit']}: {entry['value']:.4g}, {state}"


def kpi_table(kpis: dict[str, Any], title: str = "KPIs") -> Table:
    """One row per KPI of a result document's ``kpis`` section (docs/kpis.md)."""
    table = Table(title=title, show_edge=False, pad_edge=False, caption=NOISE_NOTE)
    table.add_column("KPI")
    table.add_column("unit")
    for name in ("start", "tuned", "recorded", "change"):
        table.add_column(name, justify="right")
    for name, unit in kpis["units"].items():
        table.add_row(
            name,
            unit,
            _number(kpis["start"][name]),
            _number(kpis["tuned"][name]),
            _number(kpis["recorded"][name]),
            _change(kpis["change"][name]),
        )
    return table
