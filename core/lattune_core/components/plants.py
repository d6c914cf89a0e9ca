"""Plants: what a component drives in the re-simulation.

``ideal``: the component's own prediction model (the paper's: x⁺ = A x + B u + E z).

``delay_lag``: the component commands a curvature profile, which reaches the
road through a dead time T_d, a first-order lag τ and a rate limit r:

    κ_c(t) = κ_p,j + κ̇_p,j (t − t_j) + u_j (t − t_j)²/2 for t_j ≤ t < t_{j+1}: the
             plan made at sample j, from the plan's own curvature κ_p and rate κ̇_p
             there (trajectory stitching, as production planners do: planning κ
             from the measured one would restart each plan from where the wheels
             were T_d ago), and from the measured d and θ,
    τ κ̇_a(t) + κ_a(t) = κ_c(t − T_d),     |κ̇_a| ≤ r,
    θ̇ = v κ_a,   ḋ = v (θ − θ_r),          v replayed from the recording.

The plan's κ_p, κ̇_p evolve as in the planner's model (κ̇_p⁺ = κ̇_p + Δt u, …); the
vehicle's d, θ, κ_a and κ̇_a are what the run reports and the cost compares.
Before the first sample the command is the recorded κ₀ held. Between samples
the delayed command is a sequence of quadratic pieces (one per command it
spans), and the lag driven by a quadratic has the closed form
κ_a = q(t) + (κ_a(0) − q(0)) e^{−t/τ} with q = p − τ p′ + τ² p″, so each step is
an exact linear map of the vehicle's ξ = [d, θ, κ_a, κ̇_a] and the commands it spans:

    ξ⁺ = F_k ξ + Σ_l G_k,l c_{j(k,l)} + e_k z_k + g_pre,k,     c_j = [κ_p,j, κ̇_p,j, u_j].

F, G, e depend on the recording's times and speeds and on T_d and τ only, so
they are computed once per drive (:meth:`Plant.prepare`), and a run (states, and
its sensitivities through the same maps) stays one compiled pass. With
T_d = τ = 0 every step equals the ideal one to rounding.

The rate limit, where it binds, holds κ_a to r·Δt per step and takes it as a ramp
over the step for θ and d (it acts at the recorded sample rate).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from ..drive import DriveLog
from ..errors import ConfigError

PLANTS = ("ideal", "delay_lag")
# plant parameters that can be tuned, with their bounds (s)
TUNABLE: dict[str, tuple[float, float]] = {"delay_s": (0.0, 1.0), "tau_s": (0.0, 2.0)}


@dataclass(frozen=True)
class Plant:
    """The re-simulated vehicle: ``model`` and, for ``delay_lag``, its actuator.

    ``tuned`` names plant parameters tuned with the weights (``delay_s``, ``tau_s``);
    their values here are the start values.
    """

    model: str = "ideal"
    delay_s: float = field(default=0.0, metadata={"help": "dead time T_d of the actuator (s)"})
    tau_s: float = field(default=0.0, metadata={"help": "first-order lag τ of the actuator (s)"})
    rate_limit: float = field(
        default=float("inf"), metadata={"help": "largest |κ̇| the actuator reaches (1/(m·s))"}
    )
    tuned: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "tuned", tuple(self.tuned))
        if self.model not in PLANTS:
            raise ConfigError(f"unknown plant {self.model!r}; choose from {list(PLANTS)}")
        for name in ("delay_s", "tau_s"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"plant {name} must be a number ≥ 0 s, got {value:g}")
            object.__setattr__(self, name, value)
        if not float(self.rate_limit) > 0:
            raise ConfigError(f"plant rate_limit must be positive, got {self.rate_limit:g}")
        object.__setattr__(self, "rate_limit", float(self.rate_limit))
        if self.model == "ideal" and (self.delay_s or self.tau_s or self.tuned):
            raise ConfigError(
                'the ideal plant has no dead time or lag: set plant model = "delay_lag"'
            )
        for name in self.tuned:
            if name not in TUNABLE:
                raise ConfigError(
                    f"cannot tune plant parameter {name!r}; tunable: {sorted(TUNABLE)}"
                )
            lo, hi = TUNABLE[name]
            if not lo < getattr(self, name) < hi:
                raise ConfigError(
                    f"plant {name} is tuned from its value, which must lie in ({lo:g}, {hi:g}) s,"
                    f" got {getattr(self, name):g}"
                )

    @property
    def ideal(self) -> bool:
        return self.model == "ideal"

    def with_values(self, values: dict[str, float]) -> Plant:
        """The same plant with some parameters replaced (a tuned delay or τ)."""
        fields = {"delay_s": self.delay_s, "tau_s": self.tau_s, **values}
        return Plant(self.model, fields["delay_s"], fields["tau_s"], self.rate_limit, self.tuned)

    def describe(self) -> dict[str, object]:
        out: dict[str, object] = {"model": self.model}
        if not self.ideal:
            out |= {"delay_s": self.delay_s, "tau_s": self.tau_s, "rate_limit": self.rate_limit}
        if self.tuned:
            out["tuned"] = list(self.tuned)
        return out

    def prepare(self, drive: DriveLog, zs: np.ndarray) -> PlantData:
        """The per-step maps F, G, e (module docstring) for this drive, and their
        derivatives by each tuned parameter; zs the held headings."""
        return _delay_lag_maps(
            drive, zs, self.delay_s, self.tau_s, self.rate_limit, tuple(self.tuned)
        )


IDEAL = Plant()


@dataclass(frozen=True, eq=False)
class PlantData:
    """Per step k: F (n−1×4×4), G (n−1×L×4×3) for the commands src (n−1×L, −1: none),
    the constant part (e z + the held pre-start command, n−1×4) and the rate limit;
    and ∂F, ∂G, ∂const by each of the Q tuned parameters (n−1×Q×4×4, n−1×Q×L×4×3,
    n−1×Q×4; Q = 0 when none is tuned)."""

    f: np.ndarray
    g: np.ndarray
    src: np.ndarray
    const: np.ndarray
    rate_limit: float
    df: np.ndarray
    dg: np.ndarray
    dconst: np.ndarray


def _ex(h: float, tau: float) -> tuple[float, float, float]:
    """e^{−h/τ}, E₁ = ∫₀ʰ e^{−s/τ} ds and E₂ = ∫₀ʰ∫₀ˢ e^{−r/τ} dr ds, stable for all h/τ."""
    if tau == 0.0:
        return 0.0, 0.0, 0.0
    x = h / tau
    decay = np.exp(-x)
    e1 = -tau * np.expm1(-x)
    if x < 0.5:  # x + expm1(−x) = x²/2 − x³/6 + …: sum the series, no cancellation
        term, e2s = x * x / 2.0, 0.0
        for i in range(3, 20):
            e2s += term
            term *= -x / i
        e2 = tau * tau * e2s
    else:
        e2 = tau * tau * (x + np.expm1(-x))
    return decay, e1, e2


def _piece(h: float, v: float, tau: float, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Φ (4×4), Ψ (4×3) and ε (4) of one stretch of length h over which a command
    c = [κ, κ̇, u], t0 seconds into its piece, drives the lag and the kinematics; the
    fourth row is the actuator's rate κ̇_a at the stretch's end."""
    decay, e1, e2 = _ex(h, tau)
    # the command over the stretch, p(s) = p0 + p1 s + p2 s²/2, from c: p = T c
    t_mat = np.array([[1.0, t0, t0 * t0 / 2.0], [0.0, 1.0, t0], [0.0, 0.0, 1.0]])
    # q = p − τ p′ + τ² p″ (the lag's particular solution), as q = M p
    m_mat = np.array([[1.0, -tau, tau * tau], [0.0, 1.0, -tau], [0.0, 0.0, 1.0]])
    # from q and A₀ = κ_a(0) − q₀: κ_a(h), ∫κ_a and ∬κ_a
    poly_y = np.array([1.0, h, h * h / 2.0])
    poly_i1 = np.array([h, h * h / 2.0, h**3 / 6.0])
    poly_i2 = np.array([h * h / 2.0, h**3 / 6.0, h**4 / 24.0])
    q_of_c = m_mat @ t_mat
    e0 = np.array([1.0, 0.0, 0.0])
    # each of κ_a(h), I₁, I₂ = a·q + b·A₀ with A₀ = y0 − e0·q
    y_c = (poly_y - decay * e0) @ q_of_c
    rate_decay = decay / tau if tau > 0 else 0.0  # κ̇_a = q₁ + q₂ s − A₀ e^{−s/τ}/τ
    rate_c = (np.array([0.0, 1.0, h]) + rate_decay * e0) @ q_of_c
    i1_c = (poly_i1 - e1 * e0) @ q_of_c
    i2_c = (poly_i2 - e2 * e0) @ q_of_c
    phi = np.array(
        [
            [1.0, v * h, v * v * e2, 0.0],  # d⁺ = d + v θ h + v² I₂ − v z h
            [0.0, 1.0, v * e1, 0.0],  # θ⁺ = θ + v I₁
            [0.0, 0.0, decay, 0.0],  # κ_a⁺
            [0.0, 0.0, -rate_decay, 0.0],  # κ̇_a⁺: from κ_a(0), never from the old rate
        ]
    )
    psi = np.vstack([v * v * i2_c, v * i1_c, y_c, rate_c])
    eps = np.array([-v * h, 0.0, 0.0, 0.0])
    return phi, psi, eps


