"""Apollo's LQR closed loop compiled: the gains per speed sample, the loop, and their tangents.

A depends on v only and Q on |v| only (the gain schedulers), so within a run the gain
K = (R + BᵀPB)⁻¹BᵀPA is a pure function of the speed the controller reads, the held
recorded sample: :func:`gains` solves ``SolveLQRProblem`` once per distinct speed of the
run, as the source iterates it (P from Q, the Riccati difference equation while fewer
than ``max_iteration`` iterations ran and |max(P⁺ − P)| > ``eps``, the source's signed
max), :data:`LANES` speeds at a time: one speed per SIMD lane, straight-line code on
the lane's P, as :mod:`lattune_core.components.paper_mpc.fast.kernels` does for the
paper's Riccati path.

Forward sensitivities go through the same iterations: the Riccati map's derivative is
dP⁺ = A_clᵀ dP A_cl + dQ with A_cl = A − B K_k the iteration's own closed loop, so each
diagonal entry of Q that is asked carries one tangent dP through every iteration, and
dK = (R + BᵀPB)⁻¹ Bᵀ dP A_cl at the end. The chain from ``matrix_q`` and the scheduler
ratios to Q(v) is linear (the schedulers' curve is linear in their ratios), done in
:mod:`.fast`. Along the model (the controller's cf, cr move A_d and B_d) the iteration
P⁺ = A_clᵀ P A_cl + Kᵀ R K + Q with K optimal moves only through A_cl at fixed K:
dP⁺ = A_clᵀ dP A_cl + Eᵀ P A_cl + A_clᵀ P E, E = dA_d − dB_d K.

:func:`closed_loop` is :func:`~.loop.reference_loop` step for step (the errors at the
centre of mass, the navigation-mode mean filter on them where the conf enables it, the
look-ahead station, feedback, feed-forward, lead-lag, limits,
Butterworth filter, steer lock and rate limit, the actuator's dead time and lag, the
dynamic bicycle), with the tangents of the whole state carried alongside where asked.
Where a clamp or limit binds, the tangent through it is 0 (the derivative almost
everywhere); the nearest and look-ahead trajectory points are fixed within a step.

All compiled code of the component lives in this one file: numba's on-disk cache
watches only the file of each cached function.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

LANES = 8  # speeds solved together, one per SIMD lane
_NP = 10  # P's upper triangle: p00 p01 p02 p03 p11 p12 p13 p22 p23 p33

# cfg slots of closed_loop (one float array keeps the compiled signature short)
(
    C_TS,
    C_COM_SHIFT,
    C_LOOKAHEAD_LOW,
    C_LOOKAHEAD_HIGH,
    C_LOW_BOUND,
    C_LOW_WINDOW,
    C_FORWARD_ONLY,
    C_LOOK_AHEAD_BACK,
    C_STEER_RATIO,
    C_MAX_DEGREE,
    C_WHEELBASE,
    C_KV,
    C_LF,
    C_LR,
    C_MASS,
    C_CR,
    C_LEADLAG,
    C_LL_KN1,
    C_LL_KN0,
    C_LL_KD1,
    C_LL_KD0,
    C_LL_SAT,
    C_LL_UNITY,
    C_AUGMENT_HIGH,
    C_STEER_LIMIT,
    C_MAX_LAT_ACC,
    C_RATE_DIFF,
    C_LOCK_SPEED,
    C_DEN0,
    C_DEN1,
    C_DEN2,
    C_NUM0,
    C_NUM1,
    C_NUM2,
    C_LAG_STEPS,
    C_LAG_ALPHA,
    C_DECAY,
    C_MAX_STEER,
    C_PLANT_MASS,
    C_PLANT_IZ,
    C_PLANT_LF,
    C_PLANT_LR,
    C_PLANT_CF,
    C_PLANT_CR,
    C_PLANT_MIN_SPEED,
    C_PLANT_TAU,
    C_SCALE,
    C_DELTA0,
    C_ERROR_FILTER,
    C_FILTER_WINDOW,
) = range(50)
N_CFG = 50
NO_GAIN = -3  # closed_loop's source of a column that does not move K
K_DOUBLE_EPSILON = 1e-6  # digital_filter.cc's


# the lanes' scratch, rows of LANES values: P's upper triangle, A_d (row-major), diag Q,
# A_cl, the iteration count, whether the lane iterates on (1/0) and whether it iterated
# this time, then up to four tangents dP by Q (10 rows each); for the model's tangents
# (by cf, cr: A_d and B_d move) the iteration's K, the P it started from, W = P A_cl,
# and up to two tangents dP with their dA_d (16 rows each)
_P, _A, _Q, _ACL, _COUNT, _GO, _WENT, _T = 0, 10, 26, 30, 46, 47, 48, 49
_KK = _T + 4 * _NP
_POLD = _KK + 4
_W = _POLD + _NP
_TM = _W + 16
_DA = _TM + 2 * _NP
_ROWS = _DA + 2 * 16
_DIAG = (0, 4, 7, 9)  # rows of P's diagonal entries in its upper triangle


@nb.njit(cache=True, error_model="numpy")
def _iterate(sv, bd, r, eps, last):
    """One Riccati iteration P ← AᵀPA − AᵀPB s⁻¹ BᵀPA + Q, s = R + BᵀPB, in the lanes still
    iterating, with A_cl = A − B s⁻¹BᵀPA of the old P for the tangents. Returns how
    many lanes go on (fewer than max_iteration ran and |max(P⁺ − P)| > eps). Straight-line
    code on each lane's values, so LLVM vectorises the loop over the lanes."""
    b0, b1, b2, b3 = bd[0], bd[1], bd[2], bd[3]
    for j in range(LANES):
        p00, p01 = sv[(_P + 0) * LANES + j], sv[(_P + 1) * LANES + j]
        p02, p03 = sv[(_P + 2) * LANES + j], sv[(_P + 3) * LANES + j]
        p11, p12 = sv[(_P + 4) * LANES + j], sv[(_P + 5) * LANES + j]
        p13, p22 = sv[(_P + 6) * LANES + j], sv[(_P + 7) * LANES + j]
        p23, p33 = sv[(_P + 8) * LANES + j], sv[(_P + 9) * LANES + j]
        a00, a01 = sv[(_A + 0) * LANES + j], sv[(_A + 1) * LANES + j]
        a02, a03 = sv[(_A + 2) * LANES + j], sv[(_A + 3) * LANES + j]
        a10, a11 = sv[(_A + 4) * LANES + j], sv[(_A + 5) * LANES + j]
        a12, a13 = sv[(_A + 6) * LANES + j], sv[(_A + 7) * LANES + j]
        a20, a21 = sv[(_A + 8) * LANES + j], sv[(_A + 9) * LANES + j]
        a22, a23 = sv[(_A + 10) * LANES + j], sv[(_A + 11) * LANES + j]
        a30, a31 = sv[(_A + 12) * LANES + j], sv[(_A + 13) * LANES + j]
        a32, a33 = sv[(_A + 14) * LANES + j], sv[(_A + 15) * LANES + j]
        # M = P A
        m00 = p00 * a00 + p01 * a10 + p02 * a20 + p03 * a30
        m01 = p00 * a01 + p01 * a11 + p02 * a21 + p03 * a31
        m02 = p00 * a02 + p01 * a12 + p02 * a22 + p03 * a32
        m03 = p00 * a03 + p01 * a13 + p02 * a23 + p03 * a33
        m10 = p01 * a00 + p11 * a10 + p12 * a20 + p13 * a30
        m11 = p01 * a01 + p11 * a11 + p12 * a21 + p13 * a31
        m12 = p01 * a02 + p11 * a12 + p12 * a22 + p13 * a32
        m13 = p01 * a03 + p11 * a13 + p12 * a23 + p13 * a33
        m20 = p02 * a00 + p12 * a10 + p22 * a20 + p23 * a30
        m21 = p02 * a01 + p12 * a11 + p22 * a21 + p23 * a31
        m22 = p02 * a02 + p12 * a12 + p22 * a22 + p23 * a32
        m23 = p02 * a03 + p12 * a13 + p22 * a23 + p23 * a33
        m30 = p03 * a00 + p13 * a10 + p23 * a20 + p33 * a30
        m31 = p03 * a01 + p13 * a11 + p23 * a21 + p33 * a31
        m32 = p03 * a02 + p13 * a12 + p23 * a22 + p33 * a32
        m33 = p03 * a03 + p13 * a13 + p23 * a23 + p33 * a33
        # h = Bᵀ P A, s = R + Bᵀ P B
        h0 = b0 * m00 + b1 * m10 + b2 * m20 + b3 * m30
        h1 = b0 * m01 + b1 * m11 + b2 * m21 + b3 * m31
        h2 = b0 * m02 + b1 * m12 + b2 * m22 + b3 * m32
        h3 = b0 * m03 + b1 * m13 + b2 * m23 + b3 * m33
        w0 = p00 * b0 + p01 * b1 + p02 * b2 + p03 * b3
        w1 = p01 * b0 + p11 * b1 + p12 * b2 + p13 * b3
        w2 = p02 * b0 + p12 * b1 + p22 * b2 + p23 * b3
        w3 = p03 * b0 + p13 * b1 + p23 * b2 + p33 * b3
        inv_s = 1.0 / (r + b0 * w0 + b1 * w1 + b2 * w2 + b3 * w3)
        q0, q1 = sv[(_Q + 0) * LANES + j], sv[(_Q + 1) * LANES + j]
        q2, q3 = sv[(_Q + 2) * LANES + j], sv[(_Q + 3) * LANES + j]
        # P⁺ = Aᵀ P A − (Aᵀ P B) s⁻¹ (Bᵀ P A) + Q
        n00 = a00 * m00 + a10 * m10 + a20 * m20 + a30 * m30 - h0 * inv_s * h0 + q0
        n01 = a00 * m01 + a10 * m11 + a20 * m21 + a30 * m31 - h0 * inv_s * h1
        n02 = a00 * m02 + a10 * m12 + a20 * m22 + a30 * m32 - h0 * inv_s * h2
        n03 = a00 * m03 + a10 * m13 + a20 * m23 + a30 * m33 - h0 * inv_s * h3
        n11 = a01 * m01 + a11 * m11 + a21 * m21 + a31 * m31 - h1 * inv_s * h1 + q1
        n12 = a01 * m02 + a11 * m12 + a21 * m22 + a31 * m32 - h1 * inv_s * h2
        n13 = a01 * m03 + a11 * m13 + a21 * m23 + a31 * m33 - h1 * inv_s * h3
        n22 = a02 * m02 + a12 * m12 + a22 * m22 + a32 * m32 - h2 * inv_s * h2 + q2
        n23 = a02 * m03 + a12 * m13 + a22 * m23 + a32 * m33 - h2 * inv_s * h3
        n33 = a03 * m03 + a13 * m13 + a23 * m23 + a33 * m33 - h3 * inv_s * h3 + q3
        diff = max(
            max(max(n00 - p00, n01 - p01), max(n02 - p02, n03 - p03)),
            max(max(n11 - p11, n12 - p12), max(n13 - p13, n22 - p22)),
            max(n23 - p23, n33 - p33),
        )
        go = sv[_GO * LANES + j] > 0.0
        sv[(_P + 0) * LANES + j] = n00 if go else p00
        sv[(_P + 1) * LANES + j] = n01 if go else p01
        sv[(_P + 2) * LANES + j] = n02 if go else p02
        sv[(_P + 3) * LANES + j] = n03 if go else p03
        sv[(_P + 4) * LANES + j] = n11 if go else p11
        sv[(_P + 5) * LANES + j] = n12 if go else p12
        sv[(_P + 6) * LANES + j] = n13 if go else p13
        sv[(_P + 7) * LANES + j] = n22 if go else p22
        sv[(_P + 8) * LANES + j] = n23 if go else p23
        sv[(_P + 9) * LANES + j] = n33 if go else p33
        sv[_COUNT * LANES + j] += 1.0 if go else 0.0
        sv[_WENT * LANES + j] = 1.0 if go else 0.0
        sv[_GO * LANES + j] = 1.0 if (go and not last and abs(diff) > eps) else 0.0
        k0, k1, k2, k3 = h0 * inv_s, h1 * inv_s, h2 * inv_s, h3 * inv_s
        sv[(_KK + 0) * LANES + j] = k0
        sv[(_KK + 1) * LANES + j] = k1
        sv[(_KK + 2) * LANES + j] = k2
        sv[(_KK + 3) * LANES + j] = k3
        sv[(_ACL + 0) * LANES + j] = a00 - b0 * k0
        sv[(_ACL + 1) * LANES + j] = a01 - b0 * k1
        sv[(_ACL + 2) * LANES + j] = a02 - b0 * k2
        sv[(_ACL + 3) * LANES + j] = a03 - b0 * k3
        sv[(_ACL + 4) * LANES + j] = a10 - b1 * k0
        sv[(_ACL + 5) * LANES + j] = a11 - b1 * k1
        sv[(_ACL + 6) * LANES + j] = a12 - b1 * k2
        sv[(_ACL + 7) * LANES + j] = a13 - b1 * k3
        sv[(_ACL + 8) * LANES + j] = a20 - b2 * k0
        sv[(_ACL + 9) * LANES + j] = a21 - b2 * k1
        sv[(_ACL + 10) * LANES + j] = a22 - b2 * k2
        sv[(_ACL + 11) * LANES + j] = a23 - b2 * k3
        sv[(_ACL + 12) * LANES + j] = a30 - b3 * k0
        sv[(_ACL + 13) * LANES + j] = a31 - b3 * k1
        sv[(_ACL + 14) * LANES + j] = a32 - b3 * k2
        sv[(_ACL + 15) * LANES + j] = a33 - b3 * k3
    running = 0.0
    for j in range(LANES):
        running += sv[_GO * LANES + j]
    return running


