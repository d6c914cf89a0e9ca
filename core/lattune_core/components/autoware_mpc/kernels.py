"""Autoware's lateral MPC compiled: Riccati and active-set solves, forward sensitivities.

Autoware condenses the MPC into a dense N×N QP, ½ Uᵀ H U + fᵀ U, and solves it with a
Cholesky factorisation (``unconstraint_fast``), O(N³) a step, or with OSQP under the
steering limit |u_i| ≤ steer_lim and the steering-rate rows |u_i − u_{i−1}| ≤ r_i DT
(|u_0 − prev| ≤ r_0 ctrl_period) (``osqp``). Unconstrained, it is an LQ problem once the
previous input and the one before it join the state, z_i = [lat_err, yaw_err, steer,
u_{i−1}, u_{i−2}]: the steer-rate, steer-acceleration and lateral-jerk terms are then stage
costs of (z_i, u_i), the ``ctrl_period`` first-step terms and ``addSteerWeightF``'s
prev/pprev terms cross terms of stage 0 and 1 with z_0 = [x0_delayed, prev, pprev]. The
backward Riccati recursion eliminates u_{N−1}, …, u_0 in turn; it is the same elimination
as the dense one, so u_0 = K_0 z_0 + k_0 is the QP's answer and det H is the product of
its pivots (the ``|det H| < 1e-9`` refusal is kept). O(N) with 5×5 matrices a step.

With the constraints, each row reads one stage's input and the one before it, which z_i
holds: a row held as an equality is a policy u_i = Kᵀ z_i + k of its stage (K = 0 for a
box, K = e₃ for a rate row), so the same recursion solves the QP on any working set
(:func:`solve_on_working_set`); a stage holding both fixes u_{i−1} too, carried down as a
pin. A primal active-set method over those solves (:func:`solve_constrained`) finds the
QP's exact optimum, where OSQP at Autoware's tolerance of 1e-4 stops near it (at most a
few 1e-2 rad off in u_0 on stiff weights where its polish fails; run to 1e-7 the two
agree to 1e-8 rad).

Every weight enters the stage costs linearly, so dU/dp solves the same LQ with the
linear terms M_i^p w̄_i + m_i^p (w̄ the optimal trajectory, M^p, m^p the weight's own
stage cost): one more backward pass of vectors per weight, no new factorisation, on the
final working set (the rows' bounds are no weight's). With du_0/dz_0 = K_0 this gives the
exact forward sensitivities of the closed loop through the solve, the clamp, the low-pass
filter, the delay buffer and the plant; and with respect to the plant's dead time and τ
(through the actuator only). Where a change of p changes some step's working set, the run
is continuous but has a kink there: the sensitivities are those of the set in use at p,
one of the two one-sided derivatives. The command's float32 cast is taken as the identity.

What is simulated is :func:`~.port.reference_loop`'s loop (same prepared
reference, same plant); the tests hold the two to 1e-9 (``osqp``: to 1e-5 with OSQP run to
1e-7, where its polish mostly lands on the optimum).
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
    LoopTrace,
    MpcSettings,
    PreparedReference,
    failure_message,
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
    C_CONSTRAINED,
    C_FLOAT32,
) = range(20)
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
def models(dt, vx, kk, sk, wv, cfg, ur, ad_all, bd_all, wd_all):
    """Every stage's Ad, Bd, Wd and feed-forward for one step; False where MPC::isValid
    would refuse the step (a NaN or Inf in the prediction or weight matrices).

    ``kk`` is the horizon's curvature (the model), ``sk`` its smooth_k (the feed-forward).
    """
    n = vx.shape[0]
    wheelbase, steer_lim, tau = cfg[C_WHEELBASE], cfg[C_STEER_LIM], cfg[C_STEER_TAU]
    _feed_forward(n, sk, wheelbase, cfg[C_ZERO_FF], ur)
    finite = math.isfinite(dt)
    for w in wv:
        finite = finite and math.isfinite(w)
    for i in range(n):
        _discrete(vx[i], kk[i], dt, wheelbase, steer_lim, tau, ad_all[i], bd_all[i], wd_all[i])
        finite = finite and math.isfinite(ur[i]) and math.isfinite(vx[i] * vx[i])
        for r in range(3):
            finite = finite and math.isfinite(bd_all[i, r]) and math.isfinite(wd_all[i, r])
            for c in range(3):
                finite = finite and math.isfinite(ad_all[i, r, c])
    return finite


@nb.njit(cache=True)
def _q_function(i, dt, cp, vx, kk, ur, thresh, wv, ad, bd, wd, pm, pv, mm, mv, pt, g):
    """Stage i's cost-to-go ½ wᵀ M w + mᵀ w in w = [z_i; u_i], from the next stage's
    ½ zᵀ P z + pᵀ z: Tᵀ P T (upper triangle, mirrored), Tᵀ (P Wd + p), the stage's own cost."""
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


