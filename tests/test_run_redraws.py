"""The run screen's redraw timer gives the tuner's thread the GIL: while the UI thread has
spent more than REDRAW_SHARE of the time since the last redraw, a tick draws nothing; the
first data and the run's end are never held back, and a hand-driven flush always draws."""

from __future__ import annotations

import time

import lattune_tui.screens.run as run_module
from lattune_tui.screens.run import RunScreen


def screen_between_ticks() -> RunScreen:
    """The screen's state that its timer reads, without an app around it."""
    screen = RunScreen.__new__(RunScreen)
    screen._dirty, screen.result, screen.shown_iteration = True, None, 5
    return screen


def ticked(screen: RunScreen) -> bool:
    """Whether one timer tick went on to flush."""
    flushed: list[bool] = []
    screen.flush = lambda: flushed.append(True)  # type: ignore[method-assign]
    screen._tick()
    return bool(flushed)


def busy_since(screen: RunScreen, cpu_s: float, wall_s: float) -> None:
    """As if the last redraw were ``wall_s`` ago and the UI thread had spent ``cpu_s`` since."""
    screen._drawn_cpu = time.thread_time() - cpu_s
    screen._drawn_at = time.monotonic() - wall_s


def test_a_tick_waits_while_drawing_took_more_than_its_share() -> None:
    screen = screen_between_ticks()
    busy_since(screen, cpu_s=0.5, wall_s=1.0)  # half the time drawing: more than a quarter
    assert run_module.REDRAW_SHARE < 0.5 and not ticked(screen)
    busy_since(screen, cpu_s=0.0, wall_s=1.0)  # idle since: draw
    assert ticked(screen)
    busy_since(screen, cpu_s=0.5, wall_s=1.0)
    screen._dirty = False  # nothing new: the tick only updates the status
    assert ticked(screen)


def test_the_first_data_is_never_held_back() -> None:
    """Mounting the screen costs the UI thread a second or more: the start run and the
    first iteration are drawn at the next tick all the same."""
    screen = screen_between_ticks()
    screen.shown_iteration = 0  # nothing but the start drawn yet
    busy_since(screen, cpu_s=0.9, wall_s=1.0)
    assert ticked(screen)


def test_the_runs_end_is_never_held_back() -> None:
    screen = screen_between_ticks()
    busy_since(screen, cpu_s=0.9, wall_s=1.0)
    screen.result = object()  # type: ignore[assignment]  # the tuner returned
    assert ticked(screen)
