"""The tuning cost J: how far the closed loop drives from the recording.

J(p) = Σₜ (xₜ − C y_d,ₜ)ᵀ Q_J (xₜ − C y_d,ₜ), y_d = [d, θ, κ] recorded,
C y_d = [d, θ, κ, 0], Q_J = diag(1, 1, 1, 1e−8): the tiny weight on κ̇ keeps the
unmeasured state from drifting without letting it matter.
"""

from __future__ import annotations

import numpy as np

from .drive import DriveLog

Q_J = np.array([1.0, 1.0, 1.0, 1e-8])
_SQRT_QJ = np.sqrt(Q_J)


def residuals(states: np.ndarray, drive: DriveLog) -> np.ndarray:
    """√Q_J (xₜ − C y_d,ₜ) for every sample, flattened, so that J = ‖r‖²."""
    return ((states - drive.measured_states()) * _SQRT_QJ).ravel()


def tracking_cost(states: np.ndarray, drive: DriveLog) -> float:
    r = residuals(states, drive)
    return float(r @ r)


def deviations(states: np.ndarray, drive: DriveLog) -> dict[str, float]:
    """Σ Δd², Σ Δθ², Σ Δκ², as in the paper's Table II."""
    err = states[:, :3] - drive.measured_states()[:, :3]
    sq = np.sum(err * err, axis=0)
    return {"d": float(sq[0]), "theta": float(sq[1]), "kappa": float(sq[2])}