@nb.njit(cache=True)
def solve_on_working_set(
    z0,
    dt,
    vx,
    kk,
    wv,
    cfg,
    ur,
    ad_all,
    bd_all,
    wd_all,
    box,
    rate,
    width,
    gains,
    quz_all,
    quu_all,
    held,
    uu,
    work,
):
    """The horizon's inputs ``uu`` with the working set held as equalities, and log det of
    the free inputs' pivots (−inf when a pivot is not positive or the set is dependent).

    ``box[i]`` = ±1 holds u_i = ±steer_lim, ``rate[i]`` = ±1 holds u_i − u_{i−1} =
    ±width[i] (u_{−1} the previous raw input z0[3]); with both empty this is the
    unconstrained Riccati solve, whose pivots multiply to det H. A held stage's policy is
    u_i = Kᵀ z_i + k with K = 0 (a box, or a value fixed from above) or K = e₃ (a rate row:
    u_{i−1} is z_i's slot 3). A stage holding both a box and a rate row fixes u_{i−1} too,
    which the recursion carries down as a pin on stage i − 1. Keeps each stage's gains
    [K, k], pivots, Q_uz and ``held`` for :func:`weight_sensitivity`. ``work``: at least
    6×6 + 6×5 + 5×5 + 6 + 5 + 5 floats.
    """
    n = vx.shape[0]
    cp, thresh, steer_lim = cfg[C_PERIOD], cfg[C_LOW_THRESH], cfg[C_STEER_LIM]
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
    pinned, pin = False, 0.0
    for i in range(n - 1, -1, -1):
        ad, bd, wd = ad_all[i], bd_all[i], wd_all[i]
        _q_function(i, dt, cp, vx, kk, ur, thresh, wv, ad, bd, wd, pm, pv, mm, mv, pt, g)
        quu = mm[5, 5]
        quu_all[i] = quu
        for c in range(5):
            quz_all[i, c] = mm[5, c]
        follow = 0.0  # K's slot 3
        if pinned or box[i] != 0:
            if pinned and box[i] != 0:
                return -np.inf  # a box on an input already fixed: a dependent set
            value = pin if pinned else box[i] * steer_lim
            pinned = rate[i] != 0
            pin = value - rate[i] * width[i]
        elif rate[i] != 0:
            value = rate[i] * width[i]
            follow = 1.0
        else:
            held[i] = 0
            if not quu > 0.0:
                return -np.inf
            logdet += math.log(quu)
            inv = 1.0 / quu
            for c in range(5):
                gains[i, c] = -mm[5, c] * inv
            gains[i, 5] = -mv[5] * inv
            for r in range(5):
                scaled = mm[5, r] * inv
                for c in range(r, 5):
                    entry = mm[r, c] - scaled * mm[5, c]
                    pm[r, c] = entry
                    pm[c, r] = entry
                pv[r] = mv[r] - scaled * mv[5]
            continue
        if pinned and i == 0:
            return -np.inf  # it would fix the previous input: a dependent set
        held[i] = 1
        for c in range(5):
            gains[i, c] = 0.0
        gains[i, 3] = follow
        gains[i, 5] = value
        # P = M_zz + M_zu Kᵀ + K M_uz + K M_uu Kᵀ, p = m_z + M_zu k + K (M_uu k + m_u)
        for r in range(5):
            kr = follow if r == 3 else 0.0
            for c in range(r, 5):
                kc = follow if c == 3 else 0.0
                entry = mm[r, c] + mm[r, 5] * kc + kr * mm[5, c] + kr * kc * quu
                pm[r, c] = entry
                pm[c, r] = entry
            pv[r] = mv[r] + mm[r, 5] * value + kr * (quu * value + mv[5])
    z = g
    z[:] = z0
    for i in range(n):
        u = gains[i, 5]
        for c in range(5):
            u += gains[i, c] * z[c]
        uu[i] = u
        mv[:5] = z
        mv[5] = u
        _step_t(ad_all[i], bd_all[i], wd_all[i], mv, z)
    return logdet