_Step = tuple[np.ndarray, np.ndarray, list[tuple[int, np.ndarray]]]


def _delay_lag_steps(drive: DriveLog, zs: np.ndarray, delay: float, tau: float) -> list[_Step]:
    """Per step k: F, the constant part and the (command, G) pairs of the commands it spans."""
    t, v = np.asarray(drive.t, dtype=float), np.asarray(drive.v, dtype=float)
    n = len(t)
    pre = np.array([float(drive.kappa[0]), 0.0, 0.0])
    steps: list[_Step] = []
    for k in range(n - 1):
        lo, hi = t[k] - delay, t[k + 1] - delay  # the command times this step sees
        # breakpoints: command starts t_j inside (lo, hi)
        first = int(np.searchsorted(t, lo, side="right")) - 1  # command active at lo (−1: pre)
        cuts = [lo]
        j = first + 1
        while j < n - 1 and t[j] < hi:
            cuts.append(t[j])
            j += 1
        cuts.append(hi)
        f = np.eye(4)
        contrib: list[tuple[int, np.ndarray]] = []
        const = np.zeros(4)
        for piece, (a, b) in enumerate(itertools.pairwise(cuts)):
            src = first + piece
            t0 = a - t[src] if src >= 0 else 0.0
            phi, psi, eps = _piece(b - a, float(v[k]), tau, t0)
            f = phi @ f
            contrib = [(s, phi @ g) for s, g in contrib]
            const = phi @ const + eps * float(zs[k])
            if src >= 0:
                contrib.append((src, psi))
            else:
                const = const + psi @ pre
        steps.append((f, const, contrib))
    return steps


