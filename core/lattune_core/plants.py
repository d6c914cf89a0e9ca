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

:class:`DynamicBicycle`: a car with linear tyres behind a steering actuator (dead time
and lag), for components that command a steering angle (Apollo's LQR).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .drive import DriveLog
from .errors import ConfigError

PLANTS = ("ideal", "delay_lag")
# plant parameters that can be tuned, with their bounds (s)
TUNABLE: dict[str, tuple[float, float]] = {"delay_s": (0.0, 1.0), "tau_s": (0.0, 2.0)}


@dataclass(frozen=True)
class Plant:
    """The re-simulated vehicle: ``model`` and, for ``delay_lag``, its actuator.

    ``tuned`` names plant parameters tuned with the weights (``delay_s``, ``tau_s``);
    their values here are the start values. ``steer_bias`` offsets the steering report
    from the wheels' angle, a sensor error the car's own estimator has to find (Autoware's
    steering offset removal); a component whose plant has no steering report refuses it.
    """

    model: str = "ideal"
    delay_s: float = field(default=0.0, metadata={"help": "dead time T_d of the actuator (s)"})
    tau_s: float = field(default=0.0, metadata={"help": "first-order lag τ of the actuator (s)"})
    rate_limit: float = field(
        default=float("inf"), metadata={"help": "largest |κ̇| the actuator reaches (1/(m·s))"}
    )
    tuned: tuple[str, ...] = ()
    steer_bias: float = field(
        default=0.0, metadata={"help": "the steering report's offset from the wheels' angle (rad)"}
    )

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
        if not np.isfinite(float(self.steer_bias)):
            raise ConfigError(f"plant steer_bias must be a number of rad, got {self.steer_bias}")
        object.__setattr__(self, "steer_bias", float(self.steer_bias))
        if self.model == "ideal" and (self.delay_s or self.tau_s or self.tuned or self.steer_bias):
            raise ConfigError(
                "the ideal plant has no dead time, lag or steering offset: set plant model = "
                '"delay_lag"'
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
        return Plant(
            self.model, fields["delay_s"], fields["tau_s"], self.rate_limit, self.tuned,
            self.steer_bias,
        )  # fmt: skip

    def describe(self) -> dict[str, object]:
        out: dict[str, object] = {"model": self.model}
        if not self.ideal:
            out |= {"delay_s": self.delay_s, "tau_s": self.tau_s, "rate_limit": self.rate_limit}
        if self.steer_bias:
            out["steer_bias"] = self.steer_bias
        if self.tuned:
            out["tuned"] = list(self.tuned)
        return out

    def prepare(self, drive: DriveLog, zs: np.ndarray) -> PlantData:
        """The per-step maps F, G, e (module docstring) for this drive, and their
        derivatives by each tuned parameter; zs the held headings."""
        if self.steer_bias:
            raise ConfigError(
                "plant steer_bias: this delay_lag plant steers by curvature and has no "
                "steering report to offset; leave it out"
            )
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


def _ex(h: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e^{−h/τ}, E₁ = ∫₀ʰ e^{−s/τ} ds and E₂ = ∫₀ʰ∫₀ˢ e^{−r/τ} dr ds, stable for all h/τ."""
    if tau == 0.0:
        zero = np.zeros_like(h)
        return zero, zero, zero
    x = h / tau
    decay = np.exp(-x)
    e1 = -tau * np.expm1(-x)
    e2 = tau * tau * (x + np.expm1(-x))
    small = x < 0.5  # x + expm1(−x) = x²/2 − x³/6 + …: sum the series, no cancellation
    xs = x[small]
    term, series = xs * xs / 2.0, np.zeros_like(xs)
    for i in range(3, 20):
        series += term
        term = term * (-xs / i)
    e2[small] = tau * tau * series
    return decay, e1, e2


def _pieces(
    h: np.ndarray, v: np.ndarray, tau: float, t0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Φ (M×4×4), Ψ (M×4×3) and ε (M×4) of M stretches of lengths h over which a command
    c = [κ, κ̇, u], t0 seconds into its piece, drives the lag and the kinematics; the
    fourth row is the actuator's rate κ̇_a at the stretch's end."""
    decay, e1, e2 = _ex(h, tau)
    m, one, zero = len(h), np.ones_like(h), np.zeros_like(h)
    # the command over the stretch, p(s) = p0 + p1 s + p2 s²/2, from c: p = T c
    t_mat = np.stack(
        [np.stack([one, t0, t0 * t0 / 2.0], -1), np.stack([zero, one, t0], -1),
         np.stack([zero, zero, one], -1)], axis=1,
    )  # fmt: skip
    # q = p − τ p′ + τ² p″ (the lag's particular solution), as q = M p
    m_mat = np.array([[1.0, -tau, tau * tau], [0.0, 1.0, -tau], [0.0, 0.0, 1.0]])
    q_of_c = np.matmul(m_mat, t_mat)
    # κ_a(h), κ̇_a(h), I₁ and I₂ are each a·q + b·A₀ with A₀ = κ_a(0) − q₀
    rate_decay = decay / tau if tau > 0 else zero  # κ̇_a = q₁ + q₂ s − A₀ e^{−s/τ}/τ
    rows = np.stack(
        [
            np.stack([v * v * (h * h / 2.0 - e2), v * v * h**3 / 6.0, v * v * h**4 / 24.0], -1),
            np.stack([v * (h - e1), v * h * h / 2.0, v * h**3 / 6.0], -1),
            np.stack([1.0 - decay, h, h * h / 2.0], -1),
            np.stack([rate_decay, one, h], -1),
        ],
        axis=1,
    )
    psi = np.matmul(rows, q_of_c)
    phi = np.zeros((m, 4, 4))
    phi[:, 0, 0], phi[:, 0, 1], phi[:, 0, 2] = 1.0, v * h, v * v * e2  # d⁺ = d + vθh + v²I₂ − vzh
    phi[:, 1, 1], phi[:, 1, 2] = 1.0, v * e1  # θ⁺ = θ + v I₁
    phi[:, 2, 2] = decay  # κ_a⁺
    phi[:, 3, 2] = -rate_decay  # κ̇_a⁺: from κ_a(0), never from the old rate
    eps = np.zeros((m, 4))
    eps[:, 0] = -v * h
    return phi, psi, eps


_Maps = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # F, const, G, src


def _delay_lag_steps(drive: DriveLog, zs: np.ndarray, delay: float, tau: float) -> _Maps:
    """Per step k: F, the constant part, and G of the commands it spans (src; −1: none).

    Step k sees the commands of the times (t_k − T_d, t_{k+1} − T_d]: the one active
    at its start (−1 before the first sample: the recorded κ₀ held, a constant) and
    each that starts inside, a piece each, all steps at once.
    """
    t, v = np.asarray(drive.t, dtype=float), np.asarray(drive.v, dtype=float)
    n = len(t)
    lo, hi = t[:-1] - delay, t[1:] - delay
    first = np.searchsorted(t, lo, side="right") - 1  # the command active at lo (−1: pre)
    starts = t[: n - 1]  # commands exist for samples 0..n−2
    inside = np.searchsorted(starts, hi, side="left") - np.searchsorted(starts, lo, side="right")
    width = int(inside.max(initial=0)) + 1
    cuts = np.empty((n - 1, width + 1))
    cuts[:, 0] = lo
    for piece in range(1, width + 1):
        j = first + piece
        ok = (j <= n - 2) & (np.take(t, np.clip(j, 0, n - 1)) < hi) & (cuts[:, piece - 1] < hi)
        cuts[:, piece] = np.where(ok, np.take(t, np.clip(j, 0, n - 1)), hi)
    pre = np.array([float(drive.kappa[0]), 0.0, 0.0])
    f = np.tile(np.eye(4), (n - 1, 1, 1))
    const = np.zeros((n - 1, 4))
    g = np.zeros((n - 1, width, 4, 3))
    src = np.full((n - 1, width), -1, dtype=np.int64)
    for piece in range(width):
        a, b = cuts[:, piece], cuts[:, piece + 1]
        real = b > a
        j = first + piece
        t0 = np.where(j >= 0, a - np.take(t, np.clip(j, 0, n - 1)), 0.0)
        phi, psi, eps = _pieces(np.where(real, b - a, 0.0), v[:-1], tau, t0)
        phi[~real], psi[~real], eps[~real] = np.eye(4), 0.0, 0.0
        f = np.matmul(phi, f)
        g[:, :piece] = np.matmul(phi[:, None], g[:, :piece])
        const = np.einsum("kij,kj->ki", phi, const) + eps * zs[:, None]
        command = real & (j >= 0)
        g[command, piece] = psi[command]
        src[command, piece] = j[command]
        held = real & (j < 0)
        const[held] += psi[held] @ pre
    return f, const, g, src


# relative step of the central differences of the maps by a tuned T_d or τ: the maps are
# smooth closed forms between breakpoints, so these are exact to about 1e-10
_MAP_STEP = 1e-6


def _padded(maps: _Maps, width: int) -> _Maps:
    f, const, g, src = maps
    extra = width - g.shape[1]
    if extra == 0:
        return maps
    return (
        f,
        const,
        np.concatenate([g, np.zeros((len(g), extra, 4, 3))], axis=1),
        np.concatenate([src, np.full((len(src), extra), -1, dtype=np.int64)], axis=1),
    )


def _map_derivatives(
    drive: DriveLog, zs: np.ndarray, values: dict[str, float], name: str, base: _Maps
) -> tuple[_Maps, int]:
    """∂F, ∂const and ∂G per step by ``name``: central differences of the maps, one-sided
    on a step whose spanned commands change within the difference (a breakpoint); and
    the width all three share."""
    value = values[name]
    h = _MAP_STEP * max(value, 1e-3)
    low = max(value - h, 0.0)
    plus = _delay_lag_steps(drive, zs, **{**values, name: value + h})
    minus = _delay_lag_steps(drive, zs, **{**values, name: low})
    width = max(base[2].shape[1], plus[2].shape[1], minus[2].shape[1])
    base, plus, minus = (_padded(m, width) for m in (base, plus, minus))
    same_p = (plus[3] == base[3]).all(axis=1)
    same_m = (minus[3] == base[3]).all(axis=1)
    both = same_p & same_m
    # central where the breakpoints stay, else the side where they do, else 0
    hi_side = [np.where(_wide(same_p, b), p, b) for b, p in zip(base, plus, strict=True)]
    lo_side = [np.where(_wide(same_m, b), m, b) for b, m in zip(base, minus, strict=True)]
    span = np.where(both, value + h - low, np.where(same_p, h, np.where(same_m, value - low, 1.0)))
    derivs = tuple(
        (hs - ls) / span.reshape((-1,) + (1,) * (hs.ndim - 1))
        for hs, ls in zip(hi_side[:3], lo_side[:3], strict=True)
    )
    return (*derivs, base[3]), width  # type: ignore[return-value]


def _wide(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    return mask.reshape((-1,) + (1,) * (like.ndim - 1))


def _delay_lag_maps(
    drive: DriveLog,
    zs: np.ndarray,
    delay: float,
    tau: float,
    rate_limit: float,
    tuned: tuple[str, ...] = (),
) -> PlantData:
    values = {"delay": delay, "tau": tau}
    maps = _delay_lag_steps(drive, zs, delay, tau)
    derivs = []
    for name in tuned:
        deriv, width = _map_derivatives(drive, zs, values, name.removesuffix("_s"), maps)
        maps = _padded(maps, width)
        derivs.append(deriv)
    width = max([maps[2].shape[1], *(d[2].shape[1] for d in derivs)])
    maps = _padded(maps, width)
    derivs = [_padded(d, width) for d in derivs]
    f, const, g, src = maps
    n1, q = len(f), len(tuned)
    return PlantData(
        f=f,
        g=g,
        src=src,
        const=const,
        rate_limit=rate_limit,
        df=np.stack([d[0] for d in derivs], axis=1) if q else np.empty((n1, 0, 4, 4)),
        dg=np.stack([d[2] for d in derivs], axis=1) if q else np.empty((n1, 0, width, 4, 3)),
        dconst=np.stack([d[1] for d in derivs], axis=1) if q else np.empty((n1, 0, 4)),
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


# -- the dynamic bicycle --------------------------------------------------------------------


@dataclass(frozen=True)
class DynamicBicycle:
    """A car with linear tyres behind a steering actuator, for controllers that steer.

    The state is ξ = [d, ψ, v_y, r]: the rear axle's lateral offset from the reference,
    the heading, the lateral velocity at the centre of mass and the yaw rate; the speed
    v_x is replayed. The axle stiffnesses ``cf``, ``cr`` (N/rad) give the forces
    F_f = cf (δ − (v_y + lf r)/v_x), F_r = −cr (v_y − lr r)/v_x, with
    m (v̇_y + v_x r) = F_f + F_r, Iz ṙ = lf F_f − lr F_r; lf, lr and Iz from the axle
    masses as Apollo's ``LatController`` has them (lf = L m_r/m, Iz = lf² m_f + lr² m_r).
    The tyres' 1/v_x is taken at v_x ≥ ``min_speed``.

    The actuator: the wheel angle δ follows the command sent ``dead_time`` earlier
    through a first-order lag ``tau`` (exact over a step), within ±``max_steer``.
    """

    cf: float
    cr: float
    mass_front: float
    mass_rear: float
    wheelbase: float
    dead_time: float = 0.0
    tau: float = 0.0
    max_steer: float = float("inf")
    min_speed: float = 0.1

    def __post_init__(self) -> None:
        if min(self.cf, self.cr, self.mass_front, self.mass_rear, self.wheelbase) <= 0:
            raise ConfigError("dynamic bicycle: stiffnesses, masses and wheel base must be > 0")
        if self.dead_time < 0 or self.tau < 0 or not self.min_speed > 0:
            raise ConfigError("dynamic bicycle: dead time and lag ≥ 0, min_speed > 0")

    @property
    def mass(self) -> float:
        return self.mass_front + self.mass_rear

    @property
    def lf(self) -> float:
        return self.wheelbase * (1.0 - self.mass_front / self.mass)

    @property
    def lr(self) -> float:
        return self.wheelbase * (1.0 - self.mass_rear / self.mass)

    @property
    def iz(self) -> float:
        return self.lf * self.lf * self.mass_front + self.lr * self.lr * self.mass_rear

    def lateral(self, v: float) -> tuple[np.ndarray, np.ndarray]:
        """ẋ = A x + B δ for x = [v_y, r] at speed v (A with its v and 1/v terms)."""
        v = max(v, self.min_speed)
        m, iz, lf, lr, cf, cr = self.mass, self.iz, self.lf, self.lr, self.cf, self.cr
        a = np.array(
            [
                [-(cf + cr) / (m * v), (lr * cr - lf * cf) / (m * v) - v],
                [(lr * cr - lf * cf) / (iz * v), -(lf * lf * cf + lr * lr * cr) / (iz * v)],
            ]
        )
        return a, np.array([cf / m, lf * cf / iz])

    def actuate(self, delta: float, command: float, h: float) -> float:
        """δ after h with the delayed command held: the lag exactly, then the limit."""
        lag = math.exp(-h / self.tau) if self.tau > 0 else 0.0
        new = command + (delta - command) * lag
        return min(max(new, -self.max_steer), self.max_steer)

    def step(
        self,
        xi: np.ndarray,
        delta: float,
        new_delta: float,
        v: float,
        theta_r: float,
        h: float,
    ) -> np.ndarray:
        """ξ after h: [v_y, r] by the trapezoidal rule (A-stable at low speed) with δ from
        ``delta`` to ``new_delta``; ψ by the trapezoid of r; d by the midpoint rule,
        ḋ = v sin(ψ − θ_r) + (v_y − lr r) cos(ψ − θ_r), θ_r and v half-way through."""
        a, b = self.lateral(v)
        x = xi[2:]
        lhs = np.eye(2) - 0.5 * h * a
        rhs = x + 0.5 * h * (a @ x) + 0.5 * h * b * (delta + new_delta)
        x_new = np.linalg.solve(lhs, rhs)
        psi_new = xi[1] + 0.5 * h * (x[1] + x_new[1])
        psi_mid, vy_mid, r_mid = 0.5 * (xi[1] + psi_new), *(0.5 * (x + x_new))
        rel = psi_mid - theta_r
        d_new = xi[0] + h * (v * math.sin(rel) + (vy_mid - self.lr * r_mid) * math.cos(rel))
        return np.array([d_new, psi_new, x_new[0], x_new[1]])