@nb.njit(cache=True, error_model="numpy", inline="always")
def _tangent(sv, base, diag):
    """dP ← A_clᵀ dP A_cl + dQ for the tangent at rows ``base`` (dQ: 1 at P's row
    ``diag``), in the lanes that iterated this time. Inlined where ``base`` is a constant:
    every row then sits at a fixed offset, LLVM sees that the lanes are independent and
    vectorises."""
    for j in range(LANES):
        go = sv[_WENT * LANES + j] > 0.0
        c00, c01 = sv[(_ACL + 0) * LANES + j], sv[(_ACL + 1) * LANES + j]
        c02, c03 = sv[(_ACL + 2) * LANES + j], sv[(_ACL + 3) * LANES + j]
        c10, c11 = sv[(_ACL + 4) * LANES + j], sv[(_ACL + 5) * LANES + j]
        c12, c13 = sv[(_ACL + 6) * LANES + j], sv[(_ACL + 7) * LANES + j]
        c20, c21 = sv[(_ACL + 8) * LANES + j], sv[(_ACL + 9) * LANES + j]
        c22, c23 = sv[(_ACL + 10) * LANES + j], sv[(_ACL + 11) * LANES + j]
        c30, c31 = sv[(_ACL + 12) * LANES + j], sv[(_ACL + 13) * LANES + j]
        c32, c33 = sv[(_ACL + 14) * LANES + j], sv[(_ACL + 15) * LANES + j]
        p00, p01 = sv[(base + 0) * LANES + j], sv[(base + 1) * LANES + j]
        p02, p03 = sv[(base + 2) * LANES + j], sv[(base + 3) * LANES + j]
        p11, p12 = sv[(base + 4) * LANES + j], sv[(base + 5) * LANES + j]
        p13, p22 = sv[(base + 6) * LANES + j], sv[(base + 7) * LANES + j]
        p23, p33 = sv[(base + 8) * LANES + j], sv[(base + 9) * LANES + j]
        m00 = p00 * c00 + p01 * c10 + p02 * c20 + p03 * c30
        m01 = p00 * c01 + p01 * c11 + p02 * c21 + p03 * c31
        m02 = p00 * c02 + p01 * c12 + p02 * c22 + p03 * c32
        m03 = p00 * c03 + p01 * c13 + p02 * c23 + p03 * c33
        m10 = p01 * c00 + p11 * c10 + p12 * c20 + p13 * c30
        m11 = p01 * c01 + p11 * c11 + p12 * c21 + p13 * c31
        m12 = p01 * c02 + p11 * c12 + p12 * c22 + p13 * c32
        m13 = p01 * c03 + p11 * c13 + p12 * c23 + p13 * c33
        m20 = p02 * c00 + p12 * c10 + p22 * c20 + p23 * c30
        m21 = p02 * c01 + p12 * c11 + p22 * c21 + p23 * c31
        m22 = p02 * c02 + p12 * c12 + p22 * c22 + p23 * c32
        m23 = p02 * c03 + p12 * c13 + p22 * c23 + p23 * c33
        m30 = p03 * c00 + p13 * c10 + p23 * c20 + p33 * c30
        m31 = p03 * c01 + p13 * c11 + p23 * c21 + p33 * c31
        m32 = p03 * c02 + p13 * c12 + p23 * c22 + p33 * c32
        m33 = p03 * c03 + p13 * c13 + p23 * c23 + p33 * c33
        n00 = c00 * m00 + c10 * m10 + c20 * m20 + c30 * m30 + (1.0 if diag == 0 else 0.0)
        n01 = c00 * m01 + c10 * m11 + c20 * m21 + c30 * m31
        n02 = c00 * m02 + c10 * m12 + c20 * m22 + c30 * m32
        n03 = c00 * m03 + c10 * m13 + c20 * m23 + c30 * m33
        n11 = c01 * m01 + c11 * m11 + c21 * m21 + c31 * m31 + (1.0 if diag == 4 else 0.0)
        n12 = c01 * m02 + c11 * m12 + c21 * m22 + c31 * m32
        n13 = c01 * m03 + c11 * m13 + c21 * m23 + c31 * m33
        n22 = c02 * m02 + c12 * m12 + c22 * m22 + c32 * m32 + (1.0 if diag == 7 else 0.0)
        n23 = c02 * m03 + c12 * m13 + c22 * m23 + c32 * m33
        n33 = c03 * m03 + c13 * m13 + c23 * m23 + c33 * m33 + (1.0 if diag == 9 else 0.0)
        sv[(base + 0) * LANES + j] = n00 if go else p00
        sv[(base + 1) * LANES + j] = n01 if go else p01
        sv[(base + 2) * LANES + j] = n02 if go else p02
        sv[(base + 3) * LANES + j] = n03 if go else p03
        sv[(base + 4) * LANES + j] = n11 if go else p11
        sv[(base + 5) * LANES + j] = n12 if go else p12
        sv[(base + 6) * LANES + j] = n13 if go else p13
        sv[(base + 7) * LANES + j] = n22 if go else p22
        sv[(base + 8) * LANES + j] = n23 if go else p23
        sv[(base + 9) * LANES + j] = n33 if go else p33


