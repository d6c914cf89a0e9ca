"""Receding reference snapshots stitched into one path: the reference at a pose is the
latest snapshot at or before it. Shared by every importer of planned trajectories."""

from __future__ import annotations

import numpy as np

from ..projection import DUPLICATE_M, START_TOLERANCE_M


class Stitcher:
    """Receding reference snapshots stitched into one path, as they arrive.

    Snapshot j applies from its time until the next one's. When snapshot j + 1
    arrives, the path so far is cut at the point of snapshot j nearest the ego
    (the latest pose at or before that time), and snapshot j + 1 goes on from
    there, from its first point ahead of the cut. Only the current snapshot is
    held whole, so memory grows with the path, not with the snapshots.

    "Nearest" is the nearest of the first stretch along the snapshot that comes
    within ``START_TOLERANCE_M`` of the nearest distance, so that a plan round a
    loop, which passes the ego again a lap on, is cut where the ego is. A
    snapshot with no point ahead of the cut (a late one, wholly behind the ego)
    adds nothing; the next one goes on from the same cut.
    """

    def __init__(self) -> None:
        from .nearest import first_nearest  # numba: loaded with the first stitcher

        self._nearest = first_nearest
        self._done: list[np.ndarray] = []
        self._current: np.ndarray | None = None
        self._start = 0
        self.snapshots = 0

    def unchanged(self) -> None:
        """Count a snapshot known to repeat the previous one's points, as add() would."""
        self.snapshots += 1

    def add(self, points: np.ndarray, ego: tuple[float, float] | None) -> None:
        """``points`` (n×2 map x, y) of the next snapshot; ``ego`` the latest pose, if any."""
        self.snapshots += 1
        if len(points) == 0:
            return
        if self._current is None:
            self._current, self._start = points, 0
            return
        if self._current.shape == points.shape and np.array_equal(self._current, points):
            return  # republished unchanged
        tail = self._current[self._start :]
        if len(tail):
            at = np.asarray(ego) if ego is not None else points[0]
            cut = self._start + self._first_nearest(tail, at)
            self._done.append(self._current[self._start : cut + 1].copy())  # not a view of it all
        end = self._done[-1][-1]
        j = self._first_nearest(points, end)
        # The new snapshot's first point ahead of the cut, along its own direction there
        # (for a snapshot of one point, the direction from the cut to it).
        if len(points) == 1:
            direction = points[0] - end
        elif j + 1 < len(points):
            direction = points[j + 1] - points[j]
        else:
            direction = points[j] - points[j - 1]
        if np.dot(points[j] - end, direction) <= 0:
            j += 1
        self._current, self._start = points, j

    def _first_nearest(self, points: np.ndarray, at: np.ndarray) -> int:
        """The point nearest ``at`` in the first stretch of ``points`` nearly as near as the
        nearest (:func:`.nearest.first_nearest`)."""
        return self._nearest(points, float(at[0]), float(at[1]), START_TOLERANCE_M)

    def spacing(self) -> float | None:
        """The median chord (m) between the latest snapshot's points: how far apart the planner
        samples its path (None with fewer than two distinct points).

        The stitched path does not show it: each snapshot is cut where the ego is, so a slow
        ego's path is a point a snapshot, as dense as the ego moves (15 cm at 1.5 m/s and
        10 Hz), while the last snapshot still stops up to this spacing short of the road's end.
        """
        if self._current is None:
            return None
        steps = np.hypot(*np.diff(self._current, axis=0).T)
        steps = steps[steps > DUPLICATE_M]
        return float(np.median(steps)) if steps.size else None

    def path(self) -> np.ndarray:
        """The stitched map points (n×2)."""
        parts = [*self._done]
        if self._current is not None:
            parts.append(self._current[self._start :])
        return np.concatenate(parts) if parts else np.zeros((0, 2))
