"""The compiled planner: condensed QP in v-scaled form, dual active-set solve, adjoint derivative.

All compiled code lives in this one file because numba's on-disk cache watches
only the file of each cached function: split files could pair new code with a
stale cache.

Condensing. With S(v) = diag(v², v, 1, 1), A(v) = S Ā S⁻¹ and B(v) = S B̄ where
Ā, B̄ are the matrices at v = 1, so the rows of Γ for state c are s_c·Γ̄_c with
Γ̄_c the lower-triangular Toeplitz matrix of (Āᵐ B̄)_c. Hence

    H = 2(w_d v⁴ M_d + w_θ v² M_θ + w_κ M_κ + w_κ̇ M_κ̇ + w_u I),  M_c = Γ̄_cᵀ Γ̄_c,

four constant N×N matrices per Ts, and Γ U, Γᵀ y are Toeplitz sums.

Solving. Most steps are solved by Riccati recursions over the horizon
(:func:`riccati`): the unconstrained optimum, and a primal-dual active-set method
on the input bounds around it (a primal one where that cycles), accepted when
its KKT conditions hold and no state bound is active; that is about 5 k flops a
pass, accurate without refinement,
and 2 µs a step on the test track against 15.7 µs for the condensed solve. The
rest (a state bound active, or no optimum in the passes allowed) go to the
condensed dual method below, warm-started from the same working set; a step after one
with a state bound active goes there after the first pass, without more passes to settle
the held inputs (:func:`_holds_state_row`). Up to
LANES weight sets advance in lockstep and share each sample's first Riccati
pass, one set per SIMD lane (:func:`closed_loops`).

The condensed QP is solved in the reference's Jacobi-scaled variables x = U/D,
D = diag(H)^(-1/2), by the Goldfarb–Idnani dual active-set method, warm-started
from the previous sample's working set. Each working set is factorised (N is
small; the QR keeps the columns of the last factorisation that are still valid):
box constraints fix their input, the active state rows go through a Householder
QR of their normals (null-space method) and the reduced Hessian ZᵀGZ through
Cholesky, which stays accurate although H has a condition number of about 1e12.
The final working set is re-solved exactly (like the reference's
``polish_on_active_set``), its KKT conditions are checked before the answer is
used, and one step of iterative refinement with the KKT residual formed in
double-double (exact FMA products) makes U accurate to about ε|U| rather than
cond(H)·ε ≈ 1e-5: J is then smooth in p down to ~1e-13, so that central
differences and line searches see its slope, not rounding noise. State rows
that cannot bind for any input in the box are dropped (θ's ±1000 rad, and most
others); a row that cannot be met for any input proves the QP infeasible. All
constraints are written aᵢᵀx ≥ bᵢ with ‖aᵢ‖ = 1.

Beyond the envelope. Where the hard QP is infeasible, the reference's softened
QP (one slack per state component, ρ = soft_penalty · max p) is solved by the
same dual method in N + 4 variables (:func:`plan_soft`), the slacks scaled like
the inputs so that its Hessian is diag(G, I); u₀'s derivative likewise
(:func:`derivative_soft`). There the working sets are vertices or nearly, and each
change of one input bound would refactorise the null-space QR, so both QPs' working
sets are searched first with Goldfarb–Idnani's own factorisation (J and R updated
by Givens rotations, O(n²) a change: :func:`_gi_working_set`). The hard QP's dual method
above starts from that set, which verifies and polishes it (and goes on where it is not
optimal, or proves the QP infeasible). The softened QP, which is not refined, takes the
search's answer after one step of iterative refinement on the search's own factorisation
where the KKT conditions then hold (:func:`_gi_polish`; no refactorisation, and U within
~1e-14 of the null-space method's solve on the city drive's corners, 1e-8 along G's
weakest directions; u₀'s derivative on the same factorisation), else the dual method's.
A step after a softened one is most likely beyond the envelope still: it skips the
Riccati path (no pass where every set in the lanes is beyond it, no settling), solves
the softened QP first and takes its multipliers as a Farkas certificate that the hard
QP is infeasible (:func:`plan_beyond`), so proving it costs no hard solve; where they
prove nothing the hard QP decides, as before.

Derivative. On the final working set, u₀ is differentiated through the KKT
system with one adjoint solve, H ŷ = e₀ + Σ μ̂ᵢ cᵢ, cᵢᵀŷ = 0: then
du₀ = −ŷᵀ(∂H U + ∂g) − Σ μ̂ᵢ ∂βᵢ, which is −2 (Γ_c ŷ)ᵀ(X_c − R_c) for the four
state weights, −2 ŷᵀU for w_u, and a Horner sum over Aⁿ for x₀.

Constraint indices within one QP: j < N is Uⱼ ≥ u_min, N ≤ i < 2N is U_{i−N} ≤
u_max, 2N + k is candidate state row k. Global ids (kept between samples) use
2N + r for the lower and 6N + r for the upper bound of state row r = 4n + c.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

OPTIMAL, INFEASIBLE, NUMERICAL = 0, 1, 2
DIVERGED = 3  # the step was taken and left the corridor |d| ≤ Consts.bounds[11]: the run ends
N_SLACKS = 4  # the softened QP's slacks, one per state component

_DEP_FACTOR = 1e-10  # a unit normal with less left after projection is dependent
_DEP_ADD = 1e-9  # the dual method does not add a normal with less than this left
_FEAS = 1e-9  # primal tolerance, times 1 + |bound| in physical units
_NEG = 1e-12  # warm start: multipliers below −_NEG·scale leave the working set
_KKT_DUAL = 1e-7  # final check on multipliers, relative (as in the reference's polish)
_PDAS_PASSES = 8  # Riccati passes of the primal-dual active-set method before the primal one

# The Riccati path's lanes: LANES weight sets side by side, quantity by quantity, in one
# flat array (``make_lanes``). Stage i's block holds, each LANES wide: the gains K_i (4),
# k_i, s_i, PB (4), Bᵀp, u_i, the predicted x_{i+1} (4) and the held flag (+1 at u_min,
# −1 at u_max, 0 free). After the N blocks, the lanes' own: P (its upper triangle, 10),
# p (4), x₀ (4) and the weights (5). Offsets that are constants apart let LLVM prove
# the lanes independent and vectorise the loops over them.
LANES = 16
_LG, _LK, _LS, _LPB, _LBP, _LU, _LXP, _LFIX = 0, 4, 5, 6, 10, 11, 12, 16
_NQ = 17
_LPM, _LPV, _LX0, _LWT = 0, 10, 14, 18
_NS = 23
LANE_U = _LU  # read by tests

# Compiled functions take few, packed arrays: numba's compile time grows with every
# array passed, and per call every array costs a reference count.
Consts = namedtuple("Consts", "toeplitz mats bounds")
Consts.__doc__ = """Per-settings data: ``toeplitz`` (3×4×N) holds Γ̄'s Toeplitz columns and the
positive and negative parts of its cumulative row sums, ``mats`` (4×N×N) M_c, and
``bounds`` x_min (4), x_max (4), u_min, u_max, Ts, the corridor on |d|, soft_penalty."""

PlantArrays = namedtuple("PlantArrays", "kind f g src const rate df dg dconst")
PlantArrays.__doc__ = """The plant for the compiled loop: ``kind`` 0 ideal (the other fields empty),
1 delay_lag with the per-step maps of ``components.plants.PlantData`` and their
derivatives by the Q tuned plant parameters (the last Q columns of the sensitivities)."""

Work = namedtuple("Work", "fm fv iv ca sx rm")
Work.__doc__ = """Scratch of one QP solve, allocated once per run: N×N matrices ``fm``, float
vectors ``fv``, int vectors ``iv`` (rows named by the constants below), candidate
row normals ``ca`` (8N×N), N×4 state-shaped ``sx`` (free response, predicted X,
double-double scratch) and 4×4 ``rm`` (a step's A)."""

# fm: scaled Hessian G, Householder vectors, R, QᵀG_FF Q or Z (_factor's scratch), Cholesky
# factor of ZᵀG Z
_G, _VR, _RR, _GT, _LO = range(5)
# fv: scaled gradient q, D, candidate rows' b, tolerance, ν; scaled input bounds and their
# tolerance; working-set multipliers; iterate, step, step multipliers, step gradient; U;
# derivative; fixed inputs' values; Householder β; scratch; last solve's multipliers;
# zeros; refinement: row residuals (by candidate) and stationarity residual; _solve's
# gradient and reduced step
(_Q, _DSC, _CB, _CTOL, _CNU, _LBT, _UBT, _BTOL, _UACT, _X, _Z, _R, _QD, _U, _DERIV,
 _XFIX, _BETA, _T, _XI, _UG, _UB, _ZERO, _RHO, _RES, _GR, _DZ) = range(26)  # fmt: skip
# iv: candidates' global ids, global id → candidate, working set, fixed inputs (±1),
# free inputs F, general rows' positions in the working set, candidate in working set; the
# last factorisation's free inputs and factorised rows (for _factor's reuse); each candidate
# row's nonzeros: its leading inputs (the stages up to its own) and its slack (−1: none)
_CID, _CMAP, _ACT, _FIXED, _FIDX, _GEN, _INACT, _PFID, _PGEN, _STATE, _CLEN, _CSLK = range(12)
_BY_SEARCH = 0  # _STATE's entry: the final working set is the search's, polished on its
# factorisation (the derivative then reads that one), not the null-space method's
# sx: free response, predicted X, X − R in double-double (hi, lo), double-double scratch
_FREE, _XP, _XDH, _XDL, _ACH, _ACL = range(6)
ACT, DSC, CNU, UACT, U, XP = _ACT, _DSC, _CNU, _UACT, _U, _XP  # read by solve_qp
DERIV = _DERIV  # read by tests


def make_work(n: int) -> Work:
    """Scratch for an N-input QP (at most 8N candidate state rows, 9 derivative entries)."""
    iv = np.zeros((12, 10 * n), dtype=np.int64)
    iv[_CMAP] = -1
    iv[_PFID] = -1
    return Work(
        fm=np.zeros((5, n, n)),
        fv=np.zeros((26, max(8 * n, 9))),  # 8N candidate rows; DERIV has 9 entries
        iv=iv,
        ca=np.zeros((8 * n, n)),
        sx=np.zeros((6, n, 4)),
        rm=np.zeros((1, 4, 4)),
    )


@njit(cache=True)
def _cholesky(m: np.ndarray, off: int, n: int, lo: np.ndarray) -> bool:
    """Lower Cholesky factor of m[off:off+n, off:off+n] into lo; False if not positive definite."""
    for j in range(n):
        s = m[off + j, off + j]
        for k in range(j):
            s -= lo[j, k] * lo[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        lo[j, j] = d
        for i in range(j + 1, n):
            s = m[off + i, off + j]
            for k in range(j):
                s -= lo[i, k] * lo[j, k]
            lo[i, j] = s / d
    return True


@njit(cache=True)
def _cholesky_solve(lo: np.ndarray, n: int, b: np.ndarray, off: int) -> None:
    """b[off:off+n] ← (L Lᵀ)⁻¹ b[off:off+n]."""
    for i in range(n):
        s = b[off + i]
        for k in range(i):
            s -= lo[i, k] * b[off + k]
        b[off + i] = s / lo[i, i]
    for i in range(n - 1, -1, -1):
        s = b[off + i]
        for k in range(i + 1, n):
            s -= lo[k, i] * b[off + k]
        b[off + i] = s / lo[i, i]


@njit(cache=True)
def _reflect(vr: np.ndarray, beta: np.ndarray, k: int, nf: int, y: np.ndarray) -> None:
    """y[k:nf] ← (I − β vvᵀ) y[k:nf] with the k-th Householder vector."""
    s = 0.0
    for i in range(k, nf):
        s += vr[i, k] * y[i]
    s *= beta[k]
    for i in range(k, nf):
        y[i] -= s * vr[i, k]


@intrinsic
def _fma(typingctx, a, b, c):
    """a·b + c with one rounding (llvm.fma; libm's exact fma where the CPU has none)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fnty = ir.FunctionType(f64, [f64, f64, f64])
        fn = builder.module.declare_intrinsic("llvm.fma", [f64], fnty)
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True)
def _two_sum(a: float, b: float) -> tuple[float, float]:
    """s + e = a + b exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True)
def _dd_acc(hi: float, lo: float, a: float, x: float) -> tuple[float, float]:
    """(hi, lo) + a·x in double-double: the product exactly by FMA, the sum by two_sum."""
    p = a * x
    s, err = _two_sum(hi, p)
    return s, lo + err + _fma(a, x, -p)


@njit(cache=True)
def _factor(m: int, n: int, w: Work) -> tuple[int, int, int]:
    """Factorise the working set act[:m]; returns (status, nf, mg).

    status −1: ok; k ≥ 0: act[k] is a general row dependent on the others; −2:
    the reduced Hessian is not positive definite. The QR keeps the leading columns
    of the last factorisation that are still its own (the same free inputs, the same
    leading rows): the dual method's usual change, adding a row, costs one column.
    The reduced Hessian ZᵀG_FF Z is formed from Z itself where few directions are
    left (beyond the envelope most working sets are vertices), else by reflecting G.
    """
    act, fixed, fidx, gen = w.iv[_ACT], w.iv[_FIXED], w.iv[_FIDX], w.iv[_GEN]
    vr, rr, beta, ca = w.fm[_VR], w.fm[_RR], w.fv[_BETA], w.ca
    lbt, ubt, xfix = w.fv[_LBT], w.fv[_UBT], w.fv[_XFIX]
    pfid, pgen = w.iv[_PFID], w.iv[_PGEN]
    last = pfid.shape[0] - 1  # the last factorisation's nf and number of valid columns
    fixed[:] = 0
    mg = np.int64(0)  # counters start non-literal: a literal 0 would make numba compile
    for i in range(m):  # every callee a second time for it
        ci = act[i]
        if ci < n:
            fixed[ci] = 1
            xfix[ci] = lbt[ci]
        elif ci < 2 * n:
            fixed[ci - n] = -1
            xfix[ci - n] = ubt[ci - n]
        else:
            gen[mg] = i
            mg += 1
    nf = np.int64(0)
    for j in range(n):
        if fixed[j] == 0:
            fidx[nf] = j
            nf += 1
    if mg > nf:
        pfid[last] = -1
        return gen[nf], nf, mg
    keep = np.int64(0)
    if pfid[last] == nf:
        same = True
        for i in range(nf):
            if pfid[i] != fidx[i]:
                same = False
                break
        if same:
            top = min(mg, pgen[last])
            while keep < top and pgen[keep] == act[gen[keep]]:
                keep += 1
    pfid[last] = nf
    for i in range(nf):
        pfid[i] = fidx[i]
    # Householder QR of C_Fᵀ: the active row normals restricted to the free inputs.
    for col in range(keep, mg):
        pgen[col] = act[gen[col]]
        row = act[gen[col]] - 2 * n
        for i in range(nf):
            vr[i, col] = ca[row, fidx[i]]
        for k in range(keep):
            _reflect(vr, beta, k, nf, vr[:, col])
            rr[k, col] = vr[k, col]
            vr[k, col] = 0.0
    for k in range(keep, mg):
        norm = 0.0
        for i in range(k, nf):
            norm += vr[i, k] * vr[i, k]
        norm = np.sqrt(norm)
        if norm <= _DEP_FACTOR:
            pgen[last] = k
            return gen[k], nf, mg
        alpha = -norm if vr[k, k] >= 0.0 else norm
        rr[k, k] = alpha
        vr[k, k] -= alpha
        beta[k] = 1.0 / (norm * abs(vr[k, k]))
        for col in range(k + 1, mg):
            _reflect(vr, beta, k, nf, vr[:, col])
            rr[k, col] = vr[k, col]
            vr[k, col] = 0.0
    pgen[last] = mg
    g, gt, lo, nz = w.fm[_G], w.fm[_GT], w.fm[_LO], nf - mg
    if nz * (2 * mg + nf) < 2 * mg * nf:  # Z's columns (rows of gt), then ZᵀG_FF Z into lo
        tmp = w.fv[_GR]
        for a in range(nz):
            for i in range(nf):
                gt[a, i] = 0.0
            gt[a, mg + a] = 1.0
            for k in range(mg - 1, -1, -1):
                _reflect(vr, beta, k, nf, gt[a])
        for a in range(nz):
            for i in range(nf):
                s = 0.0
                for ll in range(nf):
                    s += g[fidx[i], fidx[ll]] * gt[a, ll]
                tmp[i] = s
            for bb in range(a, nz):
                s = 0.0
                for i in range(nf):
                    s += gt[bb, i] * tmp[i]
                lo[bb, a] = s
        ok = _cholesky(lo, 0, nz, lo)
    else:  # QᵀG_FF Q, reflected from both sides; its trailing block is ZᵀG_FF Z
        for i in range(nf):
            for j in range(nf):
                gt[i, j] = g[fidx[i], fidx[j]]
        for k in range(mg):
            for j in range(nf):
                _reflect(vr, beta, k, nf, gt[:, j])
            for i in range(nf):
                _reflect(vr, beta, k, nf, gt[i, :])
        ok = _cholesky(gt, mg, nz, lo)
    if not ok:
        return -2, nf, mg
    return -1, nf, mg


@njit(cache=True)
def _solve(
    nf: int, mg: int, n: int, q: np.ndarray, b: np.ndarray, xb: np.ndarray, x: np.ndarray, w: Work
) -> float:
    """The equality QP on the factorised working set into x, multipliers into UG, UB.

    min ½xᵀGx + qᵀx with the working set held as equalities: active rows k at
    aₖᵀx = b[k] (b indexed by candidate row), fixed inputs at xb. Multipliers make
    Gx + q = Σ uᵢaᵢ. The point y = Y R⁻ᵀ(b − C_B x_B) meets the active rows, the
    reduced Hessian moves it along Z, and R u = Yᵀ(G x + q): Q only by its reflections.
    Returns ‖Zᵀ(G_FF y + q_F + G_FB x_B)‖, zero when that gradient is a combination of
    the active normals (for the dual method's step, b = 0 and y = 0: ‖Zᵀq_F‖).
    """
    act, fixed, fidx, gen = w.iv[_ACT], w.iv[_FIXED], w.iv[_FIDX], w.iv[_GEN]
    g, vr, rr, lo = w.fm[_G], w.fm[_VR], w.fm[_RR], w.fm[_LO]
    t, xi, ug, ub, beta = w.fv[_T], w.fv[_XI], w.fv[_UG], w.fv[_UB], w.fv[_BETA]
    gr, dz, ca, nz = w.fv[_GR], w.fv[_DZ], w.ca, nf - mg
    for ii in range(nf):
        j = fidx[ii]
        s = q[j]
        if nf < n:
            for i in range(n):
                if fixed[i] != 0:
                    s += g[j, i] * xb[i]
        t[ii] = s
    for k in range(mg):  # Rᵀ ξ = b − C_B x_B, then y = Q [ξ; 0]
        row = act[gen[k]] - 2 * n
        s = b[row]
        if nf < n:
            for i in range(n):
                if fixed[i] != 0:
                    s -= ca[row, i] * xb[i]
        for ll in range(k):
            s -= rr[ll, k] * xi[ll]
        xi[k] = s / rr[k, k]
    for i in range(mg, nf):
        xi[i] = 0.0
    for k in range(mg - 1, -1, -1):
        _reflect(vr, beta, k, nf, xi)
    _gradient(nf, fidx, g, xi, t, gr, mg > 0)
    for i in range(nf):
        dz[i] = gr[i]
    for k in range(mg):
        _reflect(vr, beta, k, nf, dz)
    znorm = 0.0
    for i in range(mg, nf):
        znorm += dz[i] * dz[i]
    if nz > 0:  # x = y + Z ξ_Z with (ZᵀGZ) ξ_Z = −Zᵀ(G y + t)
        _cholesky_solve(lo, nz, dz, mg)
        for i in range(mg):
            dz[i] = 0.0
        for i in range(mg, nf):
            dz[i] = -dz[i]
        for k in range(mg - 1, -1, -1):
            _reflect(vr, beta, k, nf, dz)
        for i in range(nf):
            xi[i] += dz[i]
        _gradient(nf, fidx, g, xi, t, gr, True)
        for i in range(nf):
            dz[i] = gr[i]
        for k in range(mg):
            _reflect(vr, beta, k, nf, dz)
    for k in range(mg - 1, -1, -1):  # R u = Yᵀ(G x + t)
        s = dz[k]
        for ll in range(k + 1, mg):
            s -= rr[k, ll] * ug[ll]
        ug[k] = s / rr[k, k]
    for i in range(n):
        x[i] = 0.0 if fixed[i] == 0 else xb[i]
    for ii in range(nf):
        x[fidx[ii]] = xi[ii]
    if nf < n:
        for j in range(n):
            if fixed[j] != 0:
                s = q[j]
                for i in range(n):
                    s += g[j, i] * x[i]
                for k in range(mg):
                    s -= ug[k] * ca[act[gen[k]] - 2 * n, j]
                ub[j] = fixed[j] * s
    return np.sqrt(znorm)


@njit(cache=True)
def _gradient(nf: int, fidx: np.ndarray, g: np.ndarray, y: np.ndarray, t: np.ndarray,
              out: np.ndarray, nonzero: bool) -> None:  # fmt: skip
    """out = G_FF y + t over the free inputs (out = t where y is known to be zero)."""
    for i in range(nf):
        s = t[i]
        if nonzero:
            gi = fidx[i]
            for ll in range(nf):
                s += g[gi, fidx[ll]] * y[ll]
        out[i] = s


@njit(cache=True)
def _gather(m: int, n: int, act: np.ndarray, ug: np.ndarray, ub: np.ndarray, out: np.ndarray):
    """The last solve's multipliers in the working set's order."""
    k = 0
    for i in range(m):
        ci = act[i]
        if ci < 2 * n:
            out[i] = ub[ci % n]
        else:
            out[i] = ug[k]
            k += 1


@njit(cache=True)
def _slack(ci: int, x: np.ndarray, n: int, w: Work) -> float:
    """aᵢᵀx − bᵢ of constraint i: negative when it is violated."""
    if ci < n:
        return x[ci] - w.fv[_LBT, ci]
    if ci < 2 * n:
        return w.fv[_UBT, ci - n] - x[ci - n]
    row = ci - 2 * n
    s = -w.fv[_CB, row]
    for j in range(w.iv[_CLEN, row]):  # the row's nonzeros, as in _most_violated
        s += w.ca[row, j] * x[j]
    sl = w.iv[_CSLK, row]
    if sl >= 0:
        s += w.ca[row, sl] * x[sl]
    return s


@njit(cache=True)
def _most_violated(nc: int, n: int, factor: float, w: Work) -> int:
    """The constraint with the most negative slack beyond factor × its tolerance, or −1."""
    x, lbt, ubt, btol = w.fv[_X], w.fv[_LBT], w.fv[_UBT], w.fv[_BTOL]
    cb, ctol, ca = w.fv[_CB], w.fv[_CTOL], w.ca
    fixed, inact, clen, cslk = w.iv[_FIXED], w.iv[_INACT], w.iv[_CLEN], w.iv[_CSLK]
    p, worst = -1, 0.0
    for j in range(n):
        if fixed[j] == 0:
            s = x[j] - lbt[j]
            if s < -factor * btol[j] and s < worst:
                p, worst = j, s
            s = ubt[j] - x[j]
            if s < -factor * btol[j] and s < worst:
                p, worst = n + j, s
    for k in range(nc):
        if inact[k] == 0:  # aᵀx over the row's nonzeros, its leading inputs and its slack:
            s = -cb[k]  # the same sum in the same order as over all of a (the terms left
            for j in range(clen[k]):  # out are exact zeros), in about half the work
                s += ca[k, j] * x[j]
            if cslk[k] >= 0:
                s += ca[k, cslk[k]] * x[cslk[k]]
            if s < -factor * ctol[k] and s < worst:
                p, worst = 2 * n + k, s
    return p


@njit(cache=True)
def _remove(i: int, m: int, n: int, act: np.ndarray, uact: np.ndarray, inact: np.ndarray) -> int:
    if act[i] >= 2 * n:
        inact[act[i] - 2 * n] = 0
    for k in range(i, m - 1):
        act[k] = act[k + 1]
        uact[k] = uact[k + 1]
    return m - 1


@njit(cache=True)
def _negative(m: int, uact: np.ndarray, tol: float) -> int:
    """The most negative multiplier below −tol·max(1, |u|), or −1."""
    scale = 1.0
    for i in range(m):
        scale = max(scale, abs(uact[i]))
    drop, worst = -1, -tol * scale
    for i in range(m):
        if uact[i] < worst:
            drop, worst = i, uact[i]
    return drop


@njit(cache=True)
def _ratio_test(m: int, uact: np.ndarray, r: np.ndarray) -> tuple[float, int]:
    """The longest step t ≤ ∞ before a multiplier uᵢ + t rᵢ reaches zero, and which."""
    t1, drop = np.inf, np.int64(-1)
    for i in range(m):
        if r[i] < 0.0:
            ratio = uact[i] / -r[i]
            if ratio < t1:
                t1, drop = ratio, i
    return t1, drop


@njit(cache=True)
def dual_active_set(nc: int, m: int, n: int, w: Work) -> tuple[int, int]:
    """Goldfarb–Idnani on the scaled QP from the working set act[:m]; returns (status, m).

    On OPTIMAL, X is the exact solution on the final working set act[:m], UACT its
    multipliers, the factorisation is that of act[:m], and the KKT conditions
    hold. INFEASIBLE: a violated constraint is a combination of the active
    normals and no multiplier can make way for it.
    """
    act, inact = w.iv[_ACT], w.iv[_INACT]
    q, uact, x, z, r, qd = w.fv[_Q], w.fv[_UACT], w.fv[_X], w.fv[_Z], w.fv[_R], w.fv[_QD]
    ug, ub, ca, cb, xfix, zero = w.fv[_UG], w.fv[_UB], w.ca, w.fv[_CB], w.fv[_XFIX], w.fv[_ZERO]
    inact[:nc] = 0
    w.iv[_PFID, w.iv.shape[1] - 1] = -1  # new rows: nothing of the last QR is theirs
    for i in range(m):
        if act[i] >= 2 * n:
            inact[act[i] - 2 * n] = 1
    # Warm start: drop dependent rows and negative multipliers until dual feasible.
    while True:
        st, nf, mg = _factor(m, n, w)
        if st >= 0:
            m = _remove(st, m, n, act, uact, inact)
            continue
        if st == -2:
            return NUMERICAL, m
        _solve(nf, mg, n, q, cb, xfix, x, w)
        _gather(m, n, act, ug, ub, uact)
        drop = _negative(m, uact, _NEG)
        if drop < 0:
            break
        m = _remove(drop, m, n, act, uact, inact)
    budget = 10 * (2 * n + nc) + 20
    exact = True  # X and UACT are still the warm start's exact solve
    while budget > 0:
        p = _most_violated(nc, n, 1.0, w)
        if p < 0:
            certain = True  # the scan above was of this X: nothing beyond 10 tolerances
            if not exact:
                _solve(nf, mg, n, q, cb, xfix, x, w)  # exact on the final working set
                _gather(m, n, act, ug, ub, uact)
                certain = _most_violated(nc, n, 10.0, w) < 0
            certain = certain and _negative(m, uact, _KKT_DUAL) < 0
            return (OPTIMAL if certain else NUMERICAL), m
        exact = False
        up = 0.0
        while budget > 0:
            budget -= 1
            qd[:] = 0.0
            if p < n:
                qd[p] = -1.0
            elif p < 2 * n:
                qd[p - n] = 1.0
            else:
                for j in range(n):
                    qd[j] = -ca[p - 2 * n, j]
            znorm = _solve(nf, mg, n, qd, zero, zero, z, w)
            _gather(m, n, act, ug, ub, r)  # r = du/dt of the working set's multipliers
            t1, drop = _ratio_test(m, uact, r)
            full = False
            if znorm <= _DEP_ADD:
                if drop < 0:
                    return INFEASIBLE, m
                step = t1
            else:
                zn = 0.0
                for j in range(n):
                    zn -= qd[j] * z[j]
                t2 = -_slack(p, x, n, w) / zn
                full = t2 <= t1
                step = t2 if full else t1
                for j in range(n):
                    x[j] += step * z[j]
            for i in range(m):
                uact[i] += step * r[i]
            up += step
            if full:
                act[m] = p
                uact[m] = up
                if p >= 2 * n:
                    inact[p - 2 * n] = 1
                m += 1
            else:
                m = _remove(drop, m, n, act, uact, inact)
            st, nf, mg = _factor(m, n, w)
            if st != -1:
                return NUMERICAL, m
            if full:
                break
    return NUMERICAL, m


@njit(cache=True)
def _rhs(ci: int, n: int, lbt: np.ndarray, ubt: np.ndarray, cb: np.ndarray) -> float:
    """bᵢ of constraint i, aᵢᵀx ≥ bᵢ (a bound's normal is ±eⱼ). Called per row of a
    working set: reading Work's rows here, in a branch, costs ~50 ns a call."""
    if ci < n:
        return lbt[ci]
    if ci < 2 * n:
        return -ubt[ci - n]
    return cb[ci - 2 * n]


@njit(cache=True)
def _normal(ci: int, n: int, w: Work, jt: np.ndarray, d: np.ndarray) -> None:
    """d = Jᵀaᵢ for constraint i (jt holds Jᵀ; a bound's normal ±eⱼ reads one column)."""
    if ci < 2 * n:
        j, sign = (ci, 1.0) if ci < n else (ci - n, -1.0)
        for k in range(n):
            d[k] = sign * jt[k, j]
        return
    row = ci - 2 * n  # over the row's nonzeros, as in _most_violated
    ln, sl = w.iv[_CLEN, row], w.iv[_CSLK, row]
    for k in range(n):
        s = 0.0
        for i in range(ln):
            s += w.ca[row, i] * jt[k, i]
        if sl >= 0:
            s += w.ca[row, sl] * jt[k, sl]
        d[k] = s


@njit(cache=True)
def _add_column(m: int, n: int, d: np.ndarray, jt: np.ndarray, rr: np.ndarray) -> None:
    """Rotate d[m:] into d[m] (the same Givens rotations on J's columns, rows of jt = Jᵀ);
    R's new column."""
    for k in range(n - 1, m, -1):
        a, b = d[k - 1], d[k]
        if b == 0.0:
            continue
        h = np.sqrt(a * a + b * b)
        c, s = a / h, b / h
        d[k - 1], d[k] = h, 0.0
        for i in range(n):
            x, y = jt[k - 1, i], jt[k, i]
            jt[k - 1, i] = c * x + s * y
            jt[k, i] = c * y - s * x
    for i in range(m + 1):
        rr[i, m] = d[i]


@njit(cache=True)
def _drop_column(col: int, m: int, n: int, jt: np.ndarray, rr: np.ndarray) -> None:
    """R without column col, made triangular again by Givens rotations (also on J's columns)."""
    for j in range(col, m - 1):
        for i in range(j + 2):
            rr[i, j] = rr[i, j + 1]
    for k in range(col, m - 1):
        a, b = rr[k, k], rr[k + 1, k]
        h = np.sqrt(a * a + b * b)
        c, s = a / h, b / h
        rr[k, k], rr[k + 1, k] = h, 0.0
        for j in range(k + 1, m - 1):
            x, y = rr[k, j], rr[k + 1, j]
            rr[k, j] = c * x + s * y
            rr[k + 1, j] = c * y - s * x
        for i in range(n):
            x, y = jt[k, i], jt[k + 1, i]
            jt[k, i] = c * x + s * y
            jt[k + 1, i] = c * y - s * x


@njit(cache=True)
def _mark(ci: int, n: int, on: bool, w: Work) -> None:
    """Constraint i enters (on) or leaves the working set: FIXED for a bound, INACT for a row."""
    if ci < 2 * n:
        w.iv[_FIXED, ci % n] = (1 if ci < n else -1) if on else 0
    else:
        w.iv[_INACT, ci - 2 * n] = 1 if on else 0


@njit(cache=True)
def _gi_working_set(nc: int, m: int, n: int, nin: int, w: Work) -> tuple[int, bool]:
    """The dual method's working set by Goldfarb–Idnani's own factorisation, from act[:m];
    returns its size (act, UACT hold it) and whether the search ended at an optimum of its
    own arithmetic (for :func:`_gi_polish`), else for :func:`dual_active_set` to finish.
    Variables from nin on (the softened QP's slacks) are G's unit rows, coupled to none:
    the Cholesky factor and its inverse are formed over the first nin alone, which gives
    the same numbers bit for bit (the terms left out are exact zeros) in (nin/n)³ the time.

    With G = LLᵀ it keeps J = L⁻ᵀQ and R, JᵀC_A = [R; 0] for the active normals C_A (input
    bounds as rows ±eⱼ), so that a constraint's step is z = J₂J₂ᵀa, r = R⁻¹J₁ᵀa and each
    working-set change is a few Givens rotations, O(n²), where the null-space method
    refactorises whenever the free inputs change. J carries cond(G)·ε where the null-space
    factorisation does not, so this only proposes the working set: the dual method takes
    it as its warm start, solves it exactly and continues from it if it is not optimal.
    """
    g, lo, jt, rr = w.fm[_G], w.fm[_LO], w.fm[_GT], w.fm[_RR]
    act, uact, inact, fixed, warm = w.iv[_ACT], w.fv[_UACT], w.iv[_INACT], w.iv[_FIXED], w.iv[_GEN]
    q, x, z, r, d, v1 = w.fv[_Q], w.fv[_X], w.fv[_Z], w.fv[_R], w.fv[_T], w.fv[_XI]
    perm, tmp = w.iv[_FIDX], w.fm[_VR]
    lbt, ubt, cb = w.fv[_LBT], w.fv[_UBT], w.fv[_CB]
    fixed[:n] = 0
    inact[:nc] = 0
    nw = np.int64(0)
    for i in range(m):  # the warm start's bounds first, their inputs first in perm
        ci = act[i]
        if ci < 2 * n and fixed[ci % n] == 0:
            fixed[ci % n] = 1
            perm[nw] = ci % n
            warm[nw] = ci
            nw += 1
    k = nw
    for j in range(n):
        if fixed[j] == 0:
            perm[k] = j
            k += 1
    fixed[:n] = 0
    for i in range(m):
        if act[i] >= 2 * n:
            warm[nw] = act[i]
            nw += 1
    # J = P M⁻¹ with PᵀGP = MᵀM, M lower triangular: the Cholesky factor L̂ of G in reversed
    # order τ(b) = perm[n−1−b] gives Jᵀ's row n−1−i at input τ(b) as (L̂⁻¹)ᵢ_b. Jᵀ's column
    # for the input perm[a] is then zero below row a, so the warm start's bounds enter R
    # as they are, with no rotation.
    a = 0
    for i in range(n):  # the coupled block of G in that order
        if perm[n - 1 - i] < nin:
            b = 0
            for col in range(n):
                if perm[n - 1 - col] < nin:
                    tmp[a, b] = g[perm[n - 1 - i], perm[n - 1 - col]]
                    b += 1
            a += 1
    if not _cholesky(tmp, 0, a, lo):
        return m, False
    for i in range(a):  # its L̂⁻¹ row by row into tmp
        for col in range(i + 1):
            s = 1.0 if i == col else 0.0
            for kk in range(col, i):
                s -= lo[i, kk] * tmp[kk, col]
            tmp[i, col] = s / lo[i, i]
    jt[:n, :n] = 0.0
    a = 0
    for i in range(n):  # scattered into Jᵀ; a decoupled variable's row is its own
        ji = perm[n - 1 - i]
        if ji >= nin:
            jt[n - 1 - i, ji] = 1.0 / np.sqrt(g[ji, ji])
            continue
        b = 0
        for col in range(i + 1):
            if perm[n - 1 - col] < nin:
                jt[n - 1 - i, perm[n - 1 - col]] = tmp[a, b]
                b += 1
        a += 1
    m = 0
    for i in range(nw):  # the warm start's independent normals
        ci = warm[i]
        _normal(ci, n, w, jt, d)
        s = 0.0
        for kk in range(m, n):
            s += d[kk] * d[kk]
        if np.sqrt(s) <= _DEP_ADD:
            continue
        _add_column(m, n, d, jt, rr)
        act[m] = ci
        _mark(ci, n, True, w)
        m += 1
    while True:  # x and u on the working set; drop negative multipliers
        for i in range(m):  # v₁ = R⁻ᵀ b
            s = _rhs(act[i], n, lbt, ubt, cb)
            for k in range(i):
                s -= rr[k, i] * v1[k]
            v1[i] = s / rr[i, i]
        for k in range(n):  # d = Jᵀq
            s = 0.0
            for i in range(n):
                s += jt[k, i] * q[i]
            d[k] = s
        for i in range(m - 1, -1, -1):  # u = R⁻¹(v₁ + J₁ᵀq)
            s = v1[i] + d[i]
            for k in range(i + 1, m):
                s -= rr[i, k] * uact[k]
            uact[i] = s / rr[i, i]
        x[:n] = 0.0  # x = J₁v₁ − J₂J₂ᵀq
        for k in range(n):
            f = v1[k] if k < m else -d[k]
            for i in range(n):
                x[i] += f * jt[k, i]
        drop = _negative(m, uact, _NEG)
        if drop < 0:
            break
        _drop_column(drop, m, n, jt, rr)
        _mark(act[drop], n, False, w)
        m = _remove(drop, m, n, act, uact, inact)
    budget = 10 * (2 * n + nc) + 20
    while budget > 0:
        p = _most_violated(nc, n, 1.0, w)
        if p < 0:
            return m, True
        up = 0.0
        while budget > 0:
            budget -= 1
            _normal(p, n, w, jt, d)
            zn = 0.0
            for k in range(m, n):
                zn += d[k] * d[k]
            z[:n] = 0.0  # z = J₂d₂
            for k in range(m, n):
                for i in range(n):
                    z[i] += d[k] * jt[k, i]
            for i in range(m):  # r = R⁻¹d₁, by columns: independent updates, not one sum's
                r[i] = d[i]  # chain (the multipliers fall by t·r)
            for i in range(m - 1, -1, -1):
                ri = r[i] / rr[i, i]
                r[i] = ri
                for k in range(i):
                    r[k] -= rr[k, i] * ri
            t1, drop = np.inf, -1
            for i in range(m):
                if r[i] > 0.0 and uact[i] / r[i] < t1:
                    t1, drop = uact[i] / r[i], i
            full = False
            if np.sqrt(zn) <= _DEP_ADD:
                if drop < 0:
                    return m, False  # infeasible, for the dual method to prove
                step = t1
            else:
                t2 = -_slack(p, x, n, w) / zn
                full = t2 <= t1
                step = t2 if full else t1
                for i in range(n):
                    x[i] += step * z[i]
            for i in range(m):
                uact[i] -= step * r[i]
            up += step
            if full:
                _add_column(m, n, d, jt, rr)
                act[m] = p
                uact[m] = up
                _mark(p, n, True, w)
                m += 1
                break
            _drop_column(drop, m, n, jt, rr)
            _mark(act[drop], n, False, w)
            m = _remove(drop, m, n, act, uact, inact)
    return m, False


@njit(cache=True)
def _gi_polish(nc: int, m: int, n: int, w: Work) -> bool:
    """One step of iterative refinement of x and UACT on the search's final working set,
    through its own factorisation; True when the KKT conditions then hold (the dual
    method's final check: no row short by 10 tolerances, no multiplier below −_KKT_DUAL).

    With JᵀC_A = [R; 0] and JᵀGJ = I, the residuals r_s = C_A u − Gx − q and r_p = b − C_Aᵀx
    give Δx = J₁R⁻ᵀr_p + J₂J₂ᵀr_s and Δu = R⁻¹(R⁻ᵀr_p − J₁ᵀr_s). The search's x and u are
    updated step by step, so they drift from the working set's solution; one step brings
    them back to it.
    """
    g, jt, rr, ca = w.fm[_G], w.fm[_GT], w.fm[_RR], w.ca
    act, uact, q, x = w.iv[_ACT], w.fv[_UACT], w.fv[_Q], w.fv[_X]
    rs, rp, d = w.fv[_RES], w.fv[_RHO], w.fv[_T]
    for j in range(n):
        s = -q[j]
        for i in range(n):
            s -= g[j, i] * x[i]
        rs[j] = s
    for i in range(m):
        ci = act[i]
        if ci < n:
            rs[ci] += uact[i]
            rp[i] = w.fv[_LBT, ci] - x[ci]
        elif ci < 2 * n:
            rs[ci - n] -= uact[i]
            rp[i] = x[ci - n] - w.fv[_UBT, ci - n]
        else:
            row = ci - 2 * n
            s = w.fv[_CB, row]
            for j in range(n):
                rs[j] += uact[i] * ca[row, j]
                s -= ca[row, j] * x[j]
            rp[i] = s
    for k in range(n):  # d = Jᵀr_s
        s = 0.0
        for i in range(n):
            s += jt[k, i] * rs[i]
        d[k] = s
    for i in range(m):  # r_p ← R⁻ᵀr_p
        s = rp[i]
        for k in range(i):
            s -= rr[k, i] * rp[k]
        rp[i] = s / rr[i, i]
    for k in range(n):  # x += J₁R⁻ᵀr_p + J₂d₂
        f = rp[k] if k < m else d[k]
        for i in range(n):
            x[i] += f * jt[k, i]
    for i in range(m - 1, -1, -1):  # Δu = R⁻¹(R⁻ᵀr_p − d₁), into d
        s = rp[i] - d[i]
        for k in range(i + 1, m):
            s -= rr[i, k] * d[k]
        d[i] = s / rr[i, i]
    for i in range(m):
        uact[i] += d[i]
    return _most_violated(nc, n, 10.0, w) < 0 and _negative(m, uact, _KKT_DUAL) < 0


@njit(cache=True)
def _gi_step(m: int, n: int, w: Work, qd: np.ndarray, y: np.ndarray) -> None:
    """:func:`_solve`'s step (b = 0, no fixed values) on the search's factorisation: y =
    −J₂J₂ᵀqd, zero on the fixed inputs, and the general rows' multipliers R⁻¹J₁ᵀqd into
    UG in the working set's order, their positions in GEN."""
    jt, rr, act, fixed = w.fm[_GT], w.fm[_RR], w.iv[_ACT], w.iv[_FIXED]
    d, u, ug, gen = w.fv[_T], w.fv[_XI], w.fv[_UG], w.iv[_GEN]
    for k in range(n):
        s = 0.0
        for i in range(n):
            s += jt[k, i] * qd[i]
        d[k] = s
    y[:n] = 0.0
    for k in range(m, n):
        for i in range(n):
            y[i] -= d[k] * jt[k, i]
    for j in range(n):
        if fixed[j] != 0:
            y[j] = 0.0
    mg = 0
    for i in range(m - 1, -1, -1):
        s = d[i]
        for k in range(i + 1, m):
            s -= rr[i, k] * u[k]
        u[i] = s / rr[i, i]
    for i in range(m):
        if act[i] >= 2 * n:
            gen[mg] = i
            ug[mg] = u[i]
            mg += 1


@njit(cache=True)
def _toeplitz_apply(gb: np.ndarray, s: float, u: np.ndarray, n: int, out: np.ndarray) -> None:
    """out += s Γ̄_c u for one state c (gb its Toeplitz column, out its column of X)."""
    for i in range(n):
        acc = 0.0
        for j in range(i + 1):
            acc += gb[i - j] * u[j]
        out[i] += s * acc


@njit(cache=True)
def condense(
    x0: np.ndarray,
    v: float,
    zh: np.ndarray,
    rh: np.ndarray,
    wts: np.ndarray,
    c: Consts,
    w: Work,
    soft: bool,
) -> int:
    """Build the scaled QP and its candidate state rows in w; returns their number, or −1
    when a state row cannot be met by any input in the box (the QP is infeasible) unless
    ``soft`` (the rows for the softened QP, which a slack can always meet)."""
    n = zh.shape[0]
    g, free, ca, mats, gb = w.fm[_G], w.sx[_FREE], w.ca, c.mats, c.toeplitz[0]
    dsc, q, cb, ctol, cnu, cid = (
        w.fv[_DSC],
        w.fv[_Q],
        w.fv[_CB],
        w.fv[_CTOL],
        w.fv[_CNU],
        w.iv[_CID],
    )
    xlo, xhi, ulo, uhi, ts = c.bounds[0:4], c.bounds[4:8], c.bounds[8], c.bounds[9], c.bounds[10]
    vt = v * ts
    a01, a02, a03 = vt, vt * vt / 2, vt * vt * ts / 6
    a12, a13, a23 = vt, vt * ts / 2, ts
    f0, f1, f2, f3 = x0[0], x0[1], x0[2], x0[3]
    for i in range(n):  # free response x_{i+1} = A x_i + E z_i (U = 0)
        f0 = f0 + a01 * f1 + a02 * f2 + a03 * f3 - vt * zh[i]
        f1 = f1 + a12 * f2 + a13 * f3
        f2 = f2 + a23 * f3
        free[i, 0], free[i, 1], free[i, 2], free[i, 3] = f0, f1, f2, f3
    s0, s1 = v * v, v
    cw0, cw1 = 2.0 * wts[0] * s0 * s0, 2.0 * wts[1] * s1 * s1
    cw2, cw3 = 2.0 * wts[2], 2.0 * wts[3]
    for i in range(n):
        for j in range(i, n):
            h = cw0 * mats[0, i, j] + cw1 * mats[1, i, j]
            g[i, j] = h + cw2 * mats[2, i, j] + cw3 * mats[3, i, j]
        g[i, i] += 2.0 * wts[4]
    for i in range(n):
        dsc[i] = 1.0 / np.sqrt(g[i, i])
    for i in range(n):
        for j in range(i, n):
            g[i, j] *= dsc[i] * dsc[j]
            g[j, i] = g[i, j]
    sc = (s0, s1, 1.0, 1.0)
    for j in range(n):  # g = 2 Σ_c w_c s_c Γ̄_cᵀ (free_c − r_c), scaled by D
        acc = 0.0
        for k in range(4):
            sub = 0.0
            for i in range(j, n):
                sub += gb[k, i - j] * (free[i, k] - rh[i, k])
            acc += 2.0 * wts[k] * sc[k] * sub
        q[j] = acc * dsc[j]
    btol = _FEAS * (1.0 + max(abs(ulo), abs(uhi)))
    for j in range(n):
        w.fv[_LBT, j] = ulo / dsc[j]
        w.fv[_UBT, j] = uhi / dsc[j]
        w.fv[_BTOL, j] = btol / dsc[j]
    nc = 0
    for i in range(n):
        for k in range(4):
            s = sc[k]
            pos, neg = c.toeplitz[1, k, i], c.toeplitz[2, k, i]
            if s < 0.0:
                pos, neg = neg, pos
            hi = free[i, k] + s * (uhi * pos + ulo * neg)
            lo = free[i, k] + s * (ulo * pos + uhi * neg)
            if (lo > xhi[k] or hi < xlo[k]) and not soft:
                return -1
            for side in range(2):
                sign = 1.0 if side == 0 else -1.0
                bound = xlo[k] if side == 0 else xhi[k]
                if (side == 0 and lo >= bound) or (side == 1 and hi <= bound):
                    continue  # cannot bind for any input in the box
                nu = 0.0
                for j in range(i + 1):
                    aj = sign * s * gb[k, i - j] * dsc[j]
                    ca[nc, j] = aj
                    nu += aj * aj
                nu = np.sqrt(nu)
                for j in range(i + 1):
                    ca[nc, j] /= nu
                for j in range(i + 1, n):
                    ca[nc, j] = 0.0
                cb[nc] = sign * (bound - free[i, k]) / nu
                ctol[nc] = _FEAS * (1.0 + abs(bound)) / nu
                cnu[nc] = nu
                cid[nc] = (2 if side == 0 else 6) * n + 4 * i + k
                w.iv[_CLEN, nc] = i + 1
                w.iv[_CSLK, nc] = -1
                nc += 1
    return nc


@njit(cache=True)
def _refine(m: int, nf: int, mg: int, n: int, v: float, rh: np.ndarray, wts: np.ndarray,
            c: Consts, w: Work) -> None:  # fmt: skip
    """One step of iterative refinement of U and the multipliers on the final working set.

    The KKT residual is formed in double-double (H U + g as 2Σ_c p_c s_c Γ̄_cᵀ(X_c − R_c)
    + 2w_u U, X − R and the active rows' β − cᵀU exactly), so the corrected U is
    accurate to about ε|U| instead of cond(H)·ε: J is then a smooth function of p
    down to ~1e-13, which finite differences and line searches need.
    """
    u, dsc, fixed, act, gen = w.fv[_U], w.fv[_DSC], w.iv[_FIXED], w.iv[_ACT], w.iv[_GEN]
    uact, cnu, cid, res, rho = w.fv[_UACT], w.fv[_CNU], w.iv[_CID], w.fv[_RES], w.fv[_RHO]
    gb, ulo, uhi = c.toeplitz[0], c.bounds[8], c.bounds[9]
    for j in range(n):
        u[j] = dsc[j] * w.fv[_X, j] if fixed[j] == 0 else (ulo if fixed[j] > 0 else uhi)
    sc = (v * v, v, 1.0, 1.0)
    xh, xl, ah, al = w.sx[_XDH], w.sx[_XDL], w.sx[_ACH], w.sx[_ACL]
    ah[:] = 0.0
    al[:] = 0.0
    for k in range(4):  # X − R = (free − R) + s_c Γ̄_c U
        for j in range(n):
            for i in range(j, n):
                ah[i, k], al[i, k] = _dd_acc(ah[i, k], al[i, k], gb[k, i - j], u[j])
        for i in range(n):
            hi, lo = _two_sum(w.sx[_FREE, i, k], -rh[i, k])
            hi, lo = _dd_acc(hi, lo, sc[k], ah[i, k])
            xh[i, k], xl[i, k] = hi, lo + sc[k] * al[i, k]
    res_hi, res_lo = w.fv[_T], w.fv[_XI]  # residual r = Σλc − (HU + g) in double-double
    for j in range(n):
        res_hi[j], res_lo[j] = _dd_acc(0.0, 0.0, -2.0 * wts[4], u[j])
    ah[:] = 0.0
    al[:] = 0.0
    for k in range(4):
        for i in range(n):
            for j in range(i + 1):
                ah[j, k], al[j, k] = _dd_acc(ah[j, k], al[j, k], gb[k, i - j], xh[i, k])
                al[j, k] += gb[k, i - j] * xl[i, k]
        beta = -2.0 * wts[k] * sc[k]
        for j in range(n):
            res_hi[j], res_lo[j] = _dd_acc(res_hi[j], res_lo[j], beta, ah[j, k])
            res_lo[j] += beta * al[j, k]
    for kk in range(mg):
        i = gen[kk]
        row = act[i] - 2 * n
        lower = cid[row] < 6 * n
        rid = cid[row] - (2 if lower else 6) * n
        r, cc = rid // 4, rid % 4
        sign = 1.0 if lower else -1.0
        coef = sign * sc[cc] * uact[i] / cnu[row]
        for j in range(r + 1):
            res_hi[j], res_lo[j] = _dd_acc(res_hi[j], res_lo[j], coef, gb[cc, r - j])
        bound = c.bounds[cc] if lower else c.bounds[4 + cc]
        bh, bl = _two_sum(bound, -rh[r, cc])
        rho[row] = sign * ((bh - xh[r, cc]) + (bl - xl[r, cc])) / cnu[row]
    for i in range(m):  # the input bounds' terms λⱼσⱼeⱼ (λ unscaled: u/Dⱼ)
        if act[i] < 2 * n:
            j = act[i] % n
            res_hi[j], res_lo[j] = _two_sum(res_hi[j], fixed[j] * uact[i] / dsc[j])
    for j in range(n):
        res[j] = -dsc[j] * (res_hi[j] + res_lo[j])
    z, zero, r_ = w.fv[_Z], w.fv[_ZERO], w.fv[_R]
    _solve(nf, mg, n, res, rho, zero, z, w)
    for j in range(n):
        if fixed[j] == 0:
            u[j] += dsc[j] * z[j]
    _gather(m, n, act, w.fv[_UG], w.fv[_UB], r_)
    for i in range(m):
        uact[i] += r_[i]


@njit(cache=True)
def plan(
    x0: np.ndarray,
    v: float,
    zh: np.ndarray,
    rh: np.ndarray,
    wts: np.ndarray,
    c: Consts,
    w: Work,
    warm: np.ndarray,
    nwarm: int,
) -> tuple[int, int]:
    """Solve one planner QP from x₀; returns (status, size of the new working set).

    warm[:nwarm] holds the previous working set (global ids) and receives the new
    one. On OPTIMAL, U holds the refined inputs, XP the predicted states, UACT the
    multipliers, and the factorisation is that of the final working set (for
    ``derivative``).
    """
    n = zh.shape[0]
    nc = condense(x0, v, zh, rh, wts, c, w, False)
    if nc < 0:
        return INFEASIBLE, 0
    cmap, cid, act = w.iv[_CMAP], w.iv[_CID], w.iv[_ACT]
    for k in range(nc):
        cmap[cid[k]] = k
    # Any warm start is valid (the solution does not depend on it), but it must not name
    # an input twice nor a row twice: skip those, and rows that cannot bind now.
    taken = w.iv[_FIXED]
    taken[:n] = 0
    m = np.int64(0)
    for i in range(nwarm):
        gid = warm[i]
        if 0 <= gid < 2 * n:
            if taken[gid % n] == 0 and m < n:
                taken[gid % n] = 1
                act[m] = gid
                m += 1
        elif 0 <= gid < 10 * n and cmap[gid] >= 0 and m < n:
            act[m] = 2 * n + cmap[gid]
            cmap[gid] = -1
            m += 1
    for k in range(nc):
        cmap[cid[k]] = -1
    m, _ = _gi_working_set(nc, m, n, n, w)
    status, m = dual_active_set(nc, m, n, w)
    if status != OPTIMAL:
        return status, 0
    mg = np.int64(0)
    for i in range(m):
        ci = act[i]
        warm[i] = ci if ci < 2 * n else cid[ci - 2 * n]
        mg += ci >= 2 * n
    _refine(m, n - (m - mg), mg, n, v, rh, wts, c, w)
    u, xp = w.fv[_U], w.sx[_XP]
    xp[:] = w.sx[_FREE]
    sc = (v * v, v, 1.0, 1.0)
    for k in range(4):
        _toeplitz_apply(c.toeplitz[0, k], sc[k], u, n, xp[:, k])
    return OPTIMAL, m


@njit(cache=True)
def _soften(nc: int, n: int, rho: float, ws: Work) -> None:
    """The softened QP in ws from the hard one :func:`condense` built there, in place
    (``Planner.solve_softened``'s problem).

    Variables y = [x, ε̃]: the scaled inputs and one slack per state component, scaled
    like them, ε = σ ε̃ with σ = 1/√(2ρ), so the Hessian is diag(G, I) and the gradient
    [q, ρσ]; each candidate row aᵀx ≥ b gains σ on its component's slack (a lower and
    an upper bound both read Γ_r U + ε_c ≥ ·) and is normalised again; ε̃ ≥ 0, no bound
    above. The rows are the hard QP's candidates, the reference's selection.
    """
    nv = n + N_SLACKS
    sigma = 1.0 / np.sqrt(2.0 * rho)
    gs = ws.fm[_G]
    gs[n:nv, :nv] = 0.0
    gs[:n, n:nv] = 0.0
    for k in range(N_SLACKS):
        gs[n + k, n + k] = 1.0
        ws.fv[_Q, n + k] = rho * sigma
        ws.fv[_DSC, n + k] = sigma
        ws.fv[_LBT, n + k] = 0.0
        ws.fv[_UBT, n + k] = np.inf
        ws.fv[_BTOL, n + k] = _FEAS / sigma
    for r in range(nc):
        nu, gid = ws.fv[_CNU, r], ws.iv[_CID, r]
        comp = (gid - (2 if gid < 6 * n else 6) * n) % 4
        nu2 = np.sqrt(nu * nu + sigma * sigma)
        f = nu / nu2
        for j in range(n):
            ws.ca[r, j] *= f
        for k in range(N_SLACKS):
            ws.ca[r, n + k] = 0.0
        ws.ca[r, n + comp] = sigma / nu2
        ws.iv[_CSLK, r] = n + comp
        ws.fv[_CB, r] *= f
        ws.fv[_CTOL, r] *= f
        ws.fv[_CNU, r] = nu2


@njit(cache=True)
def plan_soft(
    x0: np.ndarray,
    v: float,
    zh: np.ndarray,
    rh: np.ndarray,
    wts: np.ndarray,
    c: Consts,
    ws: Work,
    warm: np.ndarray,
    nwarm: int,
) -> tuple[int, int]:
    """Solve the softened QP from x₀ (where the hard one is infeasible) in ws, sized for
    N + 4 variables; returns (status, size of the new working set) like :func:`plan`.

    ρ = soft_penalty · max p, as the reference's. The same dual method, warm-started
    from warm[:nwarm] (global ids as in :func:`plan`, 10N + c for ε_c ≥ 0), on the
    problem of :func:`_soften`; on OPTIMAL, U holds the inputs then the slacks ε, XP
    the predicted states, and the factorisation is that of the final working set
    (for :func:`derivative_soft`). No refinement: U is as accurate as the reference's
    quadprog answer, about cond(H)·ε.
    """
    n = zh.shape[0]
    nv = n + N_SLACKS
    nc = condense(x0, v, zh, rh, wts, c, ws, True)  # the hard QP's rows, in ws
    rho = wts[0]
    for r in range(1, 5):
        rho = max(rho, wts[r])
    _soften(nc, n, c.bounds[12] * rho, ws)
    cmap, cid, act, taken = ws.iv[_CMAP], ws.iv[_CID], ws.iv[_ACT], ws.iv[_FIXED]
    for k in range(nc):
        cmap[cid[k]] = k
    taken[:nv] = 0
    m = np.int64(0)
    for i in range(nwarm):
        gid = warm[i]
        var, local = -1, -1
        if 0 <= gid < 2 * n:
            var = gid % n
            local = gid if gid < n else nv + var
        elif 10 * n <= gid < 10 * n + N_SLACKS:
            var = local = n + gid - 10 * n
        elif 2 * n <= gid < 10 * n and cmap[gid] >= 0 and m < nv:
            act[m] = 2 * nv + cmap[gid]
            cmap[gid] = -1
            m += 1
        if var >= 0 and taken[var] == 0 and m < nv:
            taken[var] = 1
            act[m] = local
            m += 1
    for k in range(nc):
        cmap[cid[k]] = -1
    m, optimal = _gi_working_set(nc, m, nv, n, ws)
    ws.iv[_STATE, _BY_SEARCH] = optimal and _gi_polish(nc, m, nv, ws)
    if ws.iv[_STATE, _BY_SEARCH]:
        status = OPTIMAL
    else:
        status, m = dual_active_set(nc, m, nv, ws)
    if status != OPTIMAL:
        return status, 0
    x, dsc, fixed, u = ws.fv[_X], ws.fv[_DSC], ws.iv[_FIXED], ws.fv[_U]
    for i in range(m):
        ci = act[i]
        if ci < nv:
            warm[i] = ci if ci < n else 10 * n + ci - n
        elif ci < 2 * nv:
            warm[i] = n + ci - nv
        else:
            warm[i] = cid[ci - 2 * nv]
    ulo, uhi = c.bounds[8], c.bounds[9]
    for j in range(n):
        u[j] = dsc[j] * x[j] if fixed[j] == 0 else (ulo if fixed[j] > 0 else uhi)
    for k in range(N_SLACKS):
        u[n + k] = dsc[n + k] * x[n + k] if fixed[n + k] == 0 else 0.0
    xp = ws.sx[_XP]
    for i in range(n):
        for k in range(4):
            xp[i, k] = ws.sx[_FREE, i, k]
    sc = (v * v, v, 1.0, 1.0)
    for k in range(4):
        _toeplitz_apply(c.toeplitz[0, k], sc[k], u, n, xp[:, k])
    return OPTIMAL, m


@njit(cache=True)
def proves_infeasible(m: int, n: int, ws: Work) -> bool:
    """Whether the softened QP's final multipliers are a Farkas certificate for the hard QP.

    Every state row of the softened QP reads f_r(aᵣᵀx) + σ_r ε_c ≥ f_r bᵣ with f_r > 0, so
    its input part is the hard row scaled. Any y ≥ 0 on them gives Σ yᵣ aᵣᵀx ≥ Σ yᵣ bᵣ for
    every x meeting the hard rows; if even the box's best x has Σ yᵣ aᵣᵀx below that, no
    x does. Taken with the hard solver's tolerances against the certificate (rows short
    by up to 10 ctol, inputs outside the box by up to 10 btol, as its final check allows),
    a proof means the hard QP's dual method could not have returned OPTIMAL. Beyond the
    envelope ρ dominates the multipliers (y ≈ ρ times a Farkas ray), so the softened
    solution's own y is the certificate there.
    """
    nv = n + N_SLACKS
    act, uact, ca = ws.iv[_ACT], ws.fv[_UACT], ws.ca
    cb, ctol = ws.fv[_CB], ws.fv[_CTOL]
    lbt, ubt, btol = ws.fv[_LBT], ws.fv[_UBT], ws.fv[_BTOL]
    yv = ws.fv[_T]
    yv[:n] = 0.0
    need, size = 0.0, 0.0
    for i in range(m):
        ci = act[i]
        if ci < 2 * nv or uact[i] <= 0.0:
            continue
        row = ci - 2 * nv
        y = uact[i]
        for j in range(n):
            yv[j] += y * ca[row, j]
        need += y * (cb[row] - 10.0 * ctol[row])
        size += y * abs(cb[row])
    best = 0.0
    for j in range(n):
        lo, hi = lbt[j] - 10.0 * btol[j], ubt[j] + 10.0 * btol[j]
        best += max(yv[j] * lo, yv[j] * hi)
        size += abs(yv[j]) * max(abs(lo), abs(hi))
    return need - best > 1e-12 * size


@njit(cache=True)
def plan_beyond(
    x0: np.ndarray,
    v: float,
    zh: np.ndarray,
    rh: np.ndarray,
    wts: np.ndarray,
    c: Consts,
    w: Work,
    ws: Work,
    warm: np.ndarray,
    nwarm: int,
) -> tuple[int, int, bool]:
    """The step's QP where the last step was beyond the envelope: (status, working set
    size, softened), the same answer as :func:`plan` and then :func:`plan_soft`.

    The softened QP first, warm from the last softened working set: where its
    multipliers prove the hard QP infeasible (:func:`proves_infeasible`) that is the
    answer, with no hard solve. Otherwise the hard QP decides, warm from the softened
    working set: its optimum if it has one (the softened QP's ε = 0, or ρ below its
    multipliers), else the softened answer already in ws.
    """
    st, m = plan_soft(x0, v, zh, rh, wts, c, ws, warm, nwarm)
    if st == OPTIMAL and proves_infeasible(m, zh.shape[0], ws):
        return OPTIMAL, m, True
    hard, mh = plan(x0, v, zh, rh, wts, c, w, warm, m if st == OPTIMAL else nwarm)
    if hard == OPTIMAL:
        return OPTIMAL, mh, False
    if hard == INFEASIBLE:
        return (OPTIMAL, m, True) if st == OPTIMAL else (INFEASIBLE, 0, True)
    return hard, 0, False


@njit(cache=True)
def make_lanes(n: int) -> np.ndarray:
    """Scratch of the Riccati path for LANES weight sets of an N-stage horizon (see _LG)."""
    return np.zeros((n * _NQ + _NS) * LANES)


def lane_values(lanes: np.ndarray, n: int, q: int, j: int = 0) -> np.ndarray:
    """Per-stage quantity q (e.g. LANE_U) of lane j, over the horizon (for tests)."""
    return lanes[q * LANES + j : n * _NQ * LANES : _NQ * LANES].copy()


@njit(cache=True, error_model="numpy")
def _lanes_start(nl: int, sv: np.ndarray, rn: np.ndarray) -> None:
    """P = Q, p = −Q r_N for lanes 0..nl−1 (sv: the lanes' own block)."""
    for j in range(nl):
        sv[(_LPM + 0) * LANES + j] = sv[(_LWT + 0) * LANES + j]
        sv[(_LPM + 1) * LANES + j] = 0.0
        sv[(_LPM + 2) * LANES + j] = 0.0
        sv[(_LPM + 3) * LANES + j] = 0.0
        sv[(_LPM + 4) * LANES + j] = sv[(_LWT + 1) * LANES + j]
        sv[(_LPM + 5) * LANES + j] = 0.0
        sv[(_LPM + 6) * LANES + j] = 0.0
        sv[(_LPM + 7) * LANES + j] = sv[(_LWT + 2) * LANES + j]
        sv[(_LPM + 8) * LANES + j] = 0.0
        sv[(_LPM + 9) * LANES + j] = sv[(_LWT + 3) * LANES + j]
        sv[(_LPV + 0) * LANES + j] = -sv[(_LWT + 0) * LANES + j] * rn[0]
        sv[(_LPV + 1) * LANES + j] = -sv[(_LWT + 1) * LANES + j] * rn[1]
        sv[(_LPV + 2) * LANES + j] = -sv[(_LWT + 2) * LANES + j] * rn[2]
        sv[(_LPV + 3) * LANES + j] = -sv[(_LWT + 3) * LANES + j] * rn[3]


@njit(cache=True, error_model="numpy")
def _lanes_stage(
    nl: int,
    blk: np.ndarray,
    sv: np.ndarray,
    last: bool,
    ez: float,
    r: np.ndarray,
    a: tuple[float, float, float, float, float, float],
    b: tuple[float, float, float, float],
    ulo: float,
    uhi: float,
) -> None:
    """One backward Riccati stage for lanes 0..nl−1: the stage's gains into blk, P and p
    of the stage before it into sv (unless ``last``). One lane per SIMD lane: the loop
    body is straight-line code on per-lane locals, so LLVM vectorises it."""
    a01, a02, a03, a12, a13, a23 = a
    b0, b1, b2, b3 = b
    r0, r1, r2, r3 = r[0], r[1], r[2], r[3]
    for j in range(nl):
        p00, p01 = sv[(_LPM + 0) * LANES + j], sv[(_LPM + 1) * LANES + j]
        p02, p03 = sv[(_LPM + 2) * LANES + j], sv[(_LPM + 3) * LANES + j]
        p11, p12 = sv[(_LPM + 4) * LANES + j], sv[(_LPM + 5) * LANES + j]
        p13, p22 = sv[(_LPM + 6) * LANES + j], sv[(_LPM + 7) * LANES + j]
        p23, p33 = sv[(_LPM + 8) * LANES + j], sv[(_LPM + 9) * LANES + j]
        q0, q1 = sv[(_LPV + 0) * LANES + j], sv[(_LPV + 1) * LANES + j]
        q2, q3 = sv[(_LPV + 2) * LANES + j], sv[(_LPV + 3) * LANES + j]
        pb0 = p00 * b0 + p01 * b1 + p02 * b2 + p03 * b3
        pb1 = p01 * b0 + p11 * b1 + p12 * b2 + p13 * b3
        pb2 = p02 * b0 + p12 * b1 + p22 * b2 + p23 * b3
        pb3 = p03 * b0 + p13 * b1 + p23 * b2 + p33 * b3
        blk[(_LPB + 0) * LANES + j], blk[(_LPB + 1) * LANES + j] = pb0, pb1
        blk[(_LPB + 2) * LANES + j], blk[(_LPB + 3) * LANES + j] = pb2, pb3
        blk[_LBP * LANES + j] = b0 * q0 + b1 * q1 + b2 * q2 + b3 * q3
        f = blk[_LFIX * LANES + j]
        held = f != 0.0
        ubar = (ulo if f > 0.0 else uhi) if held else 0.0
        h0 = p00 * ez + q0 + pb0 * ubar
        h1 = p01 * ez + q1 + pb1 * ubar
        h2 = p02 * ez + q2 + pb2 * ubar
        h3 = p03 * ez + q3 + pb3 * ubar
        s = sv[(_LWT + 4) * LANES + j] + b0 * pb0 + b1 * pb1 + b2 * pb2 + b3 * pb3
        blk[_LS * LANES + j] = s
        bh = b0 * h0 + b1 * h1 + b2 * h2 + b3 * h3
        g0 = 0.0 if held else pb0 / s  # K = (PB)ᵀA / s, A upper triangular
        g1 = 0.0 if held else (pb0 * a01 + pb1) / s
        g2 = 0.0 if held else (pb0 * a02 + pb1 * a12 + pb2) / s
        g3 = 0.0 if held else (pb0 * a03 + pb1 * a13 + pb2 * a23 + pb3) / s
        blk[(_LG + 0) * LANES + j], blk[(_LG + 1) * LANES + j] = g0, g1
        blk[(_LG + 2) * LANES + j], blk[(_LG + 3) * LANES + j] = g2, g3
        blk[_LK * LANES + j] = -ubar if held else bh / s
        if last:
            continue
        bh = 0.0 if held else bh
        # PA (its first column is P's), then P ← AᵀPA − s KᵀK + Q and p ← (A − BK)ᵀh − Q r
        x01, x11 = p00 * a01 + p01, p01 * a01 + p11
        x02 = p00 * a02 + p01 * a12 + p02
        x12 = p01 * a02 + p11 * a12 + p12
        x22 = p02 * a02 + p12 * a12 + p22
        x03 = p00 * a03 + p01 * a13 + p02 * a23 + p03
        x13 = p01 * a03 + p11 * a13 + p12 * a23 + p13
        x23 = p02 * a03 + p12 * a13 + p22 * a23 + p23
        x33 = p03 * a03 + p13 * a13 + p23 * a23 + p33
        s0, s1, s2, s3 = s * g0, s * g1, s * g2, s * g3
        sv[(_LPM + 0) * LANES + j] = p00 - s0 * g0 + sv[(_LWT + 0) * LANES + j]
        sv[(_LPM + 1) * LANES + j] = x01 - s0 * g1
        sv[(_LPM + 2) * LANES + j] = x02 - s0 * g2
        sv[(_LPM + 3) * LANES + j] = x03 - s0 * g3
        sv[(_LPM + 4) * LANES + j] = a01 * x01 + x11 - s1 * g1 + sv[(_LWT + 1) * LANES + j]
        sv[(_LPM + 5) * LANES + j] = a01 * x02 + x12 - s1 * g2
        sv[(_LPM + 6) * LANES + j] = a01 * x03 + x13 - s1 * g3
        sv[(_LPM + 7) * LANES + j] = (
            a02 * x02 + a12 * x12 + x22 - s2 * g2 + sv[(_LWT + 2) * LANES + j]
        )
        sv[(_LPM + 8) * LANES + j] = a02 * x03 + a12 * x13 + x23 - s2 * g3
        sv[(_LPM + 9) * LANES + j] = (
            a03 * x03 + a13 * x13 + a23 * x23 + x33 - s3 * g3 + sv[(_LWT + 3) * LANES + j]
        )
        sv[(_LPV + 0) * LANES + j] = h0 - g0 * bh - sv[(_LWT + 0) * LANES + j] * r0
        sv[(_LPV + 1) * LANES + j] = a01 * h0 + h1 - g1 * bh - sv[(_LWT + 1) * LANES + j] * r1
        sv[(_LPV + 2) * LANES + j] = (
            a02 * h0 + a12 * h1 + h2 - g2 * bh - sv[(_LWT + 2) * LANES + j] * r2
        )
        sv[(_LPV + 3) * LANES + j] = (
            a03 * h0 + a13 * h1 + a23 * h2 + h3 - g3 * bh - sv[(_LWT + 3) * LANES + j] * r3
        )


@njit(cache=True, error_model="numpy")
def _lanes_forward(
    nl: int,
    src: np.ndarray,
    blk: np.ndarray,
    zi: float,
    a: tuple[float, float, float, float, float, float],
    b: tuple[float, float, float, float],
) -> None:
    """u_i = −K_i x_i − k_i and x_{i+1} into blk for lanes 0..nl−1, x_i from src
    (the lanes' x₀, or the stage before's predicted state)."""
    a01, a02, a03, a12, a13, a23 = a
    b0, b1, b2, b3 = b
    for j in range(nl):
        y0, y1 = src[0 * LANES + j], src[1 * LANES + j]
        y2, y3 = src[2 * LANES + j], src[3 * LANES + j]
        ui = -(
            blk[(_LG + 0) * LANES + j] * y0
            + blk[(_LG + 1) * LANES + j] * y1
            + blk[(_LG + 2) * LANES + j] * y2
            + blk[(_LG + 3) * LANES + j] * y3
        )
        ui -= blk[_LK * LANES + j]
        blk[_LU * LANES + j] = ui
        blk[(_LXP + 0) * LANES + j] = y0 + a01 * y1 + a02 * y2 + a03 * y3 + b0 * ui - zi
        blk[(_LXP + 1) * LANES + j] = y1 + a12 * y2 + a13 * y3 + b1 * ui
        blk[(_LXP + 2) * LANES + j] = y2 + a23 * y3 + b2 * ui
        blk[(_LXP + 3) * LANES + j] = y3 + b3 * ui


@njit(cache=True, inline="always")
def _step_model(v: float, ts: float) -> tuple[tuple[float, ...], tuple[float, float, float, float]]:
    """The off-diagonal entries of A (a01, a02, a03, a12, a13, a23; its diagonal is 1) and B
    of one planner step Ts at speed v."""
    vt = v * ts
    a = (vt, vt * v * ts / 2, vt * v * ts * ts / 6, vt, vt * ts / 2, ts)
    b = (v * v * ts**4 / 24, v * ts**3 / 6, ts * ts / 2, ts)
    return a, b


@njit(cache=True)
def _lanes_pass(
    nl: int, ln: np.ndarray, v: float, zh: np.ndarray, rh: np.ndarray, c: Consts
) -> None:
    """The horizon's optimum by a Riccati recursion for lanes 0..nl−1 of ``ln``, each with
    its own weights, x₀ and held inputs (_LFIX: +1 at u_min, −1 at u_max).

    With x_{i+1} = A x_i + B u_i + E z_i, Q = diag(w_d, w_θ, w_κ, w_κ̇) on x_1..x_N and
    w_u on u: backward from P = Q, p = −Q r_N, a free stage has s = w_u + BᵀPB,
    K = BᵀPA/s, k = Bᵀ(P E z + p)/s, P ← AᵀPA − s KᵀK + Q, p ← (A − BK)ᵀ(P E z + p) − Q r;
    a held one K = 0, k = −ū, P ← AᵀPA + Q, p ← Aᵀ(P E z + P B ū + p) − Q r. Forward,
    u_i = −K_i x_i − k_i. The stage blocks keep the gains, s, U, the predicted X and
    the costate terms PB, Bᵀp (for the held inputs' multipliers).
    """
    n = zh.shape[0]
    ts, ulo, uhi = c.bounds[10], c.bounds[8], c.bounds[9]
    a, b = _step_model(v, ts)
    vt = v * ts
    block = _NQ * LANES
    sv = ln[n * block :]
    _lanes_start(nl, sv, rh[n - 1])
    for i in range(n - 1, -1, -1):
        blk = ln[i * block : (i + 1) * block]
        _lanes_stage(nl, blk, sv, i == 0, -vt * zh[i], rh[i - 1], a, b, ulo, uhi)
    _lanes_forward(nl, sv[_LX0 * LANES :], ln[:block], vt * zh[0], a, b)
    for i in range(1, n):
        prev = ln[(i - 1) * block + _LXP * LANES : i * block]
        _lanes_forward(nl, prev, ln[i * block : (i + 1) * block], vt * zh[i], a, b)


@njit(cache=True, inline="always")
def _at(ln: np.ndarray, i: int, q: int, j: int) -> int:
    """Index of stage i's quantity q of lane j."""
    return (i * _NQ + q) * LANES + j


@njit(cache=True)
def _load_lane(
    ln: np.ndarray, n: int, j: int, x0: np.ndarray, wts: np.ndarray, warm: np.ndarray, nwarm: int
) -> None:
    """Lane j's x₀, weights and held inputs (the warm start's input bounds)."""
    sv = n * _NQ * LANES
    for r in range(4):
        ln[sv + (_LX0 + r) * LANES + j] = x0[r]
    for r in range(5):
        ln[sv + (_LWT + r) * LANES + j] = wts[r]
    for i in range(n):
        ln[_at(ln, i, _LFIX, j)] = 0.0
    for i in range(nwarm):
        if 0 <= warm[i] < 2 * n:
            ln[_at(ln, warm[i] % n, _LFIX, j)] = 1.0 if warm[i] < n else -1.0


@njit(cache=True)
def _copy_lane(src: np.ndarray, j: int, dst: np.ndarray) -> None:
    """Everything of lane j of src into lane 0 of dst."""
    for q in range(src.shape[0] // LANES):
        dst[q * LANES] = src[q * LANES + j]


@njit(cache=True)
def _wrong_sign(ln: np.ndarray, n: int, j: int, i: int) -> float:
    """How far lane j's held input i has its multiplier on the wrong side (> 0: release
    it), from the last pass's costate, ∂J/∂u_i = 2(w_u u_i + (PB)ᵀx_{i+1} + Bᵀp): at
    u_min ∂J/∂u ≥ 0, at u_max ≤ 0."""
    wu = ln[(n * _NQ + _LWT + 4) * LANES + j]
    grad = wu * ln[_at(ln, i, _LU, j)] + ln[_at(ln, i, _LBP, j)]
    for r in range(4):
        grad += ln[_at(ln, i, _LPB + r, j)] * ln[_at(ln, i, _LXP + r, j)]
    return -grad * ln[_at(ln, i, _LFIX, j)]


@njit(cache=True)
def _exchange(ln: np.ndarray, n: int, j: int, ulo: float, uhi: float) -> int:
    """One primal-dual active-set update of lane j after a pass: hold each free input
    outside the box, release each held input whose multiplier has the wrong sign; how
    many changed."""
    changed = 0
    for i in range(n):
        fi, ui = _at(ln, i, _LFIX, j), ln[_at(ln, i, _LU, j)]
        if ln[fi] == 0.0:
            if ui < ulo or ui > uhi:
                ln[fi] = 1.0 if ui < ulo else -1.0
                changed += 1
        elif _wrong_sign(ln, n, j, i) > 0.0:
            ln[fi] = 0.0
            changed += 1
    return changed


@njit(cache=True)
def _primal_active_set(
    ln: np.ndarray, v: float, zh: np.ndarray, rh: np.ndarray, c: Consts, uc: np.ndarray
) -> bool:
    """The primal active-set method on lane 0's input bounds from its held set (see
    :func:`riccati`); True at an optimum within 4N passes. ``uc``: scratch of N."""
    n = zh.shape[0]
    ulo, uhi = c.bounds[8], c.bounds[9]
    _lanes_pass(1, ln, v, zh, rh, c)
    for i in range(n):
        fi, ui = _at(ln, i, _LFIX, 0), ln[_at(ln, i, _LU, 0)]
        uc[i] = ui
        if ln[fi] == 0.0 and (ui < ulo or ui > uhi):
            ln[fi] = 1.0 if ui < ulo else -1.0
            uc[i] = ulo if ui < ulo else uhi
    for _ in range(4 * n):
        _lanes_pass(1, ln, v, zh, rh, c)
        alpha, block = 1.0, -1
        for i in range(n):
            if ln[_at(ln, i, _LFIX, 0)] == 0.0:
                ui = ln[_at(ln, i, _LU, 0)]
                step = ui - uc[i]
                if ui < ulo and step < 0.0 and (ulo - uc[i]) / step < alpha:
                    alpha, block = (ulo - uc[i]) / step, i
                elif ui > uhi and step > 0.0 and (uhi - uc[i]) / step < alpha:
                    alpha, block = (uhi - uc[i]) / step, i
        if block >= 0:
            for i in range(n):
                if ln[_at(ln, i, _LFIX, 0)] == 0.0:
                    uc[i] += alpha * (ln[_at(ln, i, _LU, 0)] - uc[i])
            lower = ln[_at(ln, block, _LU, 0)] < ulo
            ln[_at(ln, block, _LFIX, 0)] = 1.0 if lower else -1.0
            uc[block] = ulo if lower else uhi
            continue
        for i in range(n):
            uc[i] = ln[_at(ln, i, _LU, 0)]
        release, most = -1, 0.0
        for i in range(n):
            if ln[_at(ln, i, _LFIX, 0)] != 0.0:
                wrong = _wrong_sign(ln, n, 0, i)
                if wrong > most:
                    release, most = i, wrong
        if release < 0:
            return True
        ln[_at(ln, release, _LFIX, 0)] = 0.0
    return False


@njit(cache=True)
def _settle(
    ln: np.ndarray, v: float, zh: np.ndarray, rh: np.ndarray, c: Consts, uc: np.ndarray
) -> bool:
    """Lane 0 after a first pass whose exchange changed its held set: the primal-dual
    passes left, then the primal method; True at an optimum on the input bounds."""
    n = zh.shape[0]
    for _ in range(_PDAS_PASSES - 1):
        _lanes_pass(1, ln, v, zh, rh, c)
        if _exchange(ln, n, 0, c.bounds[8], c.bounds[9]) == 0:
            return True
    return _primal_active_set(ln, v, zh, rh, c, uc)


@njit(cache=True)
def _holds_state_row(warm: np.ndarray, nwarm: int, n: int) -> bool:
    """Whether the working set warm[:nwarm] (global ids) holds a state bound."""
    ids = warm[:nwarm]
    return bool(np.any((ids >= 2 * n) & (ids < 10 * n)))


@njit(cache=True)
def _accept(ln: np.ndarray, n: int, j: int, c: Consts, warm: np.ndarray) -> int:
    """Lane j's solution on the input bounds, if every predicted state lies within its
    bounds: the held set into warm and its size; −1 if a state bound is violated."""
    for i in range(n):
        for r in range(4):
            x = ln[_at(ln, i, _LXP + r, j)]
            if not c.bounds[r] <= x <= c.bounds[4 + r]:
                return -1
    m = 0
    for i in range(n):
        f = ln[_at(ln, i, _LFIX, j)]
        if f != 0.0:
            warm[m] = i if f > 0.0 else n + i
            m += 1
    return m


@njit(cache=True)
def riccati(
    x0: np.ndarray,
    v: float,
    zh: np.ndarray,
    rh: np.ndarray,
    wts: np.ndarray,
    c: Consts,
    w: Work,
    ln: np.ndarray,
    warm: np.ndarray,
    nwarm: int,
) -> tuple[bool, int]:
    """Solve the QP by Riccati recursions in lane 0 of ``ln`` when no state bound is
    active: (solved, size of the held set, which then replaces warm[:nwarm]).

    Each pass solves the horizon with the held inputs on their bounds. From the
    warm start's held set (the last sample's), a primal-dual active-set method
    first: after a pass every free input outside the box is held on the bound it
    crosses and every held input whose multiplier has the wrong sign (from the
    costate) is released, all at once; a pass that changes nothing satisfies the
    KKT conditions on the input bounds. That takes 1–3 passes where the set changes
    by many inputs (behind a dead time a long stretch of the horizon meets u_min
    together), against one pass per input for a primal method. It can cycle, so
    after _PDAS_PASSES a primal active-set method takes over from the box-clipped
    iterate: it steps towards each pass's optimum until a free input meets its
    bound (which is then held) and releases one wrong-signed held input at an
    optimum inside the box, which ends. When the KKT conditions hold and every
    predicted state lies within its bounds, that is the QP's unique solution.
    About 5 k flops a pass against the condensed solve's 40 k, and no refinement:
    it never forms the condensed Hessian, whose condition number is about 1e12.
    Most steps have no active bound or only input bounds (98 % of the test track's
    at the paper's weights); the others go to the dual active-set method.
    :func:`closed_loops` takes the first pass for LANES weight sets at once.
    """
    n = zh.shape[0]
    _load_lane(ln, n, 0, x0, wts, warm, nwarm)
    _lanes_pass(1, ln, v, zh, rh, c)
    changed = _exchange(ln, n, 0, c.bounds[8], c.bounds[9])
    if changed and not _settle(ln, v, zh, rh, c, w.fv[_X]):
        return False, 0  # no optimum on the input bounds within the passes allowed
    m = _accept(ln, n, 0, c, warm)
    return m >= 0, max(m, 0)


@njit(cache=True)
def riccati_derivative(n: int, v: float, rh: np.ndarray, c: Consts, w: Work, ln: np.ndarray,
                       j: int) -> None:  # fmt: skip
    """DERIV = [du₀/dx₀, du₀/dp] of lane j's Riccati solution, on its held inputs.

    du₀/dx₀ = −K₀. For the weights, the adjoint ŷ = H_F⁻¹e₀ is the horizon's own
    optimal response to a unit linear term on u₀: ŷ₀ = 1/(2 s₀), then ŷ_i = −K_i x_i
    from x₁ = B ŷ₀ (0 where an input is held: K_i = 0); du₀/dw_c = −2 (Γ_c ŷ)ᵀ(X_c − R_c)
    and du₀/dw_u = −2 ŷᵀU, as :func:`derivative` has them on a working set.
    """
    deriv = w.fv[_DERIV]
    if ln[_at(ln, 0, _LFIX, j)] != 0.0:
        deriv[:] = 0.0
        return  # u₀ sits on its bound: locally constant
    (a01, a02, a03, a12, a13, a23), b = _step_model(v, c.bounds[10])
    yi = 1.0 / (2.0 * ln[_at(ln, 0, _LS, j)])
    acc_u = yi * ln[_at(ln, 0, _LU, j)]
    x = (b[0] * yi, b[1] * yi, b[2] * yi, b[3] * yi)
    e0 = e1 = e2 = e3 = 0.0  # Σ_i (Γ_c ŷ)_i (X_c − R_c)_i, i ascending
    for i in range(n):
        xp = _at(ln, i, _LXP, j)
        e0 += x[0] * (ln[xp] - rh[i, 0])
        e1 += x[1] * (ln[xp + LANES] - rh[i, 1])
        e2 += x[2] * (ln[xp + 2 * LANES] - rh[i, 2])
        e3 += x[3] * (ln[xp + 3 * LANES] - rh[i, 3])
        if i == n - 1:
            break
        g = _at(ln, i + 1, _LG, j)
        yi = -(ln[g] * x[0] + ln[g + LANES] * x[1] + ln[g + 2 * LANES] * x[2]
               + ln[g + 3 * LANES] * x[3])  # fmt: skip
        acc_u += yi * ln[_at(ln, i + 1, _LU, j)]
        x = (
            x[0] + a01 * x[1] + a02 * x[2] + a03 * x[3] + b[0] * yi,
            x[1] + a12 * x[2] + a13 * x[3] + b[1] * yi,
            x[2] + a23 * x[3] + b[2] * yi,
            x[3] + b[3] * yi,
        )
    for r in range(4):
        deriv[r] = -ln[_at(ln, 0, _LG + r, j)]
    deriv[4], deriv[5], deriv[6], deriv[7] = -2.0 * e0, -2.0 * e1, -2.0 * e2, -2.0 * e3
    deriv[8] = -2.0 * acc_u


@njit(cache=True)
def derivative(
    m: int, n: int, v: float, rh: np.ndarray, wts: np.ndarray, c: Consts, w: Work
) -> None:
    """DERIV = [du₀/dx₀, du₀/dp] on the factorised final working set (one adjoint solve)."""
    _derivative(m, n, n, v, rh, wts, c, w)


@njit(cache=True)
def derivative_soft(
    m: int, n: int, v: float, rh: np.ndarray, wts: np.ndarray, c: Consts, ws: Work
) -> None:
    """DERIV of :func:`plan_soft`'s u₀: as :func:`derivative`, on the N + 4 variables, and
    ρ = soft_penalty · max p adds du₀/dρ = −ŷ_εᵀ(2ε + 1) to the largest weight's entry."""
    _derivative(m, n, n + N_SLACKS, v, rh, wts, c, ws)


@njit(cache=True)
def _derivative(
    m: int, n: int, nv: int, v: float, rh: np.ndarray, wts: np.ndarray, c: Consts, w: Work
) -> None:
    """DERIV on the factorised final working set of a QP in nv variables, the N inputs
    first (nv > N: the softened QP's slacks after them)."""
    deriv, fixed, act = w.fv[_DERIV], w.iv[_FIXED], w.iv[_ACT]
    deriv[:] = 0.0
    if fixed[0] != 0:
        return  # u₀ sits on its bound: locally constant
    nf, mg = np.int64(0), np.int64(0)
    for j in range(nv):
        if fixed[j] == 0:
            nf += 1
    for i in range(m):
        if act[i] >= 2 * nv:
            mg += 1
    qd, y, dsc, u = w.fv[_QD], w.fv[_Z], w.fv[_DSC], w.fv[_U]
    qd[:] = 0.0
    qd[0] = -1.0
    if w.iv[_STATE, _BY_SEARCH]:
        _gi_step(m, nv, w, qd, y)
    else:
        _solve(nf, mg, nv, qd, w.fv[_ZERO], w.fv[_ZERO], y, w)
    d0 = dsc[0]
    yhat = w.fv[_R]  # scratch: ŷ = D₀ D y
    for j in range(n):
        yhat[j] = d0 * dsc[j] * y[j]
    gy = w.sx[_FREE]  # scratch (the free response is done with): Γŷ
    gy[:] = 0.0
    sc = (v * v, v, 1.0, 1.0)
    for k in range(4):
        _toeplitz_apply(c.toeplitz[0, k], sc[k], yhat, n, gy[:, k])
    xp = w.sx[_XP]
    for k in range(4):
        acc = 0.0
        for i in range(n):
            acc += gy[i, k] * (xp[i, k] - rh[i, k])
        deriv[4 + k] = -2.0 * acc
    acc = 0.0
    for j in range(n):
        acc += yhat[j] * u[j]
    deriv[8] = -2.0 * acc
    if nv > n:  # ρ's share: ∂(H, g)/∂ρ on the slacks is (2I, 1), and ρ moves with max p
        acc = 0.0
        for k in range(nv - n):
            acc -= d0 * dsc[n + k] * y[n + k] * (2.0 * u[n + k] + 1.0)
        top = 0
        for r in range(1, 5):
            if wts[r] > wts[top]:
                top = r
        deriv[4 + top] += c.bounds[12] * acc
    # du₀/dx₀ = Σₙ wₙᵀ Aⁿ⁺¹ with wₙ = −2 Q (Γŷ)ₙ + Σ_{active rows at n} σ μ̂ e_c
    for i in range(n):
        for k in range(4):
            gy[i, k] *= -2.0 * wts[k]
    gen, cid, cnu, ug = w.iv[_GEN], w.iv[_CID], w.fv[_CNU], w.fv[_UG]
    for kk in range(mg):
        row = act[gen[kk]] - 2 * nv
        lower = cid[row] < 6 * n
        rid = cid[row] - (2 if lower else 6) * n
        gy[rid // 4, rid % 4] += (1.0 if lower else -1.0) * d0 * ug[kk] / cnu[row]
    ts = c.bounds[10]
    vt = v * ts
    a01, a02, a03 = vt, vt * vt / 2, vt * vt * ts / 6
    a12, a13, a23 = vt, vt * ts / 2, ts
    h0, h1, h2, h3 = 0.0, 0.0, 0.0, 0.0
    for i in range(n - 1, -1, -1):  # Horner: h ← Aᵀ(h + wᵢ)
        h0, h1, h2, h3 = h0 + gy[i, 0], h1 + gy[i, 1], h2 + gy[i, 2], h3 + gy[i, 3]
        h0, h1, h2, h3 = (
            h0,
            a01 * h0 + h1,
            a02 * h0 + a12 * h1 + h2,
            a03 * h0 + a13 * h1 + a23 * h2 + h3,
        )
    deriv[0], deriv[1], deriv[2], deriv[3] = h0, h1, h2, h3


@njit(cache=True)
def _step_matrices(v: float, t: float, a: np.ndarray, b: np.ndarray, e: np.ndarray) -> None:
    """A, B, E of the exact zero-order-hold step over t into a, b, e (as ``model.discretize``)."""
    v2 = v * v
    a[:] = 0.0
    for i in range(4):
        a[i, i] = 1.0
    a[0, 1] = v * t
    a[0, 2] = v2 * t**2 / 2
    a[0, 3] = v2 * t**3 / 6
    a[1, 2] = v * t
    a[1, 3] = v * t**2 / 2
    a[2, 3] = t
    b[0], b[1], b[2], b[3] = v2 * t**4 / 24, v * t**3 / 6, t**2 / 2, t
    e[0], e[1], e[2], e[3] = -v * t, 0.0, 0.0, 0.0


@njit(cache=True)
def _input_sensitivity(
    du: np.ndarray, s: np.ndarray, fac: np.ndarray, wcols: np.ndarray, out: np.ndarray
) -> None:
    """out = dU₀/dθ = ∂u₀/∂x₀ S + ∂u₀/∂p · ∂p/∂θ for the carried columns: column q < len(wcols)
    is θ entry wcols[q] = c·K + j, scaling weight c by fac[c, j]; the columns after them
    (tuned plant parameters) act through x₀ only."""
    knots = fac.shape[1]
    for col in range(wcols.shape[0]):
        c, j = wcols[col] // knots, wcols[col] % knots
        dv = du[4 + c] * fac[c, j]
        for r in range(4):
            dv += du[r] * s[r, col]
        out[col] = dv
    for col in range(wcols.shape[0], out.shape[0]):
        dv = 0.0
        for r in range(4):
            dv += du[r] * s[r, col]
        out[col] = dv


@njit(cache=True)
def _propagate(
    a: np.ndarray, b: np.ndarray, dv: np.ndarray, s: np.ndarray, out: np.ndarray
) -> None:
    """out = A S + B dU₀/dθ (the ideal plant)."""
    for col in range(dv.shape[0]):
        for r in range(4):
            acc = b[r] * dv[col]
            for kk in range(4):
                acc += a[r, kk] * s[kk, col]
            out[r, col] = acc


@njit(cache=True, inline="always")
def _plant_step(
    i: int,
    k: int,
    x: np.ndarray,
    dt: float,
    v: float,
    z: float,
    states: np.ndarray,
    inputs: np.ndarray,
    actual: np.ndarray,
    plant: PlantArrays,
    out: np.ndarray,
) -> bool:
    """The vehicle's ξ = [d, θ, κ_a, κ̇_a] at k+1 into ``out`` on the delay_lag plant
    (``components.plants.advance``); True where the rate limit binds."""
    pf, pg, psrc = plant.f, plant.g, plant.src
    xi = (x[0], x[1], actual[i, k, 0], actual[i, k, 1])
    for r in range(4):
        acc = plant.const[k, r]
        for cc in range(4):
            acc += pf[k, r, cc] * xi[cc]
        for lidx in range(psrc.shape[1]):
            j = psrc[k, lidx]
            if j >= 0:
                acc += (
                    pg[k, lidx, r, 0] * states[i, j, 2]
                    + pg[k, lidx, r, 1] * states[i, j, 3]
                    + pg[k, lidx, r, 2] * inputs[i, j]
                )
        out[r] = acc
    rate = plant.rate
    limit = rate * dt
    if abs(out[2] - xi[2]) > limit:
        up = out[2] > xi[2]
        y1 = xi[2] + (limit if up else -limit)
        out[0] = x[0] + dt * v * (x[1] - z) + v * v * dt * dt * (2.0 * xi[2] + y1) / 6.0
        out[1] = x[1] + v * dt * (xi[2] + y1) / 2.0
        out[2] = y1
        out[3] = rate if up else -rate
        return True
    return False


@njit(cache=True)
def _plant_sensitivity(
    i: int,
    k: int,
    dt: float,
    v: float,
    limited: bool,
    sens: np.ndarray,
    sens_actual: np.ndarray,
    dus: np.ndarray,
    plant: PlantArrays,
    states: np.ndarray,
    inputs: np.ndarray,
    actual: np.ndarray,
    out: np.ndarray,
) -> None:
    """The vehicle's d, θ, κ_a, κ̇_a sensitivities at k+1 through the delay_lag plant's map
    (``plants.advance_sensitivity``) into sens[i, k+1, :2] and sens_actual[i, k+1]; the
    last Q columns add the maps' own derivatives acting on the run's ξ_k and commands.
    ``out`` is scratch of 4."""
    pf, pg, psrc = plant.f, plant.g, plant.src
    sk, ak = sens[i, k], sens_actual[i, k]
    q = plant.df.shape[1]
    first_plant = dus.shape[2] - q
    now = (states[i, k, 0], states[i, k, 1], actual[i, k, 0], actual[i, k, 1])
    for col in range(dus.shape[2]):
        xi = (sk[0, col], sk[1, col], ak[0, col], ak[1, col])
        if limited:
            out[2] = xi[2]
            out[1] = xi[1] + v * dt * xi[2]
            out[0] = xi[0] + dt * v * xi[1] + v * v * dt * dt * 0.5 * xi[2]
            out[3] = 0.0
        else:
            for r in range(4):
                acc = 0.0
                for cc in range(4):
                    acc += pf[k, r, cc] * xi[cc]
                for lidx in range(psrc.shape[1]):
                    j = psrc[k, lidx]
                    if j >= 0:
                        acc += (
                            pg[k, lidx, r, 0] * sens[i, j, 2, col]
                            + pg[k, lidx, r, 1] * sens[i, j, 3, col]
                            + pg[k, lidx, r, 2] * dus[i, j, col]
                        )
                if col >= first_plant:
                    c = col - first_plant
                    acc += plant.dconst[k, c, r]
                    for cc in range(4):
                        acc += plant.df[k, c, r, cc] * now[cc]
                    for lidx in range(psrc.shape[1]):
                        j = psrc[k, lidx]
                        if j >= 0:
                            acc += (
                                plant.dg[k, c, lidx, r, 0] * states[i, j, 2]
                                + plant.dg[k, c, lidx, r, 1] * states[i, j, 3]
                                + plant.dg[k, c, lidx, r, 2] * inputs[i, j]
                            )
                out[r] = acc
        sens[i, k + 1, 0, col], sens[i, k + 1, 1, col] = out[0], out[1]
        sens_actual[i, k + 1, 0, col], sens_actual[i, k + 1, 1, col] = out[2], out[3]


@njit(cache=True, nogil=True)
def closed_loops(
    kstart: np.ndarray,
    states: np.ndarray,
    inputs: np.ndarray,
    sens: np.ndarray,
    want_sens: bool,
    v: np.ndarray,
    dt: np.ndarray,
    zh: np.ndarray,
    rh: np.ndarray,
    zs: np.ndarray,
    wts: np.ndarray,
    fac: np.ndarray,
    wcols: np.ndarray,
    c: Consts,
    w: Work,
    ws: Work,
    warm: np.ndarray,
    nwarm: np.ndarray,
    status: np.ndarray,
    softened: np.ndarray,
    plant: PlantArrays,
    dus: np.ndarray,
    actual: np.ndarray,
    sens_actual: np.ndarray,
) -> None:
    """Closed-loop runs for m parameter sets, set i from sample kstart[i] on.

    ``wts`` (m×n×5, or m×1×5 for constant weights) are the weights at each sample,
    ``fac`` (m×n×5×K, or m×1×5×K) their derivatives by θ (see ``components.parameters``).
    The sensitivities carry the weight entries ``wcols`` of θ (a tuning's free ones, in
    order), then every tuned plant parameter: each column is the full Jacobian's.
    Where the hard QP is infeasible, the softened one is solved (:func:`plan_soft`, in
    ``ws``, sized for N + 4 variables) and softened[i, k] set; after a softened step the
    softened QP comes first (:func:`plan_beyond`). warm (m × (N + 4)) holds either's
    working set. A run stops at the first sample whose QP is not solved
    OPTIMAL: kstart[i] is left there and status[i] tells why (the caller takes that
    step with the reference planner and calls again); finished runs get kstart[i] = n − 1. A
    run whose step leaves the corridor stops after it with status DIVERGED.
    Sensitivities S = dx/dθ (m×n×4×P) follow S⁺ = A S + B dU₀/dθ on the ideal plant,
    and the plant's own map on ``delay_lag`` (``plant.kind`` 1): there ``states`` are
    the planner's [d, θ, κ_p, κ̇_p], ``actual`` (m×n×2) the vehicle's κ_a, κ̇_a with
    their sensitivities in ``sens_actual``, and ``dus`` (m×n×P) keeps each step's
    dU₀/dθ for the commands the delay reaches back to.

    Up to LANES sets advance in lockstep, sample by sample: one Riccati pass solves
    all their QPs at once, a set per SIMD lane, and a set whose QP needs more (held
    inputs changing, a state bound) continues alone from a copy of its lane. The
    arithmetic of each lane is that of a lone run, so every set's run is bit-for-bit
    the same in any company.
    """
    n_steps, horizon = v.shape[0] - 1, zh.shape[1]
    scheduled = wts.shape[1] > 1
    ln, one = make_lanes(horizon), make_lanes(horizon)
    sc = np.empty((5, max(4, sens.shape[3])))
    running = np.zeros(LANES, dtype=np.bool_)
    zero = np.zeros(4)
    for g in range(0, wts.shape[0], LANES):  # sets g..g+nl−1 in the lanes of ln
        nl = min(LANES, wts.shape[0] - g)
        for j in range(nl):
            status[g + j] = OPTIMAL
            running[j] = kstart[g + j] < n_steps
            _load_lane(ln, horizon, j, zero, wts[g + j, 0], warm[g + j], 0)  # idle lanes' values
        while True:
            k = n_steps
            for j in range(nl):
                if running[j]:
                    k = min(k, kstart[g + j])
            if k == n_steps:
                break
            ks = k if scheduled else 0
            riccati_needed = False  # by a set whose last step was within the envelope
            for j in range(nl):
                i = g + j
                if running[j] and kstart[i] == k:
                    _load_lane(ln, horizon, j, states[i, k], wts[i, ks], warm[i], nwarm[i])
                    riccati_needed |= not (k > 0 and softened[i, k - 1])
            if riccati_needed:
                _lanes_pass(nl, ln, v[k], zh[k], rh[k], c)
            for j in range(nl):
                i = g + j
                if not (running[j] and kstart[i] == k):
                    continue
                src, sj = ln, j
                # after a softened step most likely beyond it still: no Riccati path, so
                # that a set's step is the same whether a companion needed the pass or not
                beyond = k > 0 and softened[i, k - 1]
                free = not beyond and _exchange(ln, horizon, j, c.bounds[8], c.bounds[9]) == 0
                # a state bound in the last working set most likely binds again, and the
                # Riccati path cannot hold it: settling its inputs first would be wasted
                if not free and not beyond and not _holds_state_row(warm[i], nwarm[i], horizon):
                    if nl > 1:
                        _copy_lane(ln, j, one)
                        src, sj = one, 0
                    free = _settle(src, v[k], zh[k], rh[k], c, w.fv[_X])
                m = _accept(src, horizon, sj, c, warm[i]) if free else -1
                soft = False
                if m >= 0:  # no state bound active: solved on the input bounds
                    nwarm[i] = m
                    u0 = src[_at(src, 0, _LU, sj)]
                else:
                    free = False
                    if beyond:
                        st, m, soft = plan_beyond(states[i, k], v[k], zh[k], rh[k],
                                                  wts[i, ks], c, w, ws, warm[i],
                                                  nwarm[i])  # fmt: skip
                    else:
                        st, m = plan(states[i, k], v[k], zh[k], rh[k], wts[i, ks], c, w,
                                     warm[i], nwarm[i])  # fmt: skip
                        if st == INFEASIBLE:  # beyond the envelope: the softened QP
                            soft = True
                            st, m = plan_soft(states[i, k], v[k], zh[k], rh[k], wts[i, ks],
                                              c, ws, warm[i], nwarm[i])  # fmt: skip
                            if st != OPTIMAL:  # the reference's softened QP, its last resort
                                st = INFEASIBLE
                    nwarm[i] = m
                    if st != OPTIMAL:
                        status[i] = st
                        nwarm[i] = 0
                        running[j] = False
                        continue
                    u0 = (ws if soft else w).fv[_U, 0]
                    softened[i, k] = soft
                if not _take_step(i, k, ks, u0, free, soft, m, src, sj, sc, states, inputs,
                                  sens, want_sens, v, dt, rh, zs, wts, fac, wcols, c, w, ws,
                                  plant, dus, actual, sens_actual):  # fmt: skip
                    status[i] = DIVERGED
                    running[j] = False
                kstart[i] = k + 1
                if kstart[i] >= n_steps:
                    running[j] = False


@njit(cache=True)
def _take_step(
    i: int,
    k: int,
    ks: int,
    u0: float,
    free: bool,
    soft: bool,
    m: int,
    ln: np.ndarray,
    j: int,
    sc: np.ndarray,
    states: np.ndarray,
    inputs: np.ndarray,
    sens: np.ndarray,
    want_sens: bool,
    v: np.ndarray,
    dt: np.ndarray,
    rh: np.ndarray,
    zs: np.ndarray,
    wts: np.ndarray,
    fac: np.ndarray,
    wcols: np.ndarray,
    c: Consts,
    w: Work,
    ws: Work,
    plant: PlantArrays,
    dus: np.ndarray,
    actual: np.ndarray,
    sens_actual: np.ndarray,
) -> bool:
    """Set i's step k with input u₀ (from lane j of ``ln`` if ``free``, else from the
    condensed solve on working set m in ``w``, or in ``ws`` if ``soft``): the plant,
    and the sensitivities if wanted. False when the step leaves the corridor."""
    horizon = rh.shape[1]
    a, b, e, nxt, dv = w.rm[0], sc[0], sc[1], sc[2], sc[4, : sens.shape[3]]
    x = states[i, k]
    inputs[i, k] = u0
    if want_sens:
        if free:
            riccati_derivative(horizon, v[k], rh[k], c, w, ln, j)
        elif soft:
            derivative_soft(m, horizon, v[k], rh[k], wts[i, ks], c, ws)
        else:
            derivative(m, horizon, v[k], rh[k], wts[i, ks], c, w)
        _input_sensitivity((ws if soft else w).fv[_DERIV], sens[i, k], fac[i, ks], wcols, dv)
    _step_matrices(v[k], dt[k], a, b, e)
    if plant.kind == 1:
        limited = _plant_step(i, k, x, dt[k], v[k], zs[k], states, inputs, actual, plant, nxt)
        for r in range(2, 4):  # the plan's κ_p, κ̇_p: the planner's own model
            acc = b[r] * u0 + e[r] * zs[k]
            for col in range(4):
                acc += a[r, col] * x[col]
            states[i, k + 1, r] = acc
        states[i, k + 1, 0], states[i, k + 1, 1] = nxt[0], nxt[1]
        actual[i, k + 1, 0], actual[i, k + 1, 1] = nxt[2], nxt[3]
        if want_sens:
            dus[i, k] = dv
            _plant_sensitivity(
                i, k, dt[k], v[k], limited, sens, sens_actual, dus, plant, states,
                inputs, actual, sc[3],
            )  # fmt: skip
            for col in range(dv.shape[0]):
                for r in range(2, 4):
                    acc = b[r] * dv[col]
                    for kk in range(4):
                        acc += a[r, kk] * sens[i, k, kk, col]
                    sens[i, k + 1, r, col] = acc
    else:
        for r in range(4):
            acc = b[r] * u0 + e[r] * zs[k]
            for col in range(4):
                acc += a[r, col] * x[col]
            states[i, k + 1, r] = acc
        if want_sens:
            _propagate(a, b, dv, sens[i, k], sens[i, k + 1])
    return abs(states[i, k + 1, 0]) <= c.bounds[11]