@nb.njit(cache=True, inline="always")
def _entry(sv, base, j, i, m):
    """Entry (i, m) of the symmetric 4×4 stored as its upper triangle at rows ``base``."""
    if i > m:
        i, m = m, i
    e = m if i == 0 else (3 + m if i == 1 else (5 + m if i == 2 else 9))
    return sv[(base + e) * LANES + j]


@nb.njit(cache=True, error_model="numpy")
def _w(sv):
    """W = P A_cl with the P this iteration started from (for the model's tangents)."""
    for j in range(LANES):
        p00 = sv[(_POLD + 0) * LANES + j]
        p01 = sv[(_POLD + 1) * LANES + j]
        p02 = sv[(_POLD + 2) * LANES + j]
        p03 = sv[(_POLD + 3) * LANES + j]
        p11 = sv[(_POLD + 4) * LANES + j]
        p12 = sv[(_POLD + 5) * LANES + j]
        p13 = sv[(_POLD + 6) * LANES + j]
        p22 = sv[(_POLD + 7) * LANES + j]
        p23 = sv[(_POLD + 8) * LANES + j]
        p33 = sv[(_POLD + 9) * LANES + j]
        c00 = sv[(_ACL + 0) * LANES + j]
        c01 = sv[(_ACL + 1) * LANES + j]
        c02 = sv[(_ACL + 2) * LANES + j]
        c03 = sv[(_ACL + 3) * LANES + j]
        c10 = sv[(_ACL + 4) * LANES + j]
        c11 = sv[(_ACL + 5) * LANES + j]
        c12 = sv[(_ACL + 6) * LANES + j]
        c13 = sv[(_ACL + 7) * LANES + j]
        c20 = sv[(_ACL + 8) * LANES + j]
        c21 = sv[(_ACL + 9) * LANES + j]
        c22 = sv[(_ACL + 10) * LANES + j]
        c23 = sv[(_ACL + 11) * LANES + j]
        c30 = sv[(_ACL + 12) * LANES + j]
        c31 = sv[(_ACL + 13) * LANES + j]
        c32 = sv[(_ACL + 14) * LANES + j]
        c33 = sv[(_ACL + 15) * LANES + j]
        sv[(_W + 0) * LANES + j] = p00 * c00 + p01 * c10 + p02 * c20 + p03 * c30
        sv[(_W + 1) * LANES + j] = p00 * c01 + p01 * c11 + p02 * c21 + p03 * c31
        sv[(_W + 2) * LANES + j] = p00 * c02 + p01 * c12 + p02 * c22 + p03 * c32
        sv[(_W + 3) * LANES + j] = p00 * c03 + p01 * c13 + p02 * c23 + p03 * c33
        sv[(_W + 4) * LANES + j] = p01 * c00 + p11 * c10 + p12 * c20 + p13 * c30
        sv[(_W + 5) * LANES + j] = p01 * c01 + p11 * c11 + p12 * c21 + p13 * c31
        sv[(_W + 6) * LANES + j] = p01 * c02 + p11 * c12 + p12 * c22 + p13 * c32
        sv[(_W + 7) * LANES + j] = p01 * c03 + p11 * c13 + p12 * c23 + p13 * c33
        sv[(_W + 8) * LANES + j] = p02 * c00 + p12 * c10 + p22 * c20 + p23 * c30
        sv[(_W + 9) * LANES + j] = p02 * c01 + p12 * c11 + p22 * c21 + p23 * c31
        sv[(_W + 10) * LANES + j] = p02 * c02 + p12 * c12 + p22 * c22 + p23 * c32
        sv[(_W + 11) * LANES + j] = p02 * c03 + p12 * c13 + p22 * c23 + p23 * c33
        sv[(_W + 12) * LANES + j] = p03 * c00 + p13 * c10 + p23 * c20 + p33 * c30
        sv[(_W + 13) * LANES + j] = p03 * c01 + p13 * c11 + p23 * c21 + p33 * c31
        sv[(_W + 14) * LANES + j] = p03 * c02 + p13 * c12 + p23 * c22 + p33 * c32
        sv[(_W + 15) * LANES + j] = p03 * c03 + p13 * c13 + p23 * c23 + p33 * c33


