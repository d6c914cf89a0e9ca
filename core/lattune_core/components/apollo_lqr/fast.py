"""The compiled run of Apollo's LQR along a drive, and its exact forward sensitivities.

What a run reads that no tuned parameter moves is made once per drive and settings
(:func:`prepare`): the loop's messages (:func:`~.loop.prepare`), the distinct speeds the
controller reads (the held recorded samples) with each tick's row among them, the
model A_d(v) and B_d of each, and the schedulers' curve as weights b_j(v) of their
ratios (:meth:`~.interpolation.Interpolation1D.basis`, knots in the conf's order). A run
then builds diag Q(v) = [q₀ r_lat(v), q₁, q₂ r_head(v), q₃] (r = Σⱼ bⱼ(v) ratioⱼ where
``enable_gain_scheduler``), solves the gains once per distinct speed
(:func:`~.kernels.gains`; with a preview window the compound LQR,
:func:`~.kernels.gains_compound`) and runs the loop (:func:`~.kernels.closed_loop`).
With ``trajectory_transform_to_com_drive`` (and the look-ahead control, as the source
has it) the trajectory points are moved to the centre of mass here, once: lr is no tuned
parameter.

Sensitivities: dK/dQ(i, i) for the Q entries that a tuned parameter moves (at most four
tangents through the iterations, however many scheduler knots are tuned), then by the
chain rule dQ₀₀/dq₀ = r_lat(v), dQ₀₀/d ratioⱼ = q₀ bⱼ(v) (the same for the heading), and
the loop's tangents; the controller's cf and cr move A_d, B_d (one tangent each through
the iterations) and the feed-forward's kv; the plant's dead time and lag enter through
the actuator only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...drive import DriveLog
from ...errors import ConfigError
from ...plants import DynamicBicycle
from . import kernels as kn
from .filters import LeadlagController, MeanFilter, lpf_coefficients
from .interpolation import Interpolation1D
from .loop import LoopInputs, initial_state, percent_per_wheel_rad
from .loop import prepare as prepare_loop
from .settings import LqrSettings
from .tuned import HEADING_RATIO, LAT_RATIO, MATRIX_Q, STIFFNESS, ratios

PLANT_PARAMETERS = ("dead_time", "tau")  # of the actuator, after the controller's


@dataclass(frozen=True, eq=False)
class FastInputs:
    """What a run reads that no tuned controller parameter moves (module docstring); A_d
    and B_d are the settings' (a run with other cf, cr rebuilds them)."""

    settings: LqrSettings
    loop: LoopInputs
    speeds: np.ndarray  # (U,) distinct speeds the controller reads
    speed_index: np.ndarray  # (M−1,) each tick's row in ``speeds``
    ad: np.ndarray  # (U, 4, 4)
    bd: np.ndarray  # (4,)
    lat_basis: np.ndarray  # (U, K_lat), knots in the conf's order
    heading_basis: np.ndarray  # (U, K_heading)
    base: np.ndarray  # (M−1, 3) the path's x, y, θ at the car's s
    path: np.ndarray  # (N, 5) trajectory points' x, y, θ, κ, v


def prepare(drive: DriveLog, settings: LqrSettings) -> FastInputs:
    """The drive's weight-independent data for ``settings`` (module docstring)."""
    if settings.enable_navigation_mode_error_filter:
        MeanFilter(settings.mean_filter_window_size)  # its window checked as the reference's
    loop = prepare_loop(drive, settings.ts)
    px, py = loop.px, loop.py
    if settings.trajectory_transform_to_com_drive and settings.enable_look_ahead_back_control:
        # TrajectoryTransformToCOM: each point lr along its heading (lr is not tuned)
        px = settings.lr * np.cos(loop.ptheta) + px
        py = settings.lr * np.sin(loop.ptheta) + py
    speeds, index = np.unique(loop.v_ctrl, return_inverse=True)
    ad, bd = model(settings, speeds)
    return FastInputs(
        settings=settings,
        loop=loop,
        speeds=speeds,
        speed_index=index.astype(np.int64),
        ad=ad,
        bd=bd,
        lat_basis=_basis(settings.lat_err_gain_scheduler, speeds),
        heading_basis=_basis(settings.heading_err_gain_scheduler, speeds),
        base=np.ascontiguousarray(np.column_stack([loop.base_x, loop.base_y, loop.base_theta])),
        path=np.ascontiguousarray(np.column_stack([px, py, loop.ptheta, loop.pkappa, loop.pv])),
    )


