"""An ASCII line chart drawn by plotext at the widget's size, cheap enough to redraw live.

Series are decimated to the plot's width before plotext sees them (a 1000-sample
drive in a 40-column plot draws 160 points, not 1000), a NaN breaks a line (a
drive split into segments is not joined across its gaps), and the text is cached
until the data, the size, the scale or the theme changes, so a redraw over a slow
SSH link sends only what changed. Colours come from the Textual theme; with
``NO_COLOR`` each series gets its own marker character instead.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from rich.console import RenderableType
from rich.text import Text
from textual.color import Color
from textual.reactive import reactive
from textual.widget import Widget

from ..format import number


@dataclass(frozen=True, eq=False)
class Series:
    """One line: its legend label, data, theme colour name and NO_COLOR marker."""

    label: str
    x: np.ndarray
    y: np.ndarray
    color: str = "foreground"
    marker: str = "•"


def decimate(x: np.ndarray, y: np.ndarray, buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """Keep the first, the last, and each bucket's lowest and highest point, in order.

    Peaks survive (a plain stride would skip them); the result has at most
    2·buckets + 2 points. Non-finite points are dropped first.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    finite = np.isfinite(x) & np.isfinite(y)
    x, y = x[finite], y[finite]
    if buckets < 1 or len(y) <= 2 * buckets + 2:
        return x, y
    edges = np.linspace(0, len(y), buckets + 1).astype(int)
    keep = [0, len(y) - 1]
    for lo, hi in itertools.pairwise(edges):
        if hi > lo:
            chunk = y[lo:hi]
            keep += [lo + int(np.argmin(chunk)), lo + int(np.argmax(chunk))]
    index = np.unique(keep)
    return x[index], y[index]