@nb.njit(cache=True, error_model="numpy", inline="always")
def _model_terms(sv, base, da, e0, e1, e2, e3):
    """dP += Eᵀ W + Wᵀ E, E = dA − dB K (the iteration's K), for the model tangent at rows
    ``base`` whose dA_d sits at rows ``da`` and dB_d is (e0 … e3): with
    P⁺ = A_clᵀ P A_cl + Kᵀ R K + Q and K optimal, only A_cl moves with A and B at fixed K.
    Inlined where the rows are constants, so that LLVM vectorises the lanes."""
    for j in range(LANES):
        go = sv[(_WENT + 0) * LANES + j] > 0.0
        k0 = sv[(_KK + 0) * LANES + j]
        k1 = sv[(_KK + 1) * LANES + j]
        k2 = sv[(_KK + 2) * LANES + j]
        k3 = sv[(_KK + 3) * LANES + j]
        x00 = sv[(da + 0) * LANES + j] - e0 * k0
        x01 = sv[(da + 1) * LANES + j] - e0 * k1
        x02 = sv[(da + 2) * LANES + j] - e0 * k2
        x03 = sv[(da + 3) * LANES + j] - e0 * k3
        x10 = sv[(da + 4) * LANES + j] - e1 * k0
        x11 = sv[(da + 5) * LANES + j] - e1 * k1
        x12 = sv[(da + 6) * LANES + j] - e1 * k2
        x13 = sv[(da + 7) * LANES + j] - e1 * k3
        x20 = sv[(da + 8) * LANES + j] - e2 * k0
        x21 = sv[(da + 9) * LANES + j] - e2 * k1
        x22 = sv[(da + 10) * LANES + j] - e2 * k2
        x23 = sv[(da + 11) * LANES + j] - e2 * k3
        x30 = sv[(da + 12) * LANES + j] - e3 * k0
        x31 = sv[(da + 13) * LANES + j] - e3 * k1
        x32 = sv[(da + 14) * LANES + j] - e3 * k2
        x33 = sv[(da + 15) * LANES + j] - e3 * k3
        w00 = sv[(_W + 0) * LANES + j]
        w01 = sv[(_W + 1) * LANES + j]
        w02 = sv[(_W + 2) * LANES + j]
        w03 = sv[(_W + 3) * LANES + j]
        w10 = sv[(_W + 4) * LANES + j]
        w11 = sv[(_W + 5) * LANES + j]
        w12 = sv[(_W + 6) * LANES + j]
        w13 = sv[(_W + 7) * LANES + j]
        w20 = sv[(_W + 8) * LANES + j]
        w21 = sv[(_W + 9) * LANES + j]
        w22 = sv[(_W + 10) * LANES + j]
        w23 = sv[(_W + 11) * LANES + j]
        w30 = sv[(_W + 12) * LANES + j]
        w31 = sv[(_W + 13) * LANES + j]
        w32 = sv[(_W + 14) * LANES + j]
        w33 = sv[(_W + 15) * LANES + j]
        s = (
            x00 * w00
            + w00 * x00
            + x10 * w10
            + w10 * x10
            + x20 * w20
            + w20 * x20
            + x30 * w30
            + w30 * x30
        )
        sv[(base + 0) * LANES + j] += s if go else 0.0
        s = (
            x00 * w01
            + w00 * x01
            + x10 * w11
            + w10 * x11
            + x20 * w21
            + w20 * x21
            + x30 * w31
            + w30 * x31
        )
        sv[(base + 1) * LANES + j] += s if go else 0.0
        s = (
            x00 * w02
            + w00 * x02
            + x10 * w12
            + w10 * x12
            + x20 * w22
            + w20 * x22
            + x30 * w32
            + w30 * x32
        )
        sv[(base + 2) * LANES + j] += s if go else 0.0
        s = (
            x00 * w03
            + w00 * x03
            + x10 * w13
            + w10 * x13
            + x20 * w23
            + w20 * x23
            + x30 * w33
            + w30 * x33
        )
        sv[(base + 3) * LANES + j] += s if go else 0.0
        s = (
            x01 * w01
            + w01 * x01
            + x11 * w11
            + w11 * x11
            + x21 * w21
            + w21 * x21
            + x31 * w31
            + w31 * x31
        )
        sv[(base + 4) * LANES + j] += s if go else 0.0
        s = (
            x01 * w02
            + w01 * x02
            + x11 * w12
            + w11 * x12
            + x21 * w22
            + w21 * x22
            + x31 * w32
            + w31 * x32
        )
        sv[(base + 5) * LANES + j] += s if go else 0.0
        s = (
            x01 * w03
            + w01 * x03
            + x11 * w13
            + w11 * x13
            + x21 * w23
            + w21 * x23
            + x31 * w33
            + w31 * x33
        )
        sv[(base + 6) * LANES + j] += s if go else 0.0
        s = (
            x02 * w02
            + w02 * x02
            + x12 * w12
            + w12 * x12
            + x22 * w22
            + w22 * x22
            + x32 * w32
            + w32 * x32
        )
        sv[(base + 7) * LANES + j] += s if go else 0.0
        s = (
            x02 * w03
            + w02 * x03
            + x12 * w13
            + w12 * x13
            + x22 * w23
            + w22 * x23
            + x32 * w33
            + w32 * x33
        )
        sv[(base + 8) * LANES + j] += s if go else 0.0
        s = (
            x03 * w03
            + w03 * x03
            + x13 * w13
            + w13 * x13
            + x23 * w23
            + w23 * x23
            + x33 * w33
            + w33 * x33
        )
        sv[(base + 9) * LANES + j] += s if go else 0.0