# relative step of the central differences of the maps by a tuned T_d or τ: the maps are
# smooth closed forms between breakpoints, so these are exact to about 1e-10
_MAP_STEP = 1e-6


def _map_derivatives(
    drive: DriveLog, zs: np.ndarray, values: dict[str, float], name: str, base: list[_Step]
) -> list[_Step]:
    """∂F, ∂const and ∂G per step by ``name``: central differences of the maps, one-sided
    on a step whose spanned commands change within the difference (a breakpoint)."""
    value = values[name]
    h = _MAP_STEP * max(value, 1e-3)
    low = max(value - h, 0.0)
    plus = _delay_lag_steps(drive, zs, **{**values, name: value + h})
    minus = _delay_lag_steps(drive, zs, **{**values, name: low})
    out: list[_Step] = []
    for b, p, m in zip(base, plus, minus, strict=True):
        sources = [src for src, _ in b[2]]
        same_p = [src for src, _ in p[2]] == sources
        same_m = [src for src, _ in m[2]] == sources
        hi_side, lo_side, width = (p, m, value + h - low) if same_p and same_m else (
            (p, b, h) if same_p else (b, m, value - low) if same_m else (b, b, 1.0)
        )  # fmt: skip
        out.append(
            (
                (hi_side[0] - lo_side[0]) / width,
                (hi_side[1] - lo_side[1]) / width,
                [
                    (src, (gh - gl) / width)
                    for (src, gh), (_, gl) in zip(hi_side[2], lo_side[2], strict=True)
                ],
            )
        )
    return out