def pieces(x: np.ndarray, y: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The runs of finite points, in order: each is drawn as a line of its own."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    finite = np.concatenate(([0], np.isfinite(x) & np.isfinite(y), [0])).astype(np.int8)
    edges = np.flatnonzero(np.diff(finite))
    return [(x[lo:hi], y[lo:hi]) for lo, hi in zip(edges[::2], edges[1::2], strict=True)]


def nice_ticks(lo: float, hi: float, count: int) -> list[float]:
    """About ``count`` round tick positions (1, 2, 2.5 or 5 × 10ᵏ apart) in [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo or count < 1:
        return [lo] if math.isfinite(lo) else []
    power = 10.0 ** math.floor(math.log10((hi - lo) / count))
    best: list[float] = []
    for step in (m * power for m in (0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0)):
        first = math.ceil(lo / step - 1e-9) * step
        ticks = [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]
        if len(ticks) <= count + 1 and abs(len(ticks) - count) < abs(len(best) - count):
            best = ticks
    return best


def log_ticks(lo: float, hi: float, count: int) -> list[float]:
    """Powers of ten in [lo, hi], then 1-2-5 steps, then linear ticks for a narrow range."""
    for mantissas in ((1.0,), (1.0, 2.0, 5.0)):
        ticks = [
            m * 10.0**k
            for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
            for m in mantissas
            if lo <= m * 10.0**k <= hi
        ]
        if 2 <= len(ticks) <= count + 1:
            return ticks
    return nice_ticks(lo, hi, count)


def thinned(ticks: list[float], rows: int) -> list[float]:
    """Every k-th tick, so that no two share one of the chart's ``rows``: in a chart two rows
    high, κ's -0.05, 0 and 0.05 drew -0.05 and 0.00 over each other as "-0.00"."""
    if len(ticks) <= max(rows, 1):
        return ticks
    return ticks[:: math.ceil(len(ticks) / max(rows, 1))]


def tick_labels(ticks: Sequence[float]) -> list[str]:
    """Labels with as many decimals as the spacing needs, the same for all ticks."""
    if len(ticks) < 2:
        return [number(t, 3) for t in ticks]
    step = min(abs(b - a) for a, b in itertools.pairwise(ticks))
    biggest = max(abs(t) for t in ticks)
    if step <= 0 or step < 1e-4 or biggest >= 1e5:
        for digits in range(3, 10):
            labels = [number(t, digits) for t in ticks]
            if len(set(labels)) == len(labels):
                break
        return labels
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    if any(abs(round(t, decimals) - t) > step * 1e-6 for t in ticks):
        decimals += 1
    return [f"{t:.{decimals}f}".replace("-0.000", "0.000").lstrip() for t in ticks]


class Plot(Widget):
    """A titled chart of a few series; its legend is the first line, the plot the rest."""

    log_y: reactive[bool] = reactive(False)

    def __init__(
        self,
        title: str,
        *,
        x_unit: str = "",
        id: str | None = None,
        classes: str | None = None,
        placeholder: str = "no data yet",
    ) -> None:
        super().__init__(id=id, classes=classes)
        self.title = title
        self.x_unit = x_unit
        self.placeholder = placeholder  # said in place of the chart until there is data
        self._series: tuple[Series, ...] = ()
        self._cache_key: tuple[object, ...] | None = None
        self._cache: Text = Text()
        self._variables: dict[str, str] = {}

    def on_mount(self) -> None:
        self.watch(self.app, "theme", lambda: self.refresh(), init=False)

    def set_series(self, series: Sequence[Series]) -> None:
        """Replace the data; the chart is rebuilt on the next render."""
        self._series = tuple(series)
        self._cache_key = None
        self.refresh()

    def watch_log_y(self) -> None:
        self.refresh()

    def render(self) -> RenderableType:
        width, height = self.content_size
        key = (width, height, self.log_y, self.app.theme, self.app.no_color)
        if key != self._cache_key:
            # the theme's colours, made afresh by each call (a tenth of a chart's time)
            self._variables = self.app.get_css_variables()
            self._cache = self._build(width, height)
            self._cache_key = key
        return self._cache

    def _rgb(self, color: str) -> tuple[int, int, int]:
        variables = self._variables
        return Color.parse(variables.get(color, variables["foreground"])).rgb

    def _legend(self, width: int) -> Text:
        """The title and the series' keys on one line, or on as many as they need, each key
        whole (a campaign's title names its drive; at 80 columns a plot is 25 wide)."""
        title = Text(self.title + (" (log)" if self.log_y else ""), style="bold")
        lines = list(title.wrap(self.app.console, max(width, 1), overflow="fold"))
        for key in self._keys():
            line = lines[-1]
            if line.cell_len + 2 + key.cell_len > width:
                lines.append(key)
            else:
                lines[-1] = Text("  ").join([line, key])
        return Text("\n").join(lines)

    def _keys(self) -> list[Text]:
        """Each series' key: its colour's line (its marker without colour) and its label."""
        keys = []
        for series in self._series:
            if self.app.no_color:
                keys.append(Text(f"{series.marker} {series.label}"))
            else:
                red, green, blue = self._rgb(series.color)
                key = Text("━ ", style=f"#{red:02x}{green:02x}{blue:02x}")
                keys.append(key.append(series.label))
        return keys

    def _build(self, width: int, height: int) -> Text:
        legend = self._legend(width)
        height -= legend.plain.count("\n")  # a legend on two lines takes a row of the chart
        data = []
        for series in self._series:  # each piece gets its share of the width's points
            parts = pieces(series.x, series.y)
            total = sum(len(x) for x, _ in parts)
            for x, y in parts:
                data.append((series, *decimate(x, y, max(1, width * 2 * len(x) // total))))
        if self.log_y:  # drawn as log10(y) on a linear axis with labels in y
            data = [(s, x[y > 0], np.log10(y[y > 0])) for s, x, y in data]
        data = [(s, x, y) for s, x, y in data if len(x)]
        if height < 5 or width < 24 or not data:
            if not data:
                legend.append(f"\n{self.placeholder}", style="italic")
            return legend
        import plotext as plt  # at the first chart, not at start: it builds its docs on import

        figure = plt.figure
        figure.clear()
        figure.theme("colorless")
        figure.plot_size(width, height - 1)
        for series, x, y in data:
            if self.app.no_color:
                marker = plt.marker(series.marker)
            else:
                marker = plt.marker("braille", pixel=plt.pixel(foreground=self._rgb(series.color)))
            signal = figure.signal(x.tolist(), y.tolist(), marker=marker)
            signal.lines()
            figure.draw(signal)
        figure.legend(active=False)
        x_lo = min(float(x.min()) for _, x, _ in data)
        x_hi = max(float(x.max()) for _, x, _ in data)
        y_lo = min(float(y.min()) for _, _, y in data)
        y_hi = max(float(y.max()) for _, _, y in data)
        x_ticks = nice_ticks(x_lo, x_hi, max(2, width // 12))
        y_count = max(2, min(5, (height - 3) // 2))
        rows = height - 4  # plot_size's height less the frame's two lines and the x labels
        x_labels = tick_labels(x_ticks)
        if x_labels and self.x_unit:
            x_labels[-1] += f" {self.x_unit}"
        figure.ruler("x").ticks(x_ticks, x_labels)
        if self.log_y:
            y_ticks = thinned(log_ticks(10.0**y_lo, 10.0**y_hi, y_count), rows)
            figure.ruler("y").ticks(
                [math.log10(t) for t in y_ticks], [number(t, 3) for t in y_ticks]
            )
        else:
            y_ticks = thinned(nice_ticks(y_lo, y_hi, y_count), rows)
            figure.ruler("y").ticks(y_ticks, tick_labels(y_ticks))
        chart = Text.from_ansi(figure.build().string(colorless=self.app.no_color).rstrip("\n"))
        chart.no_wrap = True
        return Text("\n").join([legend, chart])