@nb.njit(cache=True, error_model="numpy")
def _dare_block(
    nl, lo, ad, bd, qd, r, eps, max_iter, dirs, dad, dbd, sv, k_out, dk_out, dk_model, it_out
):  # fmt: skip
    """``SolveLQRProblem`` for speeds lo … lo+nl−1, one per lane, with the tangents
    dP/dQ(dirs[t], dirs[t]) (at most four) where ``dirs`` is non-empty, and along each
    model direction m (at most two) whose dA_d is dad[u, m] and dB_d dbd[m]."""
    nt = dirs.shape[0]
    nm = dbd.shape[0]
    d0 = _DIAG[dirs[0]] if nt > 0 else 0
    d1 = _DIAG[dirs[1]] if nt > 1 else 0
    d2 = _DIAG[dirs[2]] if nt > 2 else 0
    d3 = _DIAG[dirs[3]] if nt > 3 else 0
    for j in range(LANES):
        u = lo + min(j, nl - 1)  # unused lanes repeat the last speed
        for e in range(_NP):
            sv[(_P + e) * LANES + j] = 0.0
        for i in range(4):
            sv[(_P + _DIAG[i]) * LANES + j] = qd[u, i]
            sv[(_Q + i) * LANES + j] = qd[u, i]
            for c in range(4):
                sv[(_A + 4 * i + c) * LANES + j] = ad[u, i, c]
        sv[_COUNT * LANES + j] = 0.0
        sv[_GO * LANES + j] = 1.0 if max_iter > 0 and j < nl else 0.0
        for t in range(nt):
            for e in range(_NP):
                sv[(_T + t * _NP + e) * LANES + j] = 0.0
            sv[(_T + t * _NP + _DIAG[dirs[t]]) * LANES + j] = 1.0
        for t in range(nm):
            for e in range(_NP):
                sv[(_TM + t * _NP + e) * LANES + j] = 0.0
            for i in range(4):
                for c in range(4):
                    sv[(_DA + 16 * t + 4 * i + c) * LANES + j] = dad[u, t, i, c]
    iteration = 0
    running = 1.0 if max_iter > 0 else 0.0
    while running > 0.0:
        iteration += 1
        if nm > 0:
            for e in range(_NP * LANES):
                sv[_POLD * LANES + e] = sv[_P * LANES + e]
        running = _iterate(sv, bd, r, eps, iteration >= max_iter)
        if nt > 0:
            _tangent(sv, _T, d0)
        if nt > 1:
            _tangent(sv, _T + _NP, d1)
        if nt > 2:
            _tangent(sv, _T + 2 * _NP, d2)
        if nt > 3:
            _tangent(sv, _T + 3 * _NP, d3)
        if nm > 0:
            _w(sv)
            _tangent(sv, _TM, -1)
            _model_terms(sv, _TM, _DA, dbd[0, 0], dbd[0, 1], dbd[0, 2], dbd[0, 3])
        if nm > 1:
            _tangent(sv, _TM + _NP, -1)
            _model_terms(sv, _TM + _NP, _DA + 16, dbd[1, 0], dbd[1, 1], dbd[1, 2], dbd[1, 3])
    for j in range(nl):
        u = lo + j
        w = np.zeros(4)
        for i in range(4):
            for m in range(4):
                w[i] += _entry(sv, _P, j, i, m) * bd[m]
        inv_s = 1.0 / (r + w[0] * bd[0] + w[1] * bd[1] + w[2] * bd[2] + w[3] * bd[3])
        for c in range(4):  # K = s⁻¹ (Bᵀ P) A
            k_out[u, c] = inv_s * (
                w[0] * ad[u, 0, c] + w[1] * ad[u, 1, c] + w[2] * ad[u, 2, c] + w[3] * ad[u, 3, c]
            )
        it_out[u] = int(sv[_COUNT * LANES + j])
        for t in range(nt):  # dK = s⁻¹ Bᵀ dP A_cl
            e = np.zeros(4)
            for i in range(4):
                for m in range(4):
                    e[i] += _entry(sv, _T + t * _NP, j, i, m) * bd[m]
            for c in range(4):
                acc = 0.0
                for i in range(4):
                    acc += e[i] * (ad[u, i, c] - bd[i] * k_out[u, c])
                dk_out[u, c, t] = inv_s * acc
        for t in range(nm):  # dK = s⁻¹ (dBᵀ P A + Bᵀ dP A + Bᵀ P dA − ds K)
            e = np.zeros(4)  # dP B + P dB
            ds = 0.0  # d(Bᵀ P B) = dBᵀ P B + Bᵀ (dP B + P dB)
            for i in range(4):
                for m in range(4):
                    e[i] += _entry(sv, _TM + t * _NP, j, i, m) * bd[m]
                    e[i] += _entry(sv, _P, j, i, m) * dbd[t, m]
            for i in range(4):
                ds += dbd[t, i] * w[i] + bd[i] * e[i]
            for c in range(4):
                acc = -ds * k_out[u, c]
                for i in range(4):
                    acc += e[i] * ad[u, i, c] + w[i] * dad[u, t, i, c]
                dk_model[u, c, t] = inv_s * acc


@nb.njit(cache=True, nogil=True)
def gains(ad, bd, qd, r, eps, max_iter, dirs, dad, dbd, k_out, dk_out, dk_model, it_out):
    """K (U×4) for each speed's A_d (U×4×4) and diag Q (U×4), B_d and R shared; with
    dK/dQ(dirs[t], dirs[t]) into dk_out (U×4×T) for each t where ``dirs`` (at most four
    distinct entries) is non-empty, and dK along each model direction m into
    dk_model (U×4×M) from dA_d (dad, U×M×4×4) and dB_d (dbd, M×4), M at most two."""
    n = ad.shape[0]
    sv = np.empty(_ROWS * LANES)
    for lo in range(0, n, LANES):
        nl = min(LANES, n - lo)
        _dare_block(
            nl, lo, ad, bd, qd, r, eps, max_iter, dirs, dad, dbd, sv, k_out, dk_out, dk_model,
            it_out,
        )  # fmt: skip