@nb.njit(cache=True)
def gradient(z0, dt, vx, kk, wv, cfg, ur, ad_all, bd_all, wd_all, uu, out, work):
    """∂J/∂U at the inputs ``uu`` (H U + f of executeOptimization), by one adjoint pass.

    ``work``: at least 6n + 6×6 + 5×5 + 6 + 5 + 6 floats.
    """
    n = vx.shape[0]
    cp, thresh = cfg[C_PERIOD], cfg[C_LOW_THRESH]
    wbar = work[: 6 * n].reshape(n, 6)
    rest = work[6 * n :]
    mm = rest[:36].reshape(6, 6)
    pm = rest[36:61].reshape(5, 5)
    mv = rest[61:67]
    lam = rest[67:72]
    grad = rest[72:78]
    z = lam
    z[:] = z0
    for i in range(n):
        wbar[i, :5] = z
        wbar[i, 5] = uu[i]
        _step_t(ad_all[i], bd_all[i], wd_all[i], wbar[i], z)
    pm[:, :] = 0.0
    _terminal(n, vx, kk, thresh, wv, pm)
    for r in range(5):
        grad[r] = pm[r, 0] * z[0] + pm[r, 1] * z[1] + pm[r, 2] * z[2]
    lam[:] = grad[:5]
    for i in range(n - 1, -1, -1):
        mm[:, :] = 0.0
        mv[:] = 0.0
        _stage(i, dt, cp, vx, kk, ur, thresh, wv, mm, mv)
        _t_times(ad_all[i], bd_all[i], lam, grad)
        for r in range(6):
            acc = mv[r]
            for c in range(6):
                acc += mm[r, c] * wbar[i, c]
            grad[r] += acc
        out[i] = grad[5]
        lam[:] = grad[:5]


@nb.njit(cache=True)
def multipliers(box, rate, g, lam_box, lam_rate):
    """The working set's multipliers from g = ∂J/∂U = Σ λ n (n = e_i for a box, e_i − e_{i−1}
    for a rate row, e_0 for the first): λ ≥ 0 is right for a lower bound, ≤ 0 for an
    upper one. Solved from the horizon's end down; a stage holding both a box and a rate
    row is resolved from the first free stage below it (a working set with neither below
    it would be dependent, and is not built)."""
    n = g.shape[0]
    lam_box[:] = 0.0
    lam_rate[:] = 0.0
    carry = 0.0  # λ of stage i + 1's rate row
    i = n - 1
    while i >= 0:
        if box[i] != 0 and rate[i] != 0:
            f = i - 1
            while f > 0 and rate[f] != 0 and box[f] == 0:
                f -= 1
            up = 0.0  # λ of stage j's rate row, from the free stage f up
            for j in range(f, i):
                up -= g[j]
                lam_rate[j + 1] = up
            lam_box[i] = g[i] + carry - up
            carry = 0.0
            i = f - 1
            continue
        if box[i] != 0:
            lam_box[i] = g[i] + carry
            carry = 0.0
        elif rate[i] != 0:
            lam_rate[i] = g[i] + carry
            carry = lam_rate[i]
        else:
            carry = 0.0
        i -= 1


_PRIMAL_TOL = 1e-12  # rad: a row this far beyond its bound is violated
_DUAL_TOL = 1e-10  # a multiplier this far on the wrong side, relative to |∂J/∂U|, is released
_SLOPE_TOL = 1e-11  # relative to the step: a row moving less along it does not block it
_SLOPE_FLOOR = 1e-15  # rad, the same in absolute terms (rounding of the iterate's held rows)
_PDAS_PASSES = 6  # passes of the primal-dual method before the primal one takes over


