"""Drives for Apollo's LQR tests: speed sweeps along a winding path."""

from __future__ import annotations

import numpy as np

from lattune_core.drive import DriveLog
from lattune_core.reference import ReferencePath


def speed_sweep(
    duration: float, v_low: float, v_high: float, rate: float = 10.0, d0: float = 0.3
) -> DriveLog:
    """A drive from v_low up to v_high and back (a cosine) along a gently winding path,
    in a bend from the start (the loop starts steering at its curvature)."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    v = v_low + (v_high - v_low) * 0.5 * (1.0 - np.cos(2.0 * np.pi * t / duration))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    path_s = np.linspace(0.0, s[-1] + 200.0, 800)
    kappa = 0.01 * np.cos(path_s / 25.0)
    theta = 0.3 + np.concatenate(
        [[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(path_s))]
    )
    path = ReferencePath(path_s, theta, kappa)
    heading, curvature, _ = path.sample(s)
    return DriveLog(
        t=t,
        s=s,
        v=v,
        d=np.where(t == 0, d0, 0.0),
        theta=heading,
        kappa=curvature,
        references=(path,),
        reference_index=np.zeros(len(t), dtype=int),
    )