@nb.njit(cache=True, nogil=True, error_model="numpy")
def gains_compound(ad, bd, qd, r, eps, max_iter, dirs, dad, dbd, k_out, dk_out, dk_model, it_out):
    """:func:`gains` for the compound model of a preview window (n = 4 + preview_window):
    A_c (U×n×n), B_c (n), diag Q_c (U×n), dA_c (U×M×n×n), dB_c (M×n); K and dK (U×n, U×n×T,
    U×n×M). The same iteration, stopping rule and tangents as the lanes' 4×4 code, one speed
    at a time on whole matrices (a preview window is rare; this is its general form)."""
    n_u, n = ad.shape[0], ad.shape[1]
    nt, nm = dirs.shape[0], dbd.shape[0]
    for u in range(n_u):
        a = ad[u]
        p = np.zeros((n, n))
        for i in range(n):
            p[i, i] = qd[u, i]
        dp = np.zeros((nt, n, n))
        for t in range(nt):
            dp[t, dirs[t], dirs[t]] = 1.0
        dpm = np.zeros((nm, n, n))
        count = 0
        diff = math.inf
        while count < max_iter and diff > eps:
            count += 1
            pa = p @ a
            pb = p @ bd
            h = bd @ pa  # Bᵀ P A
            inv_s = 1.0 / (r + bd @ pb)
            atpb = a.T @ pb  # Aᵀ P B
            nxt = a.T @ pa
            for i in range(n):
                for c in range(n):
                    nxt[i, c] -= atpb[i] * inv_s * h[c]
                nxt[i, i] += qd[u, i]
            diff = abs(np.max(nxt - p))
            kk = h * inv_s
            acl = a - np.outer(bd, kk)
            for t in range(nt):
                dp[t] = acl.T @ dp[t] @ acl
                dp[t, dirs[t], dirs[t]] += 1.0
            for t in range(nm):  # dP⁺ = A_clᵀ dP A_cl + Eᵀ P A_cl + A_clᵀ P E, E = dA − dB K
                e = dad[u, t] - np.outer(dbd[t], kk)
                w = p @ acl
                dpm[t] = acl.T @ dpm[t] @ acl + e.T @ w + w.T @ e
            p = nxt
        it_out[u] = count
        w = p @ bd
        inv_s = 1.0 / (r + bd @ w)
        k = (w @ a) * inv_s  # K = s⁻¹ (Bᵀ P) A
        k_out[u] = k
        acl = a - np.outer(bd, k)
        for t in range(nt):  # dK = s⁻¹ Bᵀ dP A_cl
            dk_out[u, :, t] = (bd @ dp[t] @ acl) * inv_s
        for t in range(nm):  # dK = s⁻¹ (dBᵀ P A + Bᵀ dP A + Bᵀ P dA − ds K)
            e = dpm[t] @ bd + p @ dbd[t]
            ds = dbd[t] @ w + bd @ e
            dk_model[u, :, t] = (e @ a + w @ dad[u, t] - ds * k) * inv_s


@nb.njit(cache=True, inline="always")
def _lower_bound(times_lo, count, j, ts, t):
    """First row (from 0) whose relative time (tick − j)·ts ≥ t, as std::lower_bound."""
    lo, hi = 0, count
    while lo < hi:
        mid = (lo + hi) // 2
        if (times_lo + mid - j) * ts < t:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, inline="always")
def _nearest_by_time(times_lo, count, j, ts, t, forward_only):
    """``QueryNearestPointByRelativeTime`` on a trajectory of ``count`` rows whose first
    is at tick ``times_lo``."""
    i = _lower_bound(times_lo, count, j, ts, t)
    if i == 0:
        return 0
    if i == count:
        return i - 1
    if forward_only:
        return i
    if (times_lo + i - j) * ts - t < t - (times_lo + i - 1 - j) * ts:
        return i
    return i - 1


@nb.njit(cache=True, inline="always")
def _normalize_angle(angle):
    a = np.fmod(angle + math.pi, 2.0 * math.pi)  # C fmod
    if a < 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@nb.njit(cache=True, nogil=True)