@nb.njit(cache=True)
def _fixings(box, rate, i):
    """How many rows fix the stretch of inputs that rate rows join to u_i: its boxes, and the
    first rate row if the stretch reaches u_0 (it ties u_0 to the previous input). A set is
    dependent exactly where a stretch has two."""
    low, high = i, i
    while low >= 1 and rate[low] != 0:
        low -= 1
    while high + 1 < box.shape[0] and rate[high + 1] != 0:
        high += 1
    count = 1 if low == 0 and rate[0] != 0 else 0
    for k in range(low, high + 1):
        count += box[k] != 0
    return count


@nb.njit(cache=True)
def _primal_dual(
    z0,
    dt,
    vx,
    kk,
    wv,
    cfg,
    ur,
    ad_all,
    bd_all,
    wd_all,
    width,
    box,
    rate,
    gains,
    quz_all,
    quu_all,
    held,
    uu,
    g,
    lam_box,
    lam_rate,
    work,
):
    """The primal-dual active-set method from the working set in ``box`` and ``rate``: after
    the first solve every row in the set whose multiplier has the wrong sign leaves and
    every row outside it that the solution crosses joins it, all at once; after a later
    solve only the row whose multiplier is the most wrong leaves (and none joins in that
    pass), which breaks most of the cycles that moving all at once falls into at full lock
    (the stiff slalom of scripts/bench_autoware_qp.py: a third fewer solves a step). A
    pass that changes nothing meets the KKT conditions (True). 1 or 2 passes where the set
    moves by a few rows; it can still cycle or build a dependent set, so it stops after
    _PDAS_PASSES (False)."""
    n = vx.shape[0]
    lim, prev = cfg[C_STEER_LIM], z0[3]
    for npass in range(_PDAS_PASSES):
        logdet = solve_on_working_set(
            z0,
            dt,
            vx,
            kk,
            wv,
            cfg,
            ur,
            ad_all,
            bd_all,
            wd_all,
            box,
            rate,
            width,
            gains,
            quz_all,
            quu_all,
            held,
            uu,
            work,
        )
        if logdet == -np.inf:
            return False
        changed, skipped = 0, 0
        if np.count_nonzero(box) + np.count_nonzero(rate) > 0:
            gradient(z0, dt, vx, kk, wv, cfg, ur, ad_all, bd_all, wd_all, uu, g, work)
            multipliers(box, rate, g, lam_box, lam_rate)
            tol = _DUAL_TOL * np.abs(g).max()
            if npass == 0:
                for i in range(n):
                    if box[i] * lam_box[i] > tol:
                        box[i] = 0
                        changed += 1
                    if rate[i] * lam_rate[i] > tol:
                        rate[i] = 0
                        changed += 1
            else:
                worst, release, kind = tol, -1, 0
                for i in range(n):
                    if box[i] * lam_box[i] > worst:
                        worst, release, kind = box[i] * lam_box[i], i, 0
                    if rate[i] * lam_rate[i] > worst:
                        worst, release, kind = rate[i] * lam_rate[i], i, 1
                if release >= 0:
                    if kind == 0:
                        box[release] = 0
                    else:
                        rate[release] = 0
                    continue
        for i in range(n):  # one row a stage and pass, and none that makes the set dependent
            step = uu[i] - (prev if i == 0 else uu[i - 1])
            if box[i] == 0 and abs(uu[i]) > lim + _PRIMAL_TOL:
                if _fixings(box, rate, i) == 0:
                    box[i] = 1 if uu[i] > 0.0 else -1
                    changed += 1
                else:
                    skipped += 1
            elif rate[i] == 0 and abs(step) > width[i] + _PRIMAL_TOL:
                if i > 0:  # it joins the stretches of u_{i−1} and u_i
                    free = _fixings(box, rate, i - 1) + _fixings(box, rate, i) <= 1
                else:  # it fixes u_0's stretch
                    free = _fixings(box, rate, 0) == 0
                if free:
                    rate[i] = 1 if step > 0.0 else -1
                    changed += 1
                else:
                    skipped += 1
        if changed == 0:
            return skipped == 0  # else a violated row could not join: not an optimum
    return False


