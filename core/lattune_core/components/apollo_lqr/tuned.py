"""The tuned parameters of Apollo's LQR: names, bounds, and where each sits in the conf.

- ``matrix_q_0`` … ``matrix_q_3``: ``matrix_q[i]``, the diagonal of Q on [e, ė, θe, θ̇e]
  (R = 1 is Apollo's scale and is held; a preview window's entries after them are held);
- ``lat_err_ratio_j``, ``heading_err_ratio_j``: the ratio of the j-th entry (the conf's
  order) of ``lat_err_gain_scheduler`` / ``heading_err_gain_scheduler``, which scale Q(0,0)
  and Q(2,2) by their curve over |v|; the knots' speeds are the conf's and stay;
- ``cf``, ``cr`` (N/rad): the controller's axle cornering stiffnesses, its model of the
  car (A, B and the feed-forward's kv); the re-simulated car keeps the conf's. Held by
  default.

Q(0,0)(v) = matrix_q[0] · r_lat(v) and the curve is linear in its ratios, so scaling
``matrix_q_0`` by c and every lateral ratio by 1/c leaves every run unchanged: the
first knot's ratio of each scheduler is held by default (Apollo's shipped confs have it
at 1, the other knots relative to it), which fixes that scale as ``w_u`` fixes the
paper planner's. ``matrix_q_1`` and ``matrix_q_3`` are 0 in the shipped conf; they are
tunable from 0 (bounds include it, searched linearly) and held by default.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from ...errors import ConfigError
from .. import GainSchedule
from .settings import LqrSettings

KNOTS = 5  # the shipped conf's knots per scheduler (4, 8, 12, 20, 25 m/s)
MATRIX_Q = tuple(f"matrix_q_{i}" for i in range(4))
LAT_RATIO = tuple(f"lat_err_ratio_{j}" for j in range(KNOTS))
HEADING_RATIO = tuple(f"heading_err_ratio_{j}" for j in range(KNOTS))
STIFFNESS = ("cf", "cr")
NAMES = MATRIX_Q + LAT_RATIO + HEADING_RATIO + STIFFNESS
HELD_DEFAULT = ("matrix_q_1", "matrix_q_3", LAT_RATIO[0], HEADING_RATIO[0], *STIFFNESS)
# (lower, upper, searched in log space)
BOUNDS: dict[str, tuple[float, float, bool]] = {
    "matrix_q_0": (1e-4, 10.0, True),
    "matrix_q_1": (0.0, 10.0, False),
    "matrix_q_2": (1e-3, 100.0, True),
    "matrix_q_3": (0.0, 10.0, False),
} | {name: (1e-3, 10.0, True) for name in LAT_RATIO + HEADING_RATIO}
BOUNDS |= {name: (1e4, 1e6, True) for name in STIFFNESS}


def conf_field(name: str) -> str:
    """The field path inside ``lat_controller_conf`` that the parameter is."""
    if name in MATRIX_Q:
        return f"matrix_q[{MATRIX_Q.index(name)}]"
    if name in LAT_RATIO:
        return f"lat_err_gain_scheduler.scheduler[{LAT_RATIO.index(name)}].ratio"
    if name in HEADING_RATIO:
        return f"heading_err_gain_scheduler.scheduler[{HEADING_RATIO.index(name)}].ratio"
    if name in STIFFNESS:
        return name
    raise ConfigError(f"not a parameter of apollo_lqr: {name}")


def _checked(settings: LqrSettings) -> None:
    for key in ("lat_err_gain_scheduler", "heading_err_gain_scheduler"):
        knots = len(getattr(settings, key))
        if knots != KNOTS:
            raise ConfigError(
                f"lat_controller_conf: {key} has {knots} entries; apollo_lqr tunes a "
                f"scheduler of {KNOTS} (the shipped conf's), so give it {KNOTS} entries"
            )


def values_of(settings: LqrSettings) -> dict[str, float]:
    """The tuned parameters' values in ``settings``, by name."""
    _checked(settings)
    out = dict(zip(MATRIX_Q, map(float, settings.matrix_q[:4]), strict=True))
    out |= {
        n: float(r) for n, (_, r) in zip(LAT_RATIO, settings.lat_err_gain_scheduler, strict=True)
    }
    out |= {
        n: float(r)
        for n, (_, r) in zip(HEADING_RATIO, settings.heading_err_gain_scheduler, strict=True)
    }
    return out | {"cf": float(settings.cf), "cr": float(settings.cr)}


def with_values(settings: LqrSettings, values: Mapping[str, float]) -> LqrSettings:
    """``settings`` with the named parameters set (the others kept)."""
    unknown = [name for name in values if name not in NAMES]
    if unknown:
        raise ConfigError(f"not a parameter of apollo_lqr: {', '.join(unknown)}")
    merged = values_of(settings) | {k: float(v) for k, v in values.items()}
    lat, heading = settings.lat_err_gain_scheduler, settings.heading_err_gain_scheduler
    return replace(
        settings,
        matrix_q=tuple(merged[n] for n in MATRIX_Q) + tuple(settings.matrix_q[4:]),
        lat_err_gain_scheduler=tuple(
            (speed, merged[n]) for n, (speed, _) in zip(LAT_RATIO, lat, strict=True)
        ),
        heading_err_gain_scheduler=tuple(
            (speed, merged[n]) for n, (speed, _) in zip(HEADING_RATIO, heading, strict=True)
        ),
        cf=merged["cf"],
        cr=merged["cr"],
    )


def ratios(settings: LqrSettings) -> tuple[list[float], list[float]]:
    """The lateral and heading schedulers' ratios in the conf's order."""
    return (
        [r for _, r in settings.lat_err_gain_scheduler],
        [r for _, r in settings.heading_err_gain_scheduler],
    )


def gain_schedules(settings: LqrSettings) -> list[GainSchedule]:
    """The two schedulers as the contract's gain schedules: the conf's knot speeds and the
    ratio parameter at each (the component's ``gain_schedules``)."""
    _checked(settings)
    return [
        GainSchedule(
            "lateral error ratio",
            tuple(float(v) for v, _ in settings.lat_err_gain_scheduler),
            LAT_RATIO,
        ),
        GainSchedule(
            "heading error ratio",
            tuple(float(v) for v, _ in settings.heading_err_gain_scheduler),
            HEADING_RATIO,
        ),
    ]