def _continuous(settings: LqrSettings, speeds: np.ndarray, cf: float, cr: float) -> np.ndarray:
    """A(v) per speed (U×4×4) of ``_forward_model`` and ``UpdateMatrix`` for cf, cr (the
    derivative by cf is A(1, 0) − A(0, 0): A is linear in the stiffnesses)."""
    s = settings
    m, lf, lr, iz = s.mass, s.lf, s.lr, s.iz
    v = np.maximum(speeds, s.minimum_speed_protection)
    a = np.zeros((len(speeds), 4, 4))
    a[:, 0, 1] = 1.0
    a[:, 1, 2] = (cf + cr) / m
    a[:, 2, 3] = 1.0
    a[:, 3, 2] = (lf * cf - lr * cr) / iz
    a[:, 1, 1] = -(cf + cr) / m / v
    a[:, 1, 3] = (lr * cr - lf * cf) / m / v
    a[:, 3, 1] = (lr * cr - lf * cf) / iz / v
    a[:, 3, 3] = -1.0 * (lf * lf * cf + lr * lr * cr) / iz / v
    return a


def model(settings: LqrSettings, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A_d = (I − ts/2 A)⁻¹ (I + ts/2 A) per speed and B_d = B ts, as ``UpdateMatrix``."""
    s = settings
    a = _continuous(s, speeds, s.cf, s.cr)
    eye = np.eye(4)
    ad = np.linalg.inv(eye - s.ts * 0.5 * a) @ (eye + s.ts * 0.5 * a)
    bd = np.array([0.0, s.cf / s.mass, 0.0, s.lf * s.cf / s.iz]) * s.ts
    return np.ascontiguousarray(ad), bd


def model_tangents(
    settings: LqrSettings, speeds: np.ndarray, ad: np.ndarray, names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """dA_d (U×M×4×4) and dB_d (M×4) by each of ``names`` (cf, cr): with M = I − ts/2 A,
    dA_d = M⁻¹ (ts/2 dA)(I + A_d)."""
    s = settings
    dad = np.empty((len(speeds), len(names), 4, 4))
    dbd = np.zeros((len(names), 4))
    if not names:
        return dad, dbd
    half = s.ts * 0.5
    inverse = np.linalg.inv(np.eye(4) - half * _continuous(s, speeds, s.cf, s.cr))
    for t, name in enumerate(names):
        da = _continuous(s, speeds, 1.0, 0.0) if name == "cf" else _continuous(s, speeds, 0.0, 1.0)
        da[:, 0, 1] = da[:, 2, 3] = 0.0  # the constant entries
        dad[:, t] = inverse @ (half * da) @ (np.eye(4) + ad)
        if name == "cf":
            dbd[t] = np.array([0.0, 1.0 / s.mass, 0.0, s.lf / s.iz]) * s.ts
    return dad, dbd


def _basis(scheduler: Sequence[tuple[float, float]], speeds: np.ndarray) -> np.ndarray:
    """bⱼ(|v|) for the scheduler's knots in the conf's order (the curve sorts them)."""
    curve = Interpolation1D(scheduler)
    sorted_basis = curve.basis(np.abs(speeds))
    order = np.argsort([speed for speed, _ in scheduler], kind="stable")
    out = np.empty_like(sorted_basis)
    out[:, order] = sorted_basis
    return out


def q_diagonal(inputs: FastInputs, tuned: LqrSettings) -> np.ndarray:
    """diag Q(v) per distinct speed (U×4) for the tuned settings, as ``_solve`` builds it."""
    q = np.tile(np.asarray(tuned.matrix_q, dtype=float), (len(inputs.speeds), 1))
    if inputs.settings.enable_gain_scheduler:
        lat, heading = ratios(tuned)
        q[:, 0] *= inputs.lat_basis @ np.asarray(lat)
        q[:, 2] *= inputs.heading_basis @ np.asarray(heading)
    return q


def _config(inputs: FastInputs, tuned: LqrSettings, plant: DynamicBicycle, delta0: float):
    s = tuned
    vehicle = s.vehicle
    den, num = lpf_coefficients(s.ts, s.cutoff_freq)
    leadlag = LeadlagController(
        s.leadlag_alpha, s.leadlag_beta, s.leadlag_tau, s.leadlag_innerstate_saturation_level, s.ts
    )
    lag = plant.dead_time / s.ts
    steps = math.floor(lag + 1e-9)
    cfg = np.zeros(kn.N_CFG)
    kv = (
        s.lr * s.mass / 2 / s.cf / vehicle.wheel_base
        - s.lf * s.mass / 2 / s.cr / vehicle.wheel_base
    )
    rate = (
        vehicle.max_steer_angle_rate * s.ts * 180 / math.pi
        / vehicle.steer_single_direction_max_degree * 100
        if s.enable_maximum_steer_rate_limit
        else 100.0
    )  # fmt: skip
    values = {
        kn.C_TS: s.ts,
        kn.C_COM_SHIFT: s.lr if s.state_transform_to_com_drive else 0.0,
        kn.C_LOOKAHEAD_LOW: s.lookahead_station,
        kn.C_LOOKAHEAD_HIGH: s.lookahead_station_high_speed,
        kn.C_LOW_BOUND: s.switch_speed,
        kn.C_LOW_WINDOW: s.switch_speed_window,
        kn.C_FORWARD_ONLY: float(s.query_forward_time_point_only),
        kn.C_LOOK_AHEAD_BACK: float(s.enable_look_ahead_back_control),
        kn.C_STEER_RATIO: vehicle.steer_ratio,
        kn.C_MAX_DEGREE: vehicle.steer_single_direction_max_degree,
        kn.C_WHEELBASE: vehicle.wheel_base,
        kn.C_KV: kv,
        kn.C_LF: s.lf,
        kn.C_LR: s.lr,
        kn.C_MASS: s.mass,
        kn.C_CR: s.cr,
        kn.C_LEADLAG: float(s.enable_reverse_leadlag_compensation),
        kn.C_LL_KN1: leadlag.kn1,
        kn.C_LL_KN0: leadlag.kn0,
        kn.C_LL_KD1: leadlag.kd1,
        kn.C_LL_KD0: leadlag.kd0,
        kn.C_LL_SAT: leadlag.saturation_high,
        kn.C_LL_UNITY: float(not leadlag.enabled),
        kn.C_AUGMENT_HIGH: float(s.enable_feedback_augment_on_high_speed),
        kn.C_STEER_LIMIT: float(s.set_steer_limit),
        kn.C_MAX_LAT_ACC: s.max_lateral_acceleration,
        kn.C_RATE_DIFF: rate,
        kn.C_LOCK_SPEED: s.lock_steer_speed,
        kn.C_DEN0: den[0],
        kn.C_DEN1: den[1],
        kn.C_DEN2: den[2],
        kn.C_NUM0: num[0],
        kn.C_NUM1: num[1],
        kn.C_NUM2: num[2],
        kn.C_LAG_STEPS: float(steps),
        kn.C_LAG_ALPHA: max(lag - steps, 0.0),
        kn.C_DECAY: math.exp(-s.ts / plant.tau) if plant.tau > 0 else 0.0,
        kn.C_MAX_STEER: plant.max_steer,
        kn.C_PLANT_MASS: plant.mass,
        kn.C_PLANT_IZ: plant.iz,
        kn.C_PLANT_LF: plant.lf,
        kn.C_PLANT_LR: plant.lr,
        kn.C_PLANT_CF: plant.cf,
        kn.C_PLANT_CR: plant.cr,
        kn.C_PLANT_MIN_SPEED: plant.min_speed,
        kn.C_PLANT_TAU: plant.tau,
        kn.C_SCALE: percent_per_wheel_rad(s),
        kn.C_DELTA0: delta0,
        kn.C_ERROR_FILTER: float(s.enable_navigation_mode_error_filter),
        kn.C_FILTER_WINDOW: float(s.mean_filter_window_size),
    }
    for slot, value in values.items():
        cfg[slot] = value
    return cfg


@dataclass(frozen=True, eq=False)
class FastRun:
    """A run on the control grid: [d, ψ, v_y, r, δ] per tick, the gains and their counts,
    and where asked the tangents d[d, ψ, v_y, r, δ]/dp (M×5×P)."""

    grid: np.ndarray
    gains: np.ndarray  # (U, 4)
    iterations: np.ndarray  # (U,)
    tangent: np.ndarray


def run(
    drive: DriveLog,
    inputs: FastInputs,
    tuned: LqrSettings,
    plant: DynamicBicycle,
    names: Sequence[str] = (),
) -> FastRun:
    """One closed-loop run with the tuned settings (``inputs.settings`` but for the tuned
    parameters, :mod:`.tuned`); with ``names`` (tuned parameters and
    :data:`PLANT_PARAMETERS`) also their tangents."""
    s = inputs.settings
    columns = _columns(names, inputs, tuned)
    q = q_diagonal(inputs, tuned)
    # the Q entries a tuned parameter moves, each one tangent through the iterations
    dirs = np.array(sorted({entry for entry, _ in columns.values() if entry >= 0}), dtype=np.int64)
    stiffness = [name for name in names if name in STIFFNESS]
    if (tuned.cf, tuned.cr) == (s.cf, s.cr):
        ad, bd = inputs.ad, inputs.bd
    else:
        ad, bd = model(tuned, inputs.speeds)
    dad, dbd = model_tangents(tuned, inputs.speeds, ad, stiffness)
    k, dk_dq, dk_model, iterations = _gains(s, ad, bd, q, dirs, dad, dbd)
    n_u = len(inputs.speeds)
    dkv, dinv_cr = np.zeros(len(names)), np.zeros(len(names))
    wb = s.vehicle.wheel_base
    source = np.full(len(names), kn.NO_GAIN, dtype=np.int64)
    chains = np.zeros((len(names), n_u))
    for p, (entry, chain) in columns.items():
        if entry >= 0:
            source[p] = int(np.flatnonzero(dirs == entry)[0])
            chains[p] = chain
        elif names[p] in STIFFNESS:
            source[p] = -1 - stiffness.index(names[p])
            if names[p] == "cf":  # kv = lr m / (2 cf L) − lf m / (2 cr L)
                dkv[p] = -s.lr * s.mass / 2 / wb / (tuned.cf * tuned.cf)
            else:
                dkv[p] = s.lf * s.mass / 2 / wb / (tuned.cr * tuned.cr)
                dinv_cr[p] = -1.0 / (tuned.cr * tuned.cr)
    loop = inputs.loop
    m = len(loop.ticks)
    grid = np.empty((m, 5))
    tangent = np.empty((m, 5, len(names)))
    xi0, delta0 = initial_state(drive, plant)
    known = list(names)
    kn.closed_loop(
        _config(inputs, tuned, plant, delta0),
        inputs.base,
        loop.v_ctrl,
        loop.v_mid,
        loop.theta_mid,
        inputs.path,
        loop.ptick,
        loop.lo,
        loop.hi,
        inputs.speed_index,
        k,
        dk_dq,
        dk_model,
        source,
        chains,
        dkv,
        dinv_cr,
        xi0,
        grid,
        tangent,
        known.index("dead_time") if "dead_time" in known else -1,
        known.index("tau") if "tau" in known else -1,
    )
    return FastRun(grid, k, iterations, tangent)


def _gains(
    s: LqrSettings,
    ad: np.ndarray,
    bd: np.ndarray,
    q: np.ndarray,
    dirs: np.ndarray,
    dad: np.ndarray,
    dbd: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """K per distinct speed (U×4), dK by the Q entries ``dirs`` (U×4×T) and along the
    model (U×4×M), the iteration counts. With a preview window the LQR is the compound
    one of ``UpdateMatrixCompound`` (n = 4 + preview_window): A_c = [[A_d, 0], [0, S]], S
    the shift of the preview states, B_c = [B_d; 0 … 0, 1], Q_c = diag(Q(v), matrix_q[4:]);
    the preview states are 0 (each preview point is its own nearest point), so only K's
    first four entries act on the car."""
    n_u, size = len(ad), 4 + s.preview_window
    k = np.empty((n_u, size))
    dk_dq = np.empty((n_u, size, len(dirs)))
    dk_model = np.empty((n_u, size, len(dbd)))
    iterations = np.empty(n_u, dtype=np.int64)
    args = (1.0, s.eps, s.max_iteration, dirs)
    if s.preview_window == 0:
        kn.gains(ad, bd, q, *args, dad, dbd, k, dk_dq, dk_model, iterations)
        return k, dk_dq, dk_model, iterations
    ad_c = np.zeros((n_u, size, size))
    ad_c[:, :4, :4] = ad
    for i in range(s.preview_window - 1):
        ad_c[:, 4 + i, 5 + i] = 1.0
    bd_c = np.concatenate([bd, np.zeros(s.preview_window)])
    bd_c[-1] = 1.0
    dad_c = np.zeros((n_u, len(dbd), size, size))
    dad_c[:, :, :4, :4] = dad
    dbd_c = np.zeros((len(dbd), size))
    dbd_c[:, :4] = dbd
    kn.gains_compound(
        ad_c, bd_c, np.ascontiguousarray(q), *args, dad_c, dbd_c, k, dk_dq, dk_model, iterations
    )
    first = np.s_[:, :4]
    return (
        np.ascontiguousarray(k[first]),
        np.ascontiguousarray(dk_dq[first]),
        np.ascontiguousarray(dk_model[first]),
        iterations,
    )


def _columns(
    names: Sequence[str], inputs: FastInputs, tuned: LqrSettings
) -> dict[int, tuple[int, np.ndarray | None]]:
    """Per asked column: the Q entry it moves (−1: none) and dQ/dp per distinct speed."""
    scheduled = inputs.settings.enable_gain_scheduler
    lat, heading = ratios(tuned)
    curves = {0: inputs.lat_basis @ np.asarray(lat), 2: inputs.heading_basis @ np.asarray(heading)}
    ones = np.ones(len(inputs.speeds))
    out: dict[int, tuple[int, np.ndarray | None]] = {}
    for p, name in enumerate(names):
        if name in PLANT_PARAMETERS or name in STIFFNESS:
            out[p] = (-1, None)
        elif name in MATRIX_Q:
            i = MATRIX_Q.index(name)
            out[p] = (i, curves[i] if scheduled and i in curves else ones)
        elif name in LAT_RATIO + HEADING_RATIO:
            i = 0 if name in LAT_RATIO else 2
            j = (LAT_RATIO if i == 0 else HEADING_RATIO).index(name)
            basis = inputs.lat_basis if i == 0 else inputs.heading_basis
            out[p] = (i, tuned.matrix_q[i] * basis[:, j]) if scheduled else (-1, None)
        else:
            raise ConfigError(f"not a parameter of apollo_lqr nor of its plant: {name}")
    return out


def at_samples(drive: DriveLog, inputs: FastInputs, result: FastRun) -> np.ndarray:
    """[d, ψ, κ, steering %] at the recorded samples (n×4), as :func:`~.loop.at_samples`."""
    ticks, floor = inputs.loop.ticks, inputs.settings.minimum_speed_protection
    kappa = result.grid[:, 3] / np.maximum(inputs.loop.v_now, floor)
    scale = percent_per_wheel_rad(inputs.settings)
    grid = np.column_stack([result.grid[:, 0], result.grid[:, 1], kappa, result.grid[:, 4] * scale])
    return np.column_stack([np.interp(drive.t, ticks, grid[:, c]) for c in range(4)])


def sensitivities_at_samples(drive: DriveLog, inputs: FastInputs, result: FastRun) -> np.ndarray:
    """d[d, ψ, κ, steering %]/dp at the recorded samples (n×4×P): the control grid's
    tangents interpolated linearly, as the states are (one pass for every column)."""
    ticks, floor = inputs.loop.ticks, inputs.settings.minimum_speed_protection
    right = np.clip(np.searchsorted(ticks, drive.t, side="right"), 1, len(ticks) - 1)
    left = right - 1
    w = ((drive.t - ticks[left]) / (ticks[right] - ticks[left]))[:, None]
    tangent = result.tangent
    speed = np.maximum(inputs.loop.v_now, floor)
    out = np.empty((drive.n_samples, 4, tangent.shape[2]))
    for c, (row, divide) in enumerate(((0, False), (1, False), (3, True), (4, False))):
        low, high = tangent[left, row], tangent[right, row]
        if divide:  # κ = r / v per tick
            low, high = low / speed[left, None], high / speed[right, None]
        out[:, c] = low + w * (high - low)
    out[:, 3] *= percent_per_wheel_rad(inputs.settings)
    return out