def closed_loop(
    cfg, base, v_ctrl, v_mid, theta_mid, path, ptick, lo, hi, speed, k, dk_q, dk_model,
    source, chain, dkv, dinv_cr, xi0, grid, tangent, dead_column, tau_column,
):  # fmt: skip
    """:func:`~.loop.reference_loop` compiled; with P = len(source) > 0 also the tangents.

    base (M−1×3): the path's x, y, θ at the car's s; path (N×5): the trajectory points'
    x, y, θ, κ, v; lo/hi their rows per tick, ptick their ticks; speed (M−1) the row of
    each tick's held speed in k (U×4). grid (M×5) gets [d, ψ, v_y, r, δ] per tick and
    tangent (M×5×P) their derivatives. dK/dp of column p: dk_q[u, :, source[p]] ·
    chain[p, u] where source[p] ≥ 0 (a tangent by a Q entry), dk_model[u, :, −1 −
    source[p]] where it is −1 or −2 (by cf or cr), else 0; dkv, dinv_cr (P): the
    derivatives of the feed-forward's kv and 1/cr; ``dead_column``/``tau_column``: the
    columns of the plant's dead time and lag (−1: not asked).
    """
    m_ticks = grid.shape[0]
    n_p = source.shape[0]
    dku = np.zeros(4)
    ts = cfg[C_TS]
    scale = cfg[C_SCALE]
    sr, smax = cfg[C_STEER_RATIO], cfg[C_MAX_DEGREE]
    wb, kv, lf, lr, mass, cr = (
        cfg[C_WHEELBASE],
        cfg[C_KV],
        cfg[C_LF],
        cfg[C_LR],
        cfg[C_MASS],
        cfg[C_CR],
    )
    low_bound, low_window = cfg[C_LOW_BOUND], cfg[C_LOW_WINDOW]
    forward_only = cfg[C_FORWARD_ONLY] > 0.0
    den0, den1, den2 = cfg[C_DEN0], cfg[C_DEN1], cfg[C_DEN2]
    num0, num1, num2 = cfg[C_NUM0], cfg[C_NUM1], cfg[C_NUM2]
    lag_steps = int(cfg[C_LAG_STEPS])
    alpha, decay, max_steer = cfg[C_LAG_ALPHA], cfg[C_DECAY], cfg[C_MAX_STEER]
    pm, piz, plf, plr = cfg[C_PLANT_MASS], cfg[C_PLANT_IZ], cfg[C_PLANT_LF], cfg[C_PLANT_LR]
    pcf, pcr = cfg[C_PLANT_CF], cfg[C_PLANT_CR]
    delta0 = cfg[C_DELTA0]
    width = 1 + n_p
    # column 0 the value, 1.. its tangents
    state = np.zeros((5, width))  # d, ψ, v_y, r, δ
    for r_ in range(4):
        state[r_, 0] = xi0[r_]
    state[4, 0] = delta0
    history = np.empty((m_ticks, width))  # the wheel-angle commands sent
    fx = np.zeros((3, width))  # the Butterworth filter's x and y values, newest first
    fy = np.zeros((3, width))
    percent0 = delta0 * scale
    for i in range(3):
        fx[i, 0] = percent0
        fy[i, 0] = percent0
    pre = np.zeros(width)
    pre[0] = percent0
    inner = np.zeros(width)  # the lead-lag's previous inner state
    x = np.zeros((4, width))
    errors = np.zeros((2, width))  # the lateral and heading errors, with their tangents
    filtering = cfg[C_ERROR_FILTER] > 0.0
    window = int(cfg[C_FILTER_WINDOW]) if filtering else 1
    lateral_window = np.zeros((window, width))
    heading_window = np.zeros((window, width))
    lateral_filter = np.zeros(3)  # values held, oldest row, the source's running sum
    heading_filter = np.zeros(3)
    steer = np.zeros(width)
    newer = np.zeros(width)
    new_delta = np.zeros(width)
    for c in range(5):
        grid[0, c] = state[c, 0]
        for p in range(n_p):
            tangent[0, c, p] = 0.0
    for j in range(m_ticks - 1):
        v = v_ctrl[j]
        d, psi = state[0, 0], state[1, 0]
        thr = base[j, 2]
        sin_r, cos_r = math.sin(thr), math.cos(thr)
        px = base[j, 0] - d * sin_r
        py = base[j, 1] + d * cos_r
        yaw = psi - math.pi / 2
        qw, qz = math.cos(yaw / 2), math.sin(yaw / 2)
        shift = cfg[C_COM_SHIFT]
        com_x = -2.0 * qw * qz * shift + px  # the quaternion's rotation of (0, lr, 0)
        com_y = (1.0 - 2.0 * qz * qz) * shift + py
        # ComputeLateralErrors: the nearest point by position
        row0, count = lo[j], hi[j] - lo[j]
        best, best_d = 0, math.inf
        for i in range(count):
            dx = path[row0 + i, 0] - com_x
            dy = path[row0 + i, 1] - com_y
            dist = dx * dx + dy * dy
            if dist < best_d:
                best, best_d = i, dist
        tx, ty = path[row0 + best, 0], path[row0 + best, 1]
        ttheta, tkappa, tv = path[row0 + best, 2], path[row0 + best, 3], path[row0 + best, 4]
        dx, dy = com_x - tx, com_y - ty
        cos_t, sin_t = math.cos(ttheta), math.sin(ttheta)
        errors[0, 0] = cos_t * dy - sin_t * dx
        errors[1, 0] = _normalize_angle(psi - ttheta)
        for c in range(1, width):  # their tangents: the matched point held
            dcx = -state[0, c] * sin_r - shift * math.cos(yaw) * state[1, c]
            dcy = state[0, c] * cos_r - shift * math.sin(yaw) * state[1, c]
            errors[0, c] = cos_t * dcy - sin_t * dcx
            errors[1, c] = state[1, c]
        if filtering:  # the navigation-mode error filter, on whatever the mode
            _mean_filter(lateral_window, lateral_filter, errors[0])
            _mean_filter(heading_window, heading_filter, errors[1])
        lateral_error, heading_error = errors[0, 0], errors[1, 0]
        speed_abs = abs(v)
        if speed_abs >= low_bound:
            station = cfg[C_LOOKAHEAD_HIGH]
        elif speed_abs < low_bound - low_window:
            station = cfg[C_LOOKAHEAD_LOW]
        else:
            station = _lerp(
                cfg[C_LOOKAHEAD_LOW], low_bound - low_window, cfg[C_LOOKAHEAD_HIGH], low_bound,
                speed_abs,
            )  # fmt: skip
        times_lo = ptick[row0]
        ahead = _nearest_by_time(
            times_lo,
            count,
            j,
            ts,
            (times_lo + best - j) * ts + station / (max(speed_abs, 0.1) * math.cos(heading_error)),
            forward_only,
        )
        heading_fb = _normalize_angle(heading_error + ttheta - path[row0 + ahead, 2])
        sin_h, cos_h = math.sin(heading_error), math.cos(heading_error)
        lateral_fb = lateral_error + station * sin_h
        look = cfg[C_LOOK_AHEAD_BACK] > 0.0
        x[0, 0] = lateral_fb if look else lateral_error
        x[1, 0] = v * sin_h
        x[2, 0] = heading_fb if look else heading_error
        x[3, 0] = state[3, 0] - tkappa * tv
        # their tangents: the look-ahead point held
        for c in range(1, width):
            dlat, dhead = errors[0, c], errors[1, c]
            x[0, c] = dlat + station * cos_h * dhead if look else dlat
            x[1, c] = v * cos_h * dhead
            x[2, c] = dhead
            x[3, c] = state[3, c]
        u = speed[j]
        k0, k1, k2, k3 = k[u, 0], k[u, 1], k[u, 2], k[u, 3]
        kx = k0 * x[0, 0] + k1 * x[1, 0] + k2 * x[2, 0] + k3 * x[3, 0]
        feedback = -kx * 180 / math.pi * sr / smax * 100
        ff_term = lr * tkappa - lf * mass * v * v * tkappa / 2 / cr / wb
        feedforward = (
            (wb * tkappa + kv * v * v * tkappa - k2 * ff_term) * 180 / math.pi * sr / smax * 100
        )
        conv = 180 / math.pi * sr / smax * 100
        steer[0] = feedback + feedforward
        for c in range(1, width):
            p = c - 1
            src = source[p]  # dK/dp: a Q tangent times its chain, a model tangent, or 0
            for i in range(4):
                if src >= 0:
                    dku[i] = dk_q[u, i, src] * chain[p, u]
                elif src > NO_GAIN:
                    dku[i] = dk_model[u, i, -1 - src]
                else:
                    dku[i] = 0.0
            dkx = (
                dku[0] * x[0, 0] + dku[1] * x[1, 0] + dku[2] * x[2, 0] + dku[3] * x[3, 0]
                + k0 * x[0, c] + k1 * x[1, c] + k2 * x[2, c] + k3 * x[3, c]
            )  # fmt: skip
            dff_term = -lf * mass * v * v * tkappa / 2 / wb * dinv_cr[p]
            steer[c] = (
                -dkx * conv + (dkv[p] * v * v * tkappa - dku[2] * ff_term - k2 * dff_term) * conv
            )
        # the lead-lag augment below the switch speed
        if cfg[C_LEADLAG] > 0.0 and (cfg[C_AUGMENT_HIGH] > 0.0 or speed_abs < low_bound):
            blend = 1.0  # lerp(a, t0, 0, t1, t) = a (1 − (t − t0)/(t1 − t0))
            saturated = False
            if speed_abs > low_bound - low_window and abs(low_window) > 1.0e-10:
                blend = 1.0 - (speed_abs - (low_bound - low_window)) / low_window
            for c in range(width):
                error = -x[0, c]
                if cfg[C_LL_UNITY] > 0.0:
                    out = error
                else:
                    value = (error - inner[c] * cfg[C_LL_KD0]) / cfg[C_LL_KD1]
                    if c == 0:
                        clamped = min(max(value, -cfg[C_LL_SAT]), cfg[C_LL_SAT])
                        saturated = clamped != value
                        value = clamped
                    elif saturated:
                        value = 0.0
                    out = value * cfg[C_LL_KN1] + inner[c] * cfg[C_LL_KN0]
                    inner[c] = value
                augment = out * 180 / math.pi * sr / smax * 100
                if speed_abs > low_bound - low_window:
                    if c == 0:
                        augment = _lerp(augment, low_bound - low_window, 0.0, low_bound, speed_abs)
                    else:
                        augment *= blend
                steer[c] += augment
        # the lateral-acceleration limit
        if cfg[C_STEER_LIMIT] > 0.0:
            ratio = cfg[C_MAX_LAT_ACC] * wb / (v * v) if v != 0.0 else math.inf
            limit = math.atan(ratio) * sr * 180 / math.pi / smax * 100
        else:
            limit = 100.0
        if steer[0] > limit or steer[0] < -limit:
            steer[0] = min(max(steer[0], -limit), limit)
            for c in range(1, width):
                steer[c] = 0.0
        # the Butterworth low-pass (dead zone 0), then ±100 %
        for c in range(width):
            fx[2, c] = fx[1, c]
            fx[1, c] = fx[0, c]
            fx[0, c] = steer[c]
            xside = fx[0, c] * num0 + fx[1, c] * num1 + fx[2, c] * num2
            yside = fy[0, c] * den1 + fy[1, c] * den2
            y = (xside - yside) / den0 if abs(den0) > K_DOUBLE_EPSILON else 0.0
            fy[2, c] = fy[1, c]
            fy[1, c] = fy[0, c]
            fy[0, c] = y
            steer[c] = y
        if steer[0] > 100.0 or steer[0] < -100.0:
            steer[0] = min(max(steer[0], -100.0), 100.0)
            for c in range(1, width):
                steer[c] = 0.0
        if abs(v) < cfg[C_LOCK_SPEED]:  # gear drive, complete auto drive
            for c in range(width):
                steer[c] = pre[c]
        rate = cfg[C_RATE_DIFF]
        if steer[0] < pre[0] - rate or steer[0] > pre[0] + rate:
            target = min(max(steer[0], pre[0] - rate), pre[0] + rate)
            for c in range(width):
                steer[c] = pre[c]
            steer[0] = target
        for c in range(width):
            pre[c] = steer[c]
            history[j, c] = steer[c] / scale
        # the actuator: the command sent dead_time earlier, the lag, the limit
        i_new, i_old = j - lag_steps, j - lag_steps - 1
        for c in range(width):
            first = delta0 if c == 0 else 0.0
            cmd_new = history[i_new, c] if i_new >= 0 else first
            cmd_old = history[i_old, c] if i_old >= 0 else first
            newer[c] = (1.0 - alpha) * cmd_new + alpha * cmd_old
        for c in range(width):
            p = c - 1
            if c > 0 and p == dead_column:  # dα/dT = 1/ts, right-sided
                cmd_new = history[i_new, 0] if i_new >= 0 else delta0
                cmd_old = history[i_old, 0] if i_old >= 0 else delta0
                newer[c] += (cmd_old - cmd_new) / ts
        for c in range(width):
            new_delta[c] = newer[c] + (state[4, c] - newer[c]) * decay
            if c > 0 and c - 1 == tau_column:  # d exp(−ts/τ)/dτ = exp(−ts/τ) ts/τ²
                tau = cfg[C_PLANT_TAU]
                new_delta[c] += (state[4, 0] - newer[0]) * decay * ts / (tau * tau)
        if new_delta[0] > max_steer or new_delta[0] < -max_steer:
            new_delta[0] = min(max(new_delta[0], -max_steer), max_steer)
            for c in range(1, width):
                new_delta[c] = 0.0
        # the dynamic bicycle over the period
        vp = max(v_mid[j], cfg[C_PLANT_MIN_SPEED])
        a00 = -(pcf + pcr) / (pm * vp)
        a01 = (plr * pcr - plf * pcf) / (pm * vp) - vp
        a10 = (plr * pcr - plf * pcf) / (piz * vp)
        a11 = -(plf * plf * pcf + plr * plr * pcr) / (piz * vp)
        b0, b1 = pcf / pm, plf * pcf / piz
        h = 0.5 * ts
        l00, l01, l10, l11 = 1.0 - h * a00, -h * a01, -h * a10, 1.0 - h * a11
        det = l00 * l11 - l01 * l10
        rel, lateral0 = 0.0, 0.0
        for c in range(width):  # the value first: the tangents' d reads its rel and v_y − lr r
            vy, r_ = state[2, c], state[3, c]
            both = state[4, c] + new_delta[c]
            rhs0 = vy + h * (a00 * vy + a01 * r_) + h * b0 * both
            rhs1 = r_ + h * (a10 * vy + a11 * r_) + h * b1 * both
            vy_new = (l11 * rhs0 - l01 * rhs1) / det
            r_new = (l00 * rhs1 - l10 * rhs0) / det
            psi_new = state[1, c] + h * (r_ + r_new)
            lateral = 0.5 * (vy + vy_new) - plr * (0.5 * (r_ + r_new))
            if c == 0:
                rel = 0.5 * (state[1, 0] + psi_new) - theta_mid[j]
                lateral0 = lateral
                d_new = state[0, 0] + ts * (v_mid[j] * math.sin(rel) + lateral * math.cos(rel))
            else:
                drel = 0.5 * (state[1, c] + psi_new)
                d_new = state[0, c] + ts * (
                    (v_mid[j] * math.cos(rel) - lateral0 * math.sin(rel)) * drel
                    + lateral * math.cos(rel)
                )
            state[0, c] = d_new
            state[1, c] = psi_new
            state[2, c] = vy_new
            state[3, c] = r_new
            state[4, c] = new_delta[c]
        for c in range(5):
            grid[j + 1, c] = state[c, 0]
            for p in range(n_p):
                tangent[j + 1, c, p] = state[c, 1 + p]