def _delay_lag_maps(
    drive: DriveLog,
    zs: np.ndarray,
    delay: float,
    tau: float,
    rate_limit: float,
    tuned: tuple[str, ...] = (),
) -> PlantData:
    values = {"delay": delay, "tau": tau}
    steps = _delay_lag_steps(drive, zs, delay, tau)
    derivs = [_map_derivatives(drive, zs, values, name.removesuffix("_s"), steps) for name in tuned]
    n1, q = len(steps), len(tuned)
    width = max(1, max(len(c) for _, _, c in steps))
    fs, consts = np.empty((n1, 4, 4)), np.empty((n1, 4))
    gs = np.zeros((n1, width, 4, 3))
    src = np.full((n1, width), -1, dtype=np.int64)
    df, dconst = np.empty((n1, q, 4, 4)), np.empty((n1, q, 4))
    dg = np.zeros((n1, q, width, 4, 3))
    for k, (f, const, contrib) in enumerate(steps):
        fs[k], consts[k] = f, const
        for lidx, (s, g) in enumerate(contrib):
            gs[k, lidx], src[k, lidx] = g, s
        for c, deriv in enumerate(derivs):
            df[k, c], dconst[k, c] = deriv[k][0], deriv[k][1]
            for lidx, (_, g) in enumerate(deriv[k][2]):
                dg[k, c, lidx] = g
    return PlantData(
        f=fs, g=gs, src=src, const=consts, rate_limit=rate_limit, df=df, dg=dg, dconst=dconst
    )


def advance(
    data: PlantData,
    k: int,
    dt: float,
    v: float,
    z: float,
    x: np.ndarray,
    actual: np.ndarray,
    states: np.ndarray,
    inputs: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The planner's state x_{k+1} = [d, θ, κ_p, κ̇_p] and the vehicle's [κ_a, κ̇_a] at
    k+1, from x_k = ``x``, ``actual`` at k and the commands so far (states, inputs to k)."""
    xi = np.array([x[0], x[1], actual[0], actual[1]])
    out = data.f[k] @ xi + data.const[k]
    for lidx, j in enumerate(data.src[k]):
        if j >= 0:
            c = np.array([states[j, 2], states[j, 3], inputs[j]])
            out += data.g[k, lidx] @ c
    limit = data.rate_limit * dt
    if abs(out[2] - x[2]) > limit:
        sign = np.sign(out[2] - x[2])
        y1 = x[2] + sign * limit
        out[0] = x[0] + dt * v * (x[1] - z) + v * v * dt * dt * (2.0 * x[2] + y1) / 6.0
        out[1] = x[1] + v * dt * (x[2] + y1) / 2.0
        out[2] = y1
        out[3] = sign * data.rate_limit
    u = inputs[k]
    plan = np.array([out[0], out[1], x[2] + dt * x[3] + dt * dt / 2.0 * u, x[3] + dt * u])
    return plan, out[2:]


def advance_sensitivity(
    data: PlantData,
    k: int,
    dt: float,
    v: float,
    limited: bool,
    sens: np.ndarray,
    sens_actual: np.ndarray,
    dus: np.ndarray,
    run: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """d/dθ of :func:`advance`'s two results (4×P, 2×P), from the planner's states' and
    the vehicle's sensitivities to k and the inputs' dU/dθ (``dus``); the last Q columns
    are by the tuned plant parameters, whose maps' own derivatives act on the run's
    ``(states, actual, inputs)`` so far."""
    xi = np.vstack([sens[k, :2], sens_actual[k]])
    out = np.empty_like(xi)
    if limited:
        out[2] = xi[2]
        out[1] = xi[1] + v * dt * xi[2]
        out[0] = xi[0] + dt * v * xi[1] + v * v * dt * dt * 0.5 * xi[2]
        out[3] = 0.0
    else:
        out[:] = data.f[k] @ xi
        for lidx, j in enumerate(data.src[k]):
            if j >= 0:
                dc = np.vstack([sens[j, 2], sens[j, 3], dus[j]])
                out += data.g[k, lidx] @ dc
        states, actual, inputs = run
        now = np.array([states[k, 0], states[k, 1], actual[k, 0], actual[k, 1]])
        q = data.df.shape[1]
        for c in range(q):
            col = out.shape[1] - q + c
            out[:, col] += data.df[k, c] @ now + data.dconst[k, c]
            for lidx, j in enumerate(data.src[k]):
                if j >= 0:
                    command = np.array([states[j, 2], states[j, 3], inputs[j]])
                    out[:, col] += data.dg[k, c, lidx] @ command
    sk = sens[k]
    plan = np.vstack(
        [out[0], out[1], sk[2] + dt * sk[3] + dt * dt / 2.0 * dus[k], sk[3] + dt * dus[k]]
    )
    return plan, out[2:]


def rate_limited(data: PlantData, k: int, dt: float, before: float, after: float) -> bool:
    """Whether the rate limit bound κ_a on step k (``advance`` moved it by exactly r·Δt)."""
    return abs(after - before) >= data.rate_limit * dt * (1.0 - 1e-12)