@nb.njit(cache=True)
def solve_constrained(
    z0,
    dt,
    vx,
    kk,
    wv,
    cfg,
    ur,
    ad_all,
    bd_all,
    wd_all,
    width,
    box,
    rate,
    gains,
    quz_all,
    quu_all,
    held,
    uu,
    work,
):
    """executeOptimization's QP with its bounds (osqp): |u_i| ≤ steer_lim, |u_i − u_{i−1}| ≤
    width[i], by active-set methods on :func:`solve_on_working_set`; True at its optimum,
    which is then in ``uu`` with the gains of its working set (``box``, ``rate``).

    First the primal-dual method of :func:`_primal_dual` from the working set that ``box``
    and ``rate`` hold on entry (the last step's, whose optimum moves little in a period).
    Where it does not settle, a primal active-set method, which ends: the start is the
    last step's solution (``uu`` on entry) clipped stage by stage into this step's feasible
    interval, holding each row it meets there as long as the set stays independent; then each
    pass solves the horizon on the working set, steps towards that solution until a row
    outside the set blocks it (which joins the set), and at a solution inside all rows
    releases the row whose multiplier has the wrong sign the most (:func:`multipliers`),
    or ends (False after 4N + 20 passes, which no test drive reaches). ``work``: at least
    10n + 140 floats.
    """
    n = vx.shape[0]
    lim, prev = cfg[C_STEER_LIM], z0[3]
    uc = work[:n]
    g = work[n : 2 * n]
    lam_box = work[2 * n : 3 * n]
    lam_rate = work[3 * n : 4 * n]
    scratch = work[4 * n :]
    uc[:] = uu  # the last step's solution, near this one's: the primal method's start
    if _primal_dual(
        z0,
        dt,
        vx,
        kk,
        wv,
        cfg,
        ur,
        ad_all,
        bd_all,
        wd_all,
        width,
        box,
        rate,
        gains,
        quz_all,
        quu_all,
        held,
        uu,
        g,
        lam_box,
        lam_rate,
        scratch,
    ):
        return True
    box[:] = 0
    rate[:] = 0
    if not np.isfinite(uu).all() and (
        solve_on_working_set(
            z0,
            dt,
            vx,
            kk,
            wv,
            cfg,
            ur,
            ad_all,
            bd_all,
            wd_all,
            box,
            rate,
            width,
            gains,
            quz_all,
            quu_all,
            held,
            uu,
            scratch,
        )
        == -np.inf
    ):
        return False
    if not np.isfinite(uc).all():
        uc[:] = uu
    for i in range(n):  # a feasible start: that solution clipped, stage by stage, holding
        before = prev if i == 0 else uc[i - 1]  # each row it meets that keeps the set
        low_rate, high_rate = before - width[i], before + width[i]  # independent
        low, high = max(-lim, low_rate), min(lim, high_rate)
        uc[i] = min(max(uc[i], low), high)
        side = -1 if uc[i] <= low + _PRIMAL_TOL else (1 if uc[i] >= high - _PRIMAL_TOL else 0)
        if side == 0:
            continue
        by_rate = low_rate > -lim if side < 0 else high_rate < lim
        if by_rate and (
            _fixings(box, rate, 0) == 0
            if i == 0
            else _fixings(box, rate, i - 1) + _fixings(box, rate, i) <= 1
        ):
            rate[i] = side
            uc[i] = low if side < 0 else high
        elif not by_rate and _fixings(box, rate, i) == 0:
            box[i] = side
            uc[i] = low if side < 0 else high
    for _ in range(4 * n + 20):
        if (
            solve_on_working_set(
                z0,
                dt,
                vx,
                kk,
                wv,
                cfg,
                ur,
                ad_all,
                bd_all,
                wd_all,
                box,
                rate,
                width,
                gains,
                quz_all,
                quu_all,
                held,
                uu,
                scratch,
            )
            == -np.inf
        ):
            return False
        alpha, block, kind, side = 1.0, -1, 0, 0
        tiny = 0.0  # a row whose slope along the step is rounding is parallel to the set's
        for i in range(n):
            tiny = max(tiny, abs(uu[i] - uc[i]))
        tiny = max(tiny * _SLOPE_TOL, _SLOPE_FLOOR)
        for i in range(n):
            step = uu[i] - uc[i]
            if box[i] == 0 and abs(step) > tiny:
                s = 1 if step > 0.0 else -1
                a = max((s * lim - uc[i]) / step, 0.0)
                if a < alpha:
                    alpha, block, kind, side = a, i, 0, s
            if rate[i] == 0:
                before, step_before = (prev, 0.0) if i == 0 else (uc[i - 1], uu[i - 1] - uc[i - 1])
                slope = step - step_before
                if abs(slope) > tiny:
                    s = 1 if slope > 0.0 else -1
                    a = max((s * width[i] - (uc[i] - before)) / slope, 0.0)
                    if a < alpha:
                        alpha, block, kind, side = a, i, 1, s
        if block >= 0:
            for i in range(n):
                uc[i] += alpha * (uu[i] - uc[i])
            if kind == 0:
                box[block] = side
            else:
                rate[block] = side
            continue
        uc[:] = uu
        gradient(z0, dt, vx, kk, wv, cfg, ur, ad_all, bd_all, wd_all, uu, g, scratch)
        multipliers(box, rate, g, lam_box, lam_rate)
        worst, release, kind = _DUAL_TOL * np.abs(g).max(), -1, 0
        for i in range(n):
            if box[i] * lam_box[i] > worst:  # λ > 0 at an upper bound, < 0 at a lower one
                worst, release, kind = box[i] * lam_box[i], i, 0
            if rate[i] * lam_rate[i] > worst:
                worst, release, kind = rate[i] * lam_rate[i], i, 1
        if release < 0:
            return True
        if kind == 0:
            box[release] = 0
        else:
            rate[release] = 0
    return False  # no optimum in the passes allowed (cycling)


