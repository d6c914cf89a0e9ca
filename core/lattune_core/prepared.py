"""What a backend prepares once per drive and settings, kept for the runs that follow.

A tuning runs the same drives hundreds of times with one set of settings; what depends on
them alone (Autoware's prepared reference, Apollo's kernel inputs) is made once. Kept by
the drive's content (:func:`~.sim.content_id`) and the settings, the most recent few, safe
across the evaluator's threads.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

from .drive import DriveLog
from .sim import content_id

S = TypeVar("S", bound=Hashable)
T = TypeVar("T")


class PreparedCache(Generic[S, T]):
    """``make(drive, settings)``'s result per drive content and settings, the last ``size``."""

    def __init__(self, make: Callable[[DriveLog, S], T], size: int = 32) -> None:
        self.make = make
        self.size = size
        self._kept: OrderedDict[tuple[str, S], T] = OrderedDict()
        self._lock = threading.Lock()

    def __call__(self, drive: DriveLog, settings: S) -> T:
        key = (content_id(drive), settings)
        with self._lock:
            if key in self._kept:
                self._kept.move_to_end(key)
                return self._kept[key]
        made = self.make(drive, settings)  # outside the lock: threads prepare other drives
        with self._lock:
            self._kept[key] = made
            while len(self._kept) > self.size:
                self._kept.popitem(last=False)
        return made
