"""Compiled closed loop of Autoware's lateral MPC: a Riccati solve and forward sensitivities.

Autoware condenses the MPC into a dense N×N QP, ½ Uᵀ H U + fᵀ U, and solves it with a
Cholesky factorisation (``unconstraint_fast``), O(N³) a step. Unconstrained, it is an
LQ problem once the previous input and the one before it join the state,
z_i = [lat_err, yaw_err, steer, u_{i−1}, u_{i−2}]: the steer-rate, steer-acceleration
and lateral-jerk terms are then stage costs of (z_i, u_i), the ``ctrl_period`` first-step
terms and ``addSteerWeightF``'s prev/pprev terms cross terms of stage 0 and 1 with
z_0 = [x0_delayed, prev, pprev]. The backward Riccati recursion eliminates u_{N−1}, …, u_0
in turn; it is the same elimination as the dense one, so u_0 = K_0 z_0 + k_0 is the QP's
answer and det H is the product of its pivots (the ``|det H| < 1e-9`` refusal is kept).
O(N) with 5×5 matrices a step.

Every weight enters the stage costs linearly, so dU/dp solves the same LQ with the
linear terms M_i^p w̄_i + m_i^p (w̄ the optimal trajectory, M^p, m^p the weight's own
stage cost): one more backward pass of vectors per weight, no new factorisation. With
du_0/dz_0 = K_0 this gives the exact forward sensitivities of the closed loop through
the solve, the clamp, the low-pass filter, the delay buffer and the plant; and with respect
to the plant's dead time and τ (through the actuator only).

What is simulated is :func:`~.autoware_mpc.reference_run`'s loop (same prepared
reference, same plant); the tests hold the two to 1e-9. Only ``unconstraint_fast``:
the ``osqp`` solver stays in the NumPy reference.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np

from ...drive import DriveLog
from ...errors import ConfigError
from .port import (
    PARAMETER_NAMES,
    Butterworth2dFilter,
    DelayLagPlant,
    MpcSettings,
    PreparedReference,
    initial_steer,
    prepare_reference,
    weight_vector,
)

_LOW = 8  # offset of the low-curvature weights in PARAMETER_NAMES
_TERMINAL_LAT, _TERMINAL_HEADING = 16, 17
# cfg slots (one float array keeps the compiled signatures short)
(
    C_WHEELBASE,
    C_STEER_LIM,
    C_STEER_TAU,
    C_ZERO_FF,
    C_LOW_THRESH,
    C_PERIOD,
    C_B0,
    C_B1,
    C_B2,
    C_A1,
    C_A2,
    C_LAG_STEPS,
    C_LAG_ALPHA,
    C_LAG_DECAY,
    C_RATE_STEP,
    C_PLANT_WHEELBASE,
    C_MAX_STEER,
    C_PLANT_TAU,
) = range(18)
# node slots (the node's logic around the MPC, :mod:`.node`)
N_OFFSET_ON, N_VEL_THR, N_STEER_THR, N_AVERAGE, N_LIMIT, N_CONVERGED, N_KEEP, N_BIAS = range(8)
# The plant's parameters after the weights in a sensitivity request.
PLANT_PARAMETER_NAMES = ("dead_time", "tau")
_DEAD_TIME, _TAU = 18, 19


@nb.njit(cache=True)
def _discrete(v, curvature, dt, wheelbase, steer_lim, tau, ad, bd, wd):
    """calculateDiscreteMatrix with (I − dt/2 A)⁻¹ in closed form (it is upper triangular)."""
    lk = wheelbase * curvature
    delta_r = math.atan(lk)
    if abs(delta_r) >= steer_lim:
        delta_r = steer_lim * (1.0 if delta_r > 0 else (-1.0 if delta_r < 0 else 0.0))
        tan_r = math.tan(delta_r)
        csq = 1.0 / (math.cos(delta_r) * math.cos(delta_r))
    else:  # tan(atan(x)) = x and 1/cos²(atan(x)) = 1 + x², to the last bit or two
        tan_r = lk
        csq = 1.0 + lk * lk
    if abs(v) < 1e-4:
        v = 1e-4 * (1.0 if v >= 0 else -1.0)
    a01 = v
    a12 = v / wheelbase * csq
    a22 = -1.0 / tau
    w1 = -v * curvature + v / wheelbase * (tan_r - delta_r * csq)
    h = 0.5 * dt
    c = 1.0 - h * a22
    # inv = [[1, h a01, h² a01 a12 / c], [0, 1, h a12 / c], [0, 0, 1 / c]]
    i01 = h * a01
    i02 = h * a01 * h * a12 / c
    i12 = h * a12 / c
    i22 = 1.0 / c
    # ad = inv @ (I + h A), I + h A = [[1, h a01, 0], [0, 1, h a12], [0, 0, 1 + h a22]]
    p22 = 1.0 + h * a22
    ad[0, 0] = 1.0
    ad[0, 1] = h * a01 + i01
    ad[0, 2] = i01 * h * a12 + i02 * p22
    ad[1, 0] = 0.0
    ad[1, 1] = 1.0
    ad[1, 2] = h * a12 + i12 * p22
    ad[2, 0] = 0.0
    ad[2, 1] = 0.0
    ad[2, 2] = i22 * p22
    b2 = dt / tau
    bd[0] = i02 * b2
    bd[1] = i12 * b2
    bd[2] = i22 * b2
    wd[0] = i01 * w1 * dt
    wd[1] = w1 * dt
    wd[2] = 0.0


@nb.njit(cache=True)
def _feed_forward(n, smooth_k, wheelbase, zero_ff, ur):
    for i in range(n):
        u = math.atan(wheelbase * smooth_k[i])
        ur[i] = 0.0 if abs(u) < zero_ff else u


@nb.njit(cache=True)
def _stage(i, dt, cp, vx, kk, ur, thresh, wv, mm, mv):
    """Add stage i's cost in w = [lat, yaw, steer, u_{i−1}, u_{i−2}, u_i] (linear in wv).

    Each term is ½ q (a·w + c)², a a difference of inputs: written out, slot by slot.
    """
    inv_dt2 = 1.0 / (dt * dt)
    if i >= 1:
        vv = vx[i - 1] * vx[i - 1]
        b = _LOW if abs(kk[i - 1]) < thresh else 0
        mm[0, 0] += wv[b + 0]  # Q of x_i (generateMPCMatrix's step i − 1)
        mm[1, 1] += wv[b + 1] + vv * wv[b + 2]
        q = vv * wv[b + 5] * inv_dt2  # lateral jerk on u_i − u_{i−1}
        mm[5, 5] += q
        mm[3, 3] += q
        mm[3, 5] -= q
        mm[5, 3] -= q
    vv = vx[i] * vx[i]
    b = _LOW if abs(kk[i]) < thresh else 0
    r = wv[b + 3] + vv * wv[b + 4]  # R on u_i − uref_i
    mm[5, 5] += r
    mv[5] -= r * ur[i]
    sr = wv[6]
    sa = wv[7]
    if i == 0:
        # addSteerWeightR's ctrl_period terms on u_0 − uref_0, and addSteerWeightF's
        first = sr / (cp * cp) + sa / cp**4
        mm[5, 5] += first
        mv[5] -= first * ur[0]
        mv[5] -= sr * inv_dt2  # -2 steer_rate / DT² · 0.5, as written (no previous input)
        cross_prev = sa * (-1.0 / cp**4 - 1.0 / (dt**3 * cp) - inv_dt2 / (cp * cp))
        mm[5, 3] += cross_prev
        mm[3, 5] += cross_prev
        cross_pprev = sa * 0.5 / cp**4
        mm[5, 4] += cross_pprev
        mm[4, 5] += cross_pprev
        return
    # steer rate on (u_i − uref_i) − (u_{i−1} − uref_{i−1})
    q = sr * inv_dt2
    c = -(ur[i] - ur[i - 1])
    mm[5, 5] += q
    mm[3, 3] += q
    mm[3, 5] -= q
    mm[5, 3] -= q
    mv[5] += q * c
    mv[3] -= q * c
    q = sa * inv_dt2 * inv_dt2
    if i == 1:
        # steer acceleration of step 1: (e_1 − (1 + DT/ctrl_period) e_0) / DT², e = u − uref
        a = 1.0 + dt / cp
        c = -(ur[1] - a * ur[0])
        mm[5, 5] += q
        mm[3, 3] += q * a * a
        mm[3, 5] -= q * a
        mm[5, 3] -= q * a
        mv[5] += q * c
        mv[3] -= q * a * c
        cross = sa / (dt**3 * cp)  # addSteerWeightF's prev term on u_1
        mm[5, 4] += cross
        mm[4, 5] += cross
        return
    # steer acceleration: e_{i−2} − 2 e_{i−1} + e_i
    c = -(ur[i - 2] - 2.0 * ur[i - 1] + ur[i])
    mm[4, 4] += q
    mm[3, 3] += 4.0 * q
    mm[5, 5] += q
    mm[3, 4] -= 2.0 * q
    mm[4, 3] -= 2.0 * q
    mm[4, 5] += q
    mm[5, 4] += q
    mm[3, 5] -= 2.0 * q
    mm[5, 3] -= 2.0 * q
    mv[4] += q * c
    mv[3] -= 2.0 * q * c
    mv[5] += q * c


@nb.njit(cache=True)
def _terminal(n, vx, kk, thresh, wv, pm):
    b = _LOW if abs(kk[n - 1]) < thresh else 0
    pm[0, 0] += wv[_TERMINAL_LAT]
    pm[1, 1] += wv[_TERMINAL_HEADING] + vx[n - 1] * vx[n - 1] * wv[b + 2]


@nb.njit(cache=True)
def _times_t(ad, bd, pm, pt):
    """P T (5×6) for T = [[Ad, 0, 0, Bd], [0, 0, 0, 0, 0, 1], [0, 0, 0, 1, 0, 0]]."""
    for r in range(5):
        for c in range(3):
            pt[r, c] = pm[r, 0] * ad[0, c] + pm[r, 1] * ad[1, c] + pm[r, 2] * ad[2, c]
        pt[r, 3] = pm[r, 4]
        pt[r, 4] = 0.0
        pt[r, 5] = pm[r, 0] * bd[0] + pm[r, 1] * bd[1] + pm[r, 2] * bd[2] + pm[r, 3]


@nb.njit(cache=True)
def _t_times(ad, bd, g, out):
    """Tᵀ g for a 5-vector g (the same T)."""
    for c in range(3):
        out[c] = ad[0, c] * g[0] + ad[1, c] * g[1] + ad[2, c] * g[2]
    out[3] = g[4]
    out[4] = 0.0
    out[5] = bd[0] * g[0] + bd[1] * g[1] + bd[2] * g[2] + g[3]


@nb.njit(cache=True)
def _step_t(ad, bd, wd, w, out):
    """z_{i+1} = T w + [Wd; 0; 0]."""
    for r in range(3):
        out[r] = ad[r, 0] * w[0] + ad[r, 1] * w[1] + ad[r, 2] * w[2] + bd[r] * w[5] + wd[r]
    out[3] = w[5]
    out[4] = w[3]


@nb.njit(cache=True)
def riccati(z0, dt, vx, kk, sk, wv, cfg, ur, ad_all, bd_all, wd_all, gains, quz_all, quu_all, work):
    """u_0 of the unconstrained MPC from z0 = [x0_delayed, prev, pprev], and log det H.

    ``kk`` is the horizon's curvature (the model), ``sk`` its smooth_k (the feed-forward).

    Keeps each stage's model (``ad_all`` …), gains and pivots for :func:`weight_sensitivity`.
    ``work`` is scratch space (at least 6×6 + 6×5 + 5×5 + 6 + 5 + 5 floats).
    """
    n = vx.shape[0]
    wheelbase, steer_lim, tau = cfg[C_WHEELBASE], cfg[C_STEER_LIM], cfg[C_STEER_TAU]
    cp, thresh = cfg[C_PERIOD], cfg[C_LOW_THRESH]
    _feed_forward(n, sk, wheelbase, cfg[C_ZERO_FF], ur)
    mm = work[:36].reshape(6, 6)
    pt = work[36:66].reshape(5, 6)
    pm = work[66:91].reshape(5, 5)
    mv = work[91:97]
    pv = work[97:102]
    g = work[102:107]
    pm[:, :] = 0.0
    pv[:] = 0.0
    _terminal(n, vx, kk, thresh, wv, pm)
    logdet = 0.0
    for i in range(n - 1, -1, -1):
        ad, bd, wd = ad_all[i], bd_all[i], wd_all[i]
        _discrete(vx[i], kk[i], dt, wheelbase, steer_lim, tau, ad, bd, wd)
        # Tᵀ P T (upper triangle, mirrored) and Tᵀ (P h + p), then the stage's own cost
        _times_t(ad, bd, pm, pt)
        for r in range(6):
            for c in range(r, 6):
                if r < 3:
                    acc = ad[0, r] * pt[0, c] + ad[1, r] * pt[1, c] + ad[2, r] * pt[2, c]
                elif r == 3:
                    acc = pt[4, c]
                elif r == 4:
                    acc = 0.0  # T's column 4 is zero
                else:
                    acc = bd[0] * pt[0, c] + bd[1] * pt[1, c] + bd[2] * pt[2, c] + pt[3, c]
                mm[r, c] = acc
                mm[c, r] = acc
        for q in range(5):
            g[q] = pv[q] + pm[q, 0] * wd[0] + pm[q, 1] * wd[1] + pm[q, 2] * wd[2]
        _t_times(ad, bd, g, mv)
        _stage(i, dt, cp, vx, kk, ur, thresh, wv, mm, mv)
        quu = mm[5, 5]
        if not quu > 0.0:
            return np.nan, -np.inf
        logdet += math.log(quu)
        quu_all[i] = quu
        inv = 1.0 / quu
        for c in range(5):
            quz_all[i, c] = mm[5, c]
            gains[i, c] = -mm[5, c] * inv
        gains[i, 5] = -mv[5] * inv
        for r in range(5):
            scaled = mm[5, r] * inv
            for c in range(r, 5):
                value = mm[r, c] - scaled * mm[5, c]
                pm[r, c] = value
                pm[c, r] = value
            pv[r] = mv[r] - scaled * mv[5]
    u0 = gains[0, 5]
    for c in range(5):
        u0 += gains[0, c] * z0[c]
    return u0, logdet


@nb.njit(cache=True)
def weight_sensitivity(
    z0, dt, vx, kk, cfg, ur, ad_all, bd_all, wd_all, gains, quz_all, quu_all, params, out, work
):
    """du_0/dw for the weights ``params`` (indices into PARAMETER_NAMES) after :func:`riccati`.

    ``work`` is scratch space (at least n×6 + 107 floats).
    """
    n = vx.shape[0]
    cp, thresh = cfg[C_PERIOD], cfg[C_LOW_THRESH]
    wbar = work[: 6 * n].reshape(n, 6)  # the optimal trajectory w̄_i = [z_i; u_i]
    rest = work[6 * n :]
    mm = rest[:36].reshape(6, 6)
    pm = rest[36:61].reshape(5, 5)
    mv = rest[61:67]
    pv = rest[67:72]
    lin = rest[72:78]
    z = rest[78:83]
    unit = rest[83:101]
    z[:] = z0
    for i in range(n):
        u = gains[i, 5]
        for c in range(5):
            u += gains[i, c] * z[c]
            wbar[i, c] = z[c]
        wbar[i, 5] = u
        _step_t(ad_all[i], bd_all[i], wd_all[i], wbar[i], z)
    for j in range(params.shape[0]):
        if params[j] >= _DEAD_TIME:
            out[j] = 0.0  # a plant parameter: the controller does not see it
            continue
        unit[:] = 0.0
        unit[params[j]] = 1.0
        pm[:, :] = 0.0
        _terminal(n, vx, kk, thresh, unit, pm)
        for r in range(5):
            pv[r] = pm[r, 0] * z[0] + pm[r, 1] * z[1] + pm[r, 2] * z[2]
        for i in range(n - 1, -1, -1):
            mm[:, :] = 0.0
            mv[:] = 0.0
            _stage(i, dt, cp, vx, kk, ur, thresh, unit, mm, mv)
            _t_times(ad_all[i], bd_all[i], pv, lin)
            for r in range(6):
                acc = mv[r]
                for c in range(6):
                    acc += mm[r, c] * wbar[i, c]
                lin[r] += acc
            k = -lin[5] / quu_all[i]
            for r in range(5):
                pv[r] = lin[r] + quz_all[i, r] * k
            if i == 0:
                out[j] = k


@dataclass(frozen=True, eq=False)
class KernelInputs:
    """The prepared reference and the settings as the compiled loop reads them."""

    ref: PreparedReference
    cfg: np.ndarray
    node: np.ndarray  # the N_ slots
    start: np.ndarray  # d0, θ0, δ0
    delay_steps: int


def kernel_inputs(
    drive: DriveLog,
    settings: MpcSettings,
    plant: DelayLagPlant,
    ref: PreparedReference | None = None,
) -> KernelInputs:
    """Everything weight-independent the kernel needs (computed once per drive and settings;
    ``ref``: the drive's prepared reference for ``settings``, when already made)."""
    if settings.qp_solver_type != "unconstraint_fast":
        raise ConfigError(
            "the compiled Autoware MPC (the fast backend) solves qp_solver_type "
            "unconstraint_fast only: run osqp on the NumPy reference (--backend reference, "
            "about 6 ms a control step) or set qp_solver_type: unconstraint_fast"
        )
    lpf = Butterworth2dFilter(settings.ctrl_period, settings.steering_lpf_cutoff_hz)
    lag = plant.dead_time / settings.ctrl_period
    steps = math.floor(lag + 1e-9)
    cfg = np.array(
        [
            settings.wheelbase,
            settings.steer_lim,
            settings.steer_tau,
            math.radians(settings.zero_ff_steer_deg),
            settings.low_curvature_thresh_curvature,
            settings.ctrl_period,
            lpf.b0,
            lpf.b1,
            lpf.b2,
            lpf.a1,
            lpf.a2,
            float(steps),
            max(lag - steps, 0.0),
            math.exp(-settings.ctrl_period / plant.tau),
            -1.0 if plant.rate_limit is None else plant.rate_limit * settings.ctrl_period,
            plant.wheelbase,
            plant.max_steer,
            plant.tau,
        ]
    )
    node = settings.node
    node_cfg = np.array(
        [
            float(node.offset_removal),
            node.offset_vel_threshold,
            node.offset_steer_threshold,
            float(node.offset_average_num),
            node.offset_limit,
            node.converged_steer_rad,
            float(node.keep_steer_control_until_converged),
            plant.steer_bias,
        ]
    )
    start = np.array([drive.d[0], drive.theta[0], initial_steer(drive, plant)])
    ref = prepare_reference(drive, settings) if ref is None else ref
    return KernelInputs(ref, cfg, node_cfg, start, settings.delay_steps)


@nb.njit(cache=True, nogil=True)  # threads run drives at once
def _closed_loop(
    dt,
    vx,
    kk,
    sk,
    dv,
    dk,
    th_now,
    lat_c,
    lat_e,
    v_now,
    v_mid,
    th_mid,
    stops,
    cfg,
    node,
    start,
    wv,
    nd,
    params,
    grid,
    tangent,
):
    """The loop of reference_run; with ``params`` non-empty also d(grid)/dw into ``tangent``.

    ``node``: the node's logic around the MPC (:mod:`.node`, the N_ slots): the
    offset removal, its thresholds, average_num and limit, converged_steer_rad, keeping
    the steering until converged, and the plant's steering-report bias. The offset and its
    tangents are the store's means, its sums kept running (Autoware re-adds the store in
    order at each update, 1000 values; the two agree to rounding, and this is O(1)).
    """
    m_ticks = dt.shape[0]
    n = vx.shape[1]
    n_p = params.shape[0]
    cp = cfg[C_PERIOD]
    steer_lim = cfg[C_STEER_LIM]
    b0, b1, b2, a1, a2 = cfg[C_B0], cfg[C_B1], cfg[C_B2], cfg[C_A1], cfg[C_A2]
    lag_steps = int(cfg[C_LAG_STEPS])
    alpha, decay, rate_step = cfg[C_LAG_ALPHA], cfg[C_LAG_DECAY], cfg[C_RATE_STEP]
    plant_l, max_steer = cfg[C_PLANT_WHEELBASE], cfg[C_MAX_STEER]
    steer0 = start[2]
    # controller state and its tangents (column 0 the value, 1.. the weights')
    width = 1 + n_p
    buf = np.empty((max(nd, 1), width))
    buf[:, :] = 0.0
    buf[:, 0] = steer0
    prev = np.zeros(width)
    pprev = np.zeros(width)
    clamped0 = min(max(steer0, -steer_lim), steer_lim)
    prev[0] = clamped0
    pprev[0] = clamped0
    lpf = np.zeros((4, width))  # y1, y2, u1, u2
    lpf[:, 0] = steer0
    command = np.zeros(width)
    command[0] = steer0
    history = np.empty((m_ticks, width))
    state = np.zeros((3, width))
    state[:, 0] = start
    grid[0, :] = start
    for j in range(n_p):
        for r in range(3):
            tangent[0, r, j] = 0.0
    gains = np.empty((n, 6))
    quz = np.empty((n, 5))
    quu = np.empty(n)
    ur = np.empty(n)
    ad_all = np.empty((n, 3, 3))
    bd_all = np.empty((n, 3))
    wd_all = np.empty((n, 3))
    work = np.empty(6 * n + 128)
    ad = np.empty((3, 3))
    bd = np.empty(3)
    wd = np.empty(3)
    z = np.zeros((5, width))
    du = np.empty(max(n_p, 1))
    raw = np.empty(width)
    commanded = np.empty(width)
    new_steer = np.empty(width)
    first_failure = -1
    failures = 0
    offset_on, keep = node[N_OFFSET_ON] > 0.0, node[N_KEEP] > 0.0
    vel_thr, steer_thr, limit = node[N_VEL_THR], node[N_STEER_THR], node[N_LIMIT]
    converged_rad, bias = node[N_CONVERGED], node[N_BIAS]
    store_n = int(node[N_AVERAGE]) if offset_on else 1
    store = np.zeros((store_n, width))  # the estimator's values, oldest at ``head``
    store_t = np.zeros(width)  # the store's sums (value and tangents), kept running
    head = 0
    offset_raw = 0.0
    offset = np.zeros(width)
    cur = np.empty(width)
    pub = np.empty(width)
    published = np.zeros(width)
    published[0] = steer0
    ctrl_prev = np.zeros(width)
    started = False
    ratio_l = cfg[C_WHEELBASE] / plant_l
    for tick in range(m_ticks):
        # the measured steering, the estimated offset removed (run(): m_current_steering)
        measured = state[2, 0] + bias
        for c in range(width):
            cur[c] = state[2, c] - offset[c]
        cur[0] = measured - offset[0]
        if not started:
            ctrl_prev[:] = cur  # getInitialControlCommand
            started = True
        # x0 = [lat_err, yaw_err, steer]; delay compensation through the command buffer
        for c in range(width):
            z[0, c] = lat_c[tick] * state[0, c]
            z[1, c] = state[1, c]
            z[2, c] = cur[c]
        z[0, 0] += lat_e[tick]
        z[1, 0] -= th_now[tick]
        for i in range(nd):
            _discrete(
                dv[tick, i],
                dk[tick, i],
                cp,
                cfg[C_WHEELBASE],
                steer_lim,
                cfg[C_STEER_TAU],
                ad,
                bd,
                wd,
            )
            for c in range(width):
                x0 = z[0, c]
                x1 = z[1, c]
                x2 = z[2, c]
                z[0, c] = ad[0, 0] * x0 + ad[0, 1] * x1 + ad[0, 2] * x2 + bd[0] * buf[i, c]
                z[1, c] = ad[1, 1] * x1 + ad[1, 2] * x2 + bd[1] * buf[i, c]
                z[2, c] = ad[2, 2] * x2 + bd[2] * buf[i, c]
                if c == 0:
                    z[0, c] += wd[0]
                    z[1, c] += wd[1]
                    z[2, c] += wd[2]
        for c in range(width):
            z[3, c] = prev[c]
            z[4, c] = pprev[c]
        u0, logdet = riccati(
            z[:, 0],
            dt[tick],
            vx[tick],
            kk[tick],
            sk[tick],
            wv,
            cfg,
            ur,
            ad_all,
            bd_all,
            wd_all,
            gains,
            quz,
            quu,
            work,
        )
        ok = math.isfinite(u0) and logdet >= math.log(1.0e-9)
        if not ok:
            if first_failure < 0:
                first_failure = tick
            failures += 1
            # resetPrevResult: prev = pprev = the measured steering, clamped
            prev[:] = cur
            if not -steer_lim < cur[0] < steer_lim:
                prev[:] = 0.0
                prev[0] = min(max(cur[0], -steer_lim), steer_lim)
            pprev[:] = prev
        else:
            if n_p > 0:
                weight_sensitivity(
                    z[:, 0],
                    dt[tick],
                    vx[tick],
                    kk[tick],
                    cfg,
                    ur,
                    ad_all,
                    bd_all,
                    wd_all,
                    gains,
                    quz,
                    quu,
                    params,
                    du,
                    work,
                )
            raw[0] = u0
            for j in range(n_p):
                acc = du[j]
                for c in range(5):
                    acc += gains[0, c] * z[c, 1 + j]
                raw[1 + j] = acc
            clamped = u0 > steer_lim or u0 < -steer_lim
            for c in range(width):
                u = (
                    raw[c]
                    if not clamped
                    else (min(max(u0, -steer_lim), steer_lim) if c == 0 else 0.0)
                )
                y = b2 * lpf[3, c] + b1 * lpf[2, c] + b0 * u + a2 * lpf[1, c] + a1 * lpf[0, c]
                lpf[1, c] = lpf[0, c]
                lpf[0, c] = y
                lpf[3, c] = lpf[2, c]
                lpf[2, c] = u
                for i in range(nd - 1):
                    buf[i, c] = buf[i + 1, c]
                if nd > 0:
                    buf[nd - 1, c] = y
                pprev[c] = prev[c]
                prev[c] = raw[c]
                command[c] = y
        # the offset estimator takes this step's measurement; the command gets it back
        if offset_on:
            speed = v_now[tick]
            if abs(speed) > vel_thr and abs(measured) < steer_thr:
                tan_s = math.tan(state[2, 0])
                entry = measured - math.atan2(speed * tan_s / plant_l * cfg[C_WHEELBASE], speed)
                slope = 1.0 - ratio_l * (1.0 + tan_s * tan_s) / (1.0 + (ratio_l * tan_s) ** 2)
                for c in range(1, width):
                    value = state[2, c] * slope
                    store_t[c] += value - store[head, c]
                    store[head, c] = value
                store_t[0] += entry - store[head, 0]
                store[head, 0] = entry
                head = (head + 1) % store_n
                offset_raw = store_t[0] / store_n
                inside = -limit < offset_raw < limit
                offset[0] = min(max(offset_raw, -limit), limit)
                for c in range(1, width):
                    offset[c] = store_t[c] / store_n if inside else 0.0
        for c in range(width):
            pub[c] = command[c] + offset[c]
        # isStoppedState: publish the previous command again and restart from it
        if stops[tick] and (abs(ctrl_prev[0] - cur[0]) < converged_rad or not keep):
            for c in range(width):
                for i in range(nd):
                    buf[i, c] = ctrl_prev[c]
                prev[c] = ctrl_prev[c]
                pub[c] = ctrl_prev[c]
        else:
            if not ok:
                pub[:] = published  # getStopControlCommand
            ctrl_prev[:] = pub
        published[:] = pub
        history[tick] = pub
        # the plant over one control period, fed the command sent dead_time earlier
        newer_i = tick - lag_steps
        older_i = newer_i - 1
        for c in range(width):
            cmd = 0.0
            if newer_i >= 0:
                cmd += (1.0 - alpha) * history[newer_i, c]
            elif c == 0:
                cmd += (1.0 - alpha) * steer0
            if older_i >= 0:
                cmd += alpha * history[older_i, c]
            elif c == 0:
                cmd += alpha * steer0
            if c > 0 and params[c - 1] == _DEAD_TIME:  # dα/dT = 1/ctrl_period, right-sided
                newer = history[newer_i, 0] if newer_i >= 0 else steer0
                older = history[older_i, 0] if older_i >= 0 else steer0
                cmd += (older - newer) / cp
            commanded[c] = cmd
        for c in range(width):
            new_steer[c] = commanded[c] + (state[2, c] - commanded[c]) * decay
            if c > 0 and params[c - 1] == _TAU:  # d exp(−cp/τ)/dτ = exp(−cp/τ) cp/τ²
                tau_p = cfg[C_PLANT_TAU]
                new_steer[c] += (state[2, 0] - commanded[0]) * decay * cp / (tau_p * tau_p)
        steer0_now = state[2, 0]
        if rate_step >= 0.0 and abs(new_steer[0] - steer0_now) > rate_step:
            value = steer0_now + (rate_step if new_steer[0] > steer0_now else -rate_step)
            for c in range(width):
                new_steer[c] = state[2, c]  # the step is fixed: only the start moves it
            new_steer[0] = value
        if new_steer[0] > max_steer or new_steer[0] < -max_steer:
            value = min(max(new_steer[0], -max_steer), max_steer)
            new_steer[:] = 0.0
            new_steer[0] = value
        mean_steer = 0.5 * (state[2, 0] + new_steer[0])
        tan_mean = math.tan(mean_steer)
        gain = cp * v_mid[tick] / plant_l
        new_theta0 = state[1, 0] + gain * tan_mean
        angle = 0.5 * (state[1, 0] + new_theta0) - th_mid[tick]
        step_d = cp * v_mid[tick] * math.sin(angle)
        slope_d = cp * v_mid[tick] * math.cos(angle)
        for c in range(1, width):
            new_theta = state[1, c] + gain * (1.0 + tan_mean * tan_mean) * 0.5 * (
                state[2, c] + new_steer[c]
            )
            state[0, c] += slope_d * 0.5 * (state[1, c] + new_theta)
            state[1, c] = new_theta
            state[2, c] = new_steer[c]
        state[0, 0] += step_d
        state[1, 0] = new_theta0
        state[2, 0] = new_steer[0]
        for r in range(3):
            grid[tick + 1, r] = state[r, 0]
            for j in range(n_p):
                tangent[tick + 1, r, j] = state[r, 1 + j]
    return first_failure, failures


def _indices(names: Sequence[str]) -> np.ndarray:
    known = (*PARAMETER_NAMES, *PLANT_PARAMETER_NAMES)
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ConfigError(
            f"not a weight of autoware_mpc nor a delay_lag parameter: {', '.join(unknown)}"
        )
    return np.array([known.index(name) for name in names], dtype=np.int64)


def _run(inputs: KernelInputs, weights: Mapping[str, float], params: np.ndarray):
    ref = inputs.ref
    m_ticks = ref.dt.shape[0]
    grid = np.empty((m_ticks + 1, 3))
    tangent = np.zeros((m_ticks + 1, 3, params.shape[0]))
    first, count = _closed_loop(
        ref.dt,
        ref.vx,
        ref.k,
        ref.smooth_k,
        ref.delay_v,
        ref.delay_k,
        ref.heading_now,
        ref.lat_c,
        ref.lat_e,
        ref.v_now,
        ref.v_mid,
        ref.heading_mid,
        ref.stoppable,
        inputs.cfg,
        inputs.node,
        inputs.start,
        weight_vector(weights),
        inputs.delay_steps,
        params,
        grid,
        tangent,
    )
    failure = None
    if count:
        failure = (
            f"the MPC's QP failed at {count} control steps, first at t = {ref.ticks[first]:.2f} s"
        )
    return grid, tangent, failure


def kernel_run(
    drive: DriveLog, inputs: KernelInputs, weights: Mapping[str, float]
) -> tuple[np.ndarray, np.ndarray, str | None]:
    """As :func:`~.autoware_mpc.reference_run`: (states [d, θ, κ], steering δ, failure)."""
    grid, _, failure = _run(inputs, weights, np.zeros(0, dtype=np.int64))
    return _samples(drive, inputs, grid), np.interp(drive.t, inputs.ref.ticks, grid[:, 2]), failure


def kernel_sensitivities(
    drive: DriveLog, inputs: KernelInputs, weights: Mapping[str, float], names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str | None]:
    """The run and d[d, θ, κ, δ]/dp per sample for ``names``: (n, 4, len(names)).

    ``names`` are weights (:data:`~.autoware_mpc.PARAMETER_NAMES`) or the plant's
    ``dead_time`` and ``tau`` (:data:`PLANT_PARAMETER_NAMES`); the dead time's derivative
    is the right-sided one where it is a whole number of control periods.
    """
    params = _indices(names)
    grid, tangent, failure = _run(inputs, weights, params)
    ticks, plant_l = inputs.ref.ticks, inputs.cfg[C_PLANT_WHEELBASE]
    steer = np.interp(drive.t, ticks, grid[:, 2])
    out = np.empty((drive.n_samples, 4, len(params)))
    for j in range(len(params)):
        for r in range(3):
            out[:, r, j] = np.interp(drive.t, ticks, tangent[:, r, j])
    out[:, 3] = out[:, 2]
    out[:, 2] = out[:, 3] / (np.cos(steer) ** 2 * plant_l)[:, None]
    return _samples(drive, inputs, grid), steer, out, failure


def _samples(drive: DriveLog, inputs: KernelInputs, grid: np.ndarray) -> np.ndarray:
    ticks, plant_l = inputs.ref.ticks, inputs.cfg[C_PLANT_WHEELBASE]
    d = np.interp(drive.t, ticks, grid[:, 0])
    theta = np.interp(drive.t, ticks, grid[:, 1])
    kappa = np.tan(np.interp(drive.t, ticks, grid[:, 2])) / plant_l
    return np.column_stack([d, theta, kappa])