@nb.njit(cache=True)
def weight_sensitivity(
    z0,
    dt,
    vx,
    kk,
    cfg,
    ur,
    ad_all,
    bd_all,
    wd_all,
    gains,
    quz_all,
    quu_all,
    held,
    params,
    out,
    work,
):
    """du_0/dw for the weights ``params`` (indices into PARAMETER_NAMES) after
    :func:`solve_on_working_set`, on its working set: a held input moves only with the
    state its policy reads (its k is no weight's), a free one also by −m_u/Q_uu.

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
            if held[i]:
                k = 0.0
                for r in range(5):
                    pv[r] = lin[r] + gains[i, r] * lin[5]
            else:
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
            float(settings.qp_solver_type == "osqp"),
            float(settings.float32_command),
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
    rates,
    cfg,
    node,
    start,
    wv,
    nd,
    params,
    grid,
    tangent,
    sent,
    failed,
    rows,
):
    """The loop of reference_loop: the plant in ``grid``, the commands published in ``sent``,
    the failed steps in ``failed``, how many rows each step's solution holds in ``rows``;
    with ``params`` non-empty also d(grid)/dw into ``tangent``.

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
    buf = np.zeros((max(nd, 1), width))  # the node's deque of zeros
    constrained = cfg[C_CONSTRAINED] > 0.0
    to_float32 = cfg[C_FLOAT32] > 0.0
    prev = np.zeros(width)
    pprev = np.zeros(width)
    clamped0 = min(max(steer0, -steer_lim), steer_lim)
    prev[0] = clamped0
    pprev[0] = clamped0
    lpf = np.zeros((4, width))  # y1, y2, u1, u2: at rest at zero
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
    work = np.empty(10 * n + 140)
    held = np.zeros(n, dtype=np.int8)
    box = np.zeros(n, dtype=np.int8)
    rate = np.zeros(n, dtype=np.int8)
    row_width = np.empty(n)
    uu = np.zeros(n)  # the horizon's inputs, finite from the start (a fallback clips them)
    ad = np.empty((3, 3))
    bd = np.empty(3)
    wd = np.empty(3)
    z = np.zeros((5, width))
    du = np.empty(max(n_p, 1))
    raw = np.empty(width)
    commanded = np.empty(width)
    new_steer = np.empty(width)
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
        z0, dt_j, vx_j, kk_j = z[:, 0], dt[tick], vx[tick], kk[tick]
        ok = models(dt_j, vx_j, kk_j, sk[tick], wv, cfg, ur, ad_all, bd_all, wd_all)
        if ok and constrained:
            for i in range(n):
                row_width[i] = rates[tick, i] * (cp if i == 0 else dt_j)
            ok = solve_constrained(
                z0,
                dt_j,
                vx_j,
                kk_j,
                wv,
                cfg,
                ur,
                ad_all,
                bd_all,
                wd_all,
                row_width,
                box,
                rate,
                gains,
                quz,
                quu,
                held,
                uu,
                work,
            )
        elif ok:
            box[:] = 0
            rate[:] = 0
            logdet = solve_on_working_set(
                z0,
                dt_j,
                vx_j,
                kk_j,
                wv,
                cfg,
                ur,
                ad_all,
                bd_all,
                wd_all,
                box,
                rate,
                row_width,
                gains,
                quz,
                quu,
                held,
                uu,
                work,
            )
            ok = logdet >= math.log(1.0e-9)  # QPSolverEigenLeastSquareLLT's |det H| < 1e-9
        u0 = uu[0]
        ok = ok and math.isfinite(u0)
        rows[tick] = np.count_nonzero(box) + np.count_nonzero(rate) if ok else 0
        failed[tick] = not ok
        if not ok:
            box[:] = 0  # the next step starts its working set afresh
            rate[:] = 0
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
                    held,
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
                if c == 0 and to_float32:
                    y = float(np.float32(y))  # ctrl_cmd.steering_tire_angle; its tangent is y's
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
        sent[tick] = pub[0]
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
    sent = np.empty(m_ticks)
    failed = np.zeros(m_ticks, dtype=np.bool_)
    rows = np.zeros(m_ticks, dtype=np.int64)
    _closed_loop(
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
        ref.rate_limits,
        inputs.cfg,
        inputs.node,
        inputs.start,
        weight_vector(weights),
        inputs.delay_steps,
        params,
        grid,
        tangent,
        sent,
        failed,
        rows,
    )
    trace = LoopTrace(ref.ticks, grid, sent, tuple(float(t) for t in ref.ticks[:-1][failed]))
    return trace, tangent, rows


