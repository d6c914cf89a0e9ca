"""The import's compiled kernels, compiled (or loaded from numba's cache) ahead of a log.

numba compiles one function at a time, behind one lock: a bag opened while a component's
kernels compile (half a minute after installing) waited that long for its own three
small kernels, two seconds of compiling. The app warms these first.
"""

from __future__ import annotations

import numpy as np

from .projection import path_geometry, project


def warm_import() -> None:
    """Fit, project and stitch-cut on a tiny curved road: every kernel a bag's import runs
    (the smoothing spline's GCV, the projection's match and foot, the stitcher's cut)."""
    from .ros2.nearest import first_nearest

    s = np.linspace(0.0, 30.0, 31)
    x, y = s, 0.002 * s**2
    geometry = path_geometry(x, y)
    project(geometry, x[2:8], y[2:8] + 0.3, np.arctan(0.004 * s[2:8]))
    first_nearest(np.column_stack([x, y]), 3.0, 0.5, 0.5)