@nb.njit(cache=True)
def _mean_filter(window, held, values):
    """``MeanFilter::Update`` of values[0] in place: the mean of the last ``len(window)``
    values without their smallest and largest once it holds 3 (the source's running sum,
    its min and max queues keep the oldest of equal values), and of values[1:], the
    tangents, the same mean of theirs (the derivative almost everywhere). ``held``: the
    count, the oldest row of the ring ``window`` and the running sum."""
    size, width = window.shape[0], window.shape[1]
    n, oldest = int(held[0]), int(held[1])
    if n == size:
        held[2] -= window[oldest, 0]
        oldest = (oldest + 1) % size
        n -= 1
    row = (oldest + n) % size
    for c in range(width):
        window[row, c] = values[c]
    held[2] += values[0]
    n += 1
    held[0], held[1] = n, oldest
    low = high = oldest
    for i in range(1, n):
        row = (oldest + i) % size
        if window[row, 0] < window[low, 0]:
            low = row
        if window[row, 0] > window[high, 0]:
            high = row
    for c in range(width):
        total = held[2]  # the value's: the source's running sum
        if c > 0:
            total = 0.0
            for i in range(n):
                total += window[(oldest + i) % size, c]
        if n > 2:
            values[c] = (total - window[low, c] - window[high, c]) / float(n - 2)
        else:
            values[c] = total / float(n)


@nb.njit(cache=True, inline="always")
def _lerp(x0, t0, x1, t1, t):
    if abs(t1 - t0) <= 1.0e-10:
        return x0
    return x0 + (t - t0) / (t1 - t0) * (x1 - x0)