def kernel_loop(inputs: KernelInputs, weights: Mapping[str, float]) -> LoopTrace:
    """As :func:`~.port.reference_loop`: the closed loop on its control grid."""
    return _run(inputs, weights, np.zeros(0, dtype=np.int64))[0]


def held_rows(inputs: KernelInputs, weights: Mapping[str, float]) -> np.ndarray:
    """How many of osqp's rows (steering limit, steering rate) each control step's solution
    holds at their bounds: 0 where the unconstrained optimum is feasible (always 0 for
    ``unconstraint_fast``) and on a failed step."""
    return _run(inputs, weights, np.zeros(0, dtype=np.int64))[2]


def kernel_run(
    drive: DriveLog, inputs: KernelInputs, weights: Mapping[str, float]
) -> tuple[np.ndarray, np.ndarray, str | None]:
    """As :func:`~.port.reference_run`: (states [d, θ, κ], steering δ, failure)."""
    trace = kernel_loop(inputs, weights)
    steer = np.interp(drive.t, inputs.ref.ticks, trace.grid[:, 2])
    return _samples(drive, inputs, trace.grid), steer, failure_message(trace.failures)


def kernel_sensitivities(
    drive: DriveLog, inputs: KernelInputs, weights: Mapping[str, float], names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str | None]:
    """The run and d[d, θ, κ, δ]/dp per sample for ``names``: (n, 4, len(names)).

    ``names`` are weights (:data:`~.port.PARAMETER_NAMES`) or the plant's
    ``dead_time`` and ``tau`` (:data:`PLANT_PARAMETER_NAMES`); the dead time's derivative
    is the right-sided one where it is a whole number of control periods.
    """
    params = _indices(names)
    trace, tangent, _ = _run(inputs, weights, params)
    grid, failure = trace.grid, failure_message(trace.failures)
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
