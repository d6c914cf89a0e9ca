"""The settings of a tuning run as one TOML file, shared by ``--batch --config`` and the app.

Every setting has the paper's default, so an empty file is a valid config; a
saved config lists everything, so a result can be reproduced from it. Values are
checked against the dataclasses' type hints (:func:`lattune_core.options.coerce`).

    component = "paper_mpc"        # what is tuned (the paper's planner; the only one so far)
    tuner = "gd"
    backend = "fast"               # or "casadi", the reference planner
    held = ["w_u"]                 # weights held at their start values ([] = all five free)
    max_iter = 50                  # the run's iteration cap (absent: none; --max-iter overrides)
    dask = "local:2"               # on Dask: local:N, tcp://host:8786 or a scheduler file
    [planner]   horizon, ts, x_min, x_max, u_min, u_max, soft_penalty
    [plant]     model = "ideal" | "delay_lag", delay_s, tau_s, rate_limit, tuned = ["delay_s"]
    [schedule]  speeds = [5.0, 15.0, 27.0] (m/s; absent: constant weights)
    [schedule.start]   w_d = [5.0, 0.5, 0.02] (one value per knot, or one for all)
    [weights.start] / [weights.lower] / [weights.upper]   w_d, w_theta, w_kappa, w_kappa_dot, w_u
    [tuners.gd] / [tuners.ukf] / ...   options of each tuner
    [import]    how a ROS 2 bag is imported: pose_topic, reference_topic, reference_csv,
                steering_topic, curvature, wheelbase, rate_hz, min_speed, max_distance, smoothing
    [cost]      scale = "given" | "noise", d, theta, kappa, kappa_dot: each channel's scale in J

    component = "autoware_mpc"     # Autoware's lateral MPC instead of the paper planner:
    params = "lateral_controller.param.yaml"   # its settings and start weights (optional)
    backend = "fast"               # or "reference", the NumPy port of mpc.cpp (OSQP itself)
    held = [...]                   # default: every weight but its 5 default free ones
    [cost]      ... steer, steering = "auto" | "on" | "off": the steering report's channel

For ``autoware_mpc`` there is no ``[planner]``: its settings are the ``params`` file's
(``MpcSettings.from_params``; without one Autoware's defaults, solver ``osqp``), and the
file's weights are the start values that ``[weights.start]``
may override.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
import tomli_w

from .atomic import atomic_write
from .backends import DEFAULT_BACKEND
from .components import DEFAULT_COMPONENT, Component, get_component
from .components.parameters import CONSTANT, Schedule
from .components.plants import IDEAL, Plant
from .compute import parse_dask
from .cost import CostScales
from .drive import DriveLog
from .errors import ConfigError, LattuneError
from .io.import_settings import ImportSettings
from .options import coerce, coerce_value
from .problem import TuningProblem, expand_bounds
from .settings import HELD_DEFAULT, PlannerSettings, WeightBounds, weights_dict
from .sim import Simulation
from .tuning import available_tuners, make_options


@dataclass(frozen=True)
class TuningConfig:
    """Everything a tuning run needs besides the drives."""

    planner: Any = field(default_factory=PlannerSettings)  # the component's settings
    bounds: WeightBounds = field(default_factory=WeightBounds)
    tuner: str = "gd"
    backend: str = DEFAULT_BACKEND
    held: tuple[str, ...] = HELD_DEFAULT
    tuner_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    max_iter: int | None = None
    import_settings: ImportSettings = field(default_factory=ImportSettings)
    dask: str | None = None  # where the closed loops run: a --dask value (None: this machine)
    cost: CostScales = field(default_factory=CostScales)
    component: str = DEFAULT_COMPONENT
    plant: Plant = IDEAL
    schedule: Schedule = CONSTANT
    # per-knot start values of scheduled weights ([schedule.start]); others start at bounds.p0
    schedule_start: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    params: str | None = None  # autoware_mpc: the .param.yaml its settings and start came from

    def simulation(self) -> Simulation:
        return Simulation(self.planner, self.plant, self.schedule, self.component)

    def problem(self, drives: tuple[DriveLog, ...]) -> TuningProblem:
        """The tuning problem of this config on ``drives``."""
        return TuningProblem(
            drives=drives,
            settings=self.planner,
            bounds=self.parameter_bounds(),
            backend=self.backend,
            held=self.held,
            plant=self.plant,
            schedule=self.schedule,
            component=self.component,
        )

    def parameter_bounds(self) -> WeightBounds:
        """Start values and bounds over θ: the weights at every knot, then the tuned plant
        parameters, with the per-knot starts of ``[schedule.start]``."""
        bounds = expand_bounds(self.bounds, self.simulation())
        if not self.schedule_start:
            return bounds
        p0 = bounds.p0.copy()
        for name, values in self.schedule_start.items():
            for speed, value in zip(self.schedule.speeds, values, strict=True):
                p0[bounds.names.index(f"{name}@{speed:g}")] = value
        return WeightBounds(p0, bounds.p_min, bounds.p_max, bounds.names, bounds.log)

    def options_for(self, method: str) -> Any:
        """The options dataclass of ``method``: defaults overridden by this config."""
        return make_options(method, self.tuner_options.get(method, {}))

    def with_options(self, method: str, **changes: Any) -> TuningConfig:
        merged = {**self.tuner_options.get(method, {}), **changes}
        make_options(method, merged)
        return dataclasses.replace(self, tuner_options={**self.tuner_options, method: merged})

    def to_dict(self) -> dict[str, Any]:
        """Every setting, the tuners' defaults included, as plain TOML/JSON values."""
        spec = get_component(self.component)
        planner: dict[str, Any] = {}
        if isinstance(self.planner, PlannerSettings):
            planner = dataclasses.asdict(self.planner)
            planner["x_min"], planner["x_max"] = list(planner["x_min"]), list(planner["x_max"])
        schedule: dict[str, Any] = {}
        if self.schedule.speeds:
            schedule = {"speeds": list(self.schedule.speeds)}
            if self.schedule_start:
                schedule["start"] = {k: list(v) for k, v in self.schedule_start.items()}
        plant = {k: v for k, v in dataclasses.asdict(self.plant).items() if k != "tuned"}
        plant["tuned"] = list(self.plant.tuned)
        if not np.isfinite(plant["rate_limit"]):
            del plant["rate_limit"]  # TOML has inf, but the default needs no line
        return {
            "component": self.component,
            "tuner": self.tuner,
            "backend": self.backend,
            "held": list(self.held),
            **({} if self.max_iter is None else {"max_iter": self.max_iter}),
            **({} if self.dask is None else {"dask": self.dask}),
            **({} if self.params is None else {"params": self.params}),
            **({"planner": planner} if planner else {}),
            "plant": plant,
            **({"schedule": schedule} if schedule else {}),
            "weights": {
                "start": weights_dict(self.bounds.p0, self.bounds.names),
                "lower": weights_dict(self.bounds.p_min, self.bounds.names),
                "upper": weights_dict(self.bounds.p_max, self.bounds.names),
            },
            "tuners": {
                name: _plain(dataclasses.asdict(self.options_for(name)))
                for name in sorted(available_tuners())
            },
            "import": dataclasses.asdict(self.import_settings),
            "cost": {k: getattr(self.cost, k) for k in self.cost.keys(spec.channels)},
        }


def _plain(values: Mapping[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def _weights(table: Any, default: np.ndarray, where: str, component: Component) -> np.ndarray:
    names = component.weight_names
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table of {', '.join(names)}")
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ConfigError(
            f"{where}: unknown weight(s) {', '.join(unknown)} of component {component.name}"
        )
    out = default.copy()
    for i, name in enumerate(names):
        if name in table:
            out[i] = coerce_value(float, table[name], f"{where}.{name}")
    return out


def _held(data: Mapping[str, Any], component: Component) -> tuple[str, ...]:
    """The ``held`` weights; the old key ``fixed`` is read too, but not both at once."""
    if "held" in data and "fixed" in data:
        raise ConfigError("give the held weights as 'held' (or the old 'fixed'), not both")
    key = "fixed" if "fixed" in data else "held"
    held = coerce_value(tuple[str, ...], data.get(key, list(component.held_default)), key)
    names = component.weight_names
    bad = [name for name in held if name.split("@")[0] not in names]
    if bad:
        raise ConfigError(
            f"{key}: unknown weight(s) {', '.join(bad)}; names are {', '.join(names)}"
        )
    return held


def _plant(table: Any) -> Plant:
    """``[plant]``: its model and, for delay_lag, the actuator (see :mod:`.components.plants`)."""
    if not isinstance(table, Mapping):
        raise ConfigError("[plant] must be a table: model, delay_s, tau_s, rate_limit, tuned")
    values = dict(table)
    if "model" in values and not isinstance(values["model"], str):
        raise ConfigError('plant.model must be a string: "ideal" or "delay_lag"')
    return coerce(Plant, values, "plant")


def _schedule(table: Any, component: Component) -> tuple[Schedule, dict[str, tuple[float, ...]]]:
    """``[schedule]``: the speed knots and the per-knot start values of ``[schedule.start]``."""
    if not isinstance(table, Mapping) or set(table) - {"speeds", "start"}:
        raise ConfigError("[schedule] takes speeds (m/s) and the table start")
    speeds = coerce_value(tuple[float, ...], table.get("speeds", []), "schedule.speeds")
    schedule = Schedule(speeds)
    start = table.get("start", {})
    if not isinstance(start, Mapping):
        raise ConfigError(f"schedule.start must be a table of {', '.join(component.weight_names)}")
    if start and not schedule.speeds:
        raise ConfigError("schedule.start needs schedule.speeds, the knots its values are at")
    unknown = sorted(set(start) - set(component.weight_names))
    if unknown:
        raise ConfigError(
            f"schedule.start: unknown weight(s) {', '.join(unknown)} of component {component.name}"
        )
    out: dict[str, tuple[float, ...]] = {}
    for name, value in start.items():
        where = f"schedule.start.{name}"
        if isinstance(value, list | tuple):
            values = coerce_value(tuple[float, ...], list(value), where)
            if len(values) != len(speeds):
                raise ConfigError(
                    f"{where}: {len(values)} values for {len(speeds)} knots {list(speeds)}"
                )
        else:
            values = (coerce_value(float, value, where),) * len(speeds)
        out[name] = values
    return schedule, out


def _max_iter(data: Mapping[str, Any]) -> int | None:
    value = coerce_value(int | None, data.get("max_iter"), "max_iter")
    if value is not None and value < 1:
        raise ConfigError(f"max_iter must be at least 1, got {value}")
    return value


def _dask(data: Mapping[str, Any]) -> str | None:
    value = coerce_value(str | None, data.get("dask"), "dask")
    return None if value is None else parse_dask(value, "dask").address


def config_from_dict(data: Mapping[str, Any]) -> TuningConfig:
    """Validate and build a config; unknown keys are refused so typos do not pass silently."""
    known = {
        "tuner", "backend", "held", "fixed", "max_iter", "dask", "planner", "weights", "tuners",
        "import", "component", "plant", "schedule", "cost", "params",
    }  # fmt: skip
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown config key(s): {', '.join(unknown)}")
    component = coerce_value(str, data.get("component", DEFAULT_COMPONENT), "component")
    spec = get_component(component)  # one clear message for a component that does not exist
    params = coerce_value(str | None, data.get("params"), "params")
    backend = data.get("backend", spec.default_backend)
    if component == DEFAULT_COMPONENT:
        if params is not None:
            raise ConfigError(
                'params is autoware_mpc\'s parameter file: set component = "autoware_mpc"'
            )
        planner = coerce(PlannerSettings, data.get("planner", {}), "planner")
        start, lower, upper, log = spec.p0, spec.p_min, spec.p_max, spec.weight_log
    else:
        if "planner" in data:
            raise ConfigError(
                f"[planner] is the paper planner's; {component} takes its settings from "
                "params = FILE.param.yaml"
            )
        planner, start = _component_settings(spec, params, backend)
        lower, upper, log = _bounds_around(spec, start)
    plant = _plant(data.get("plant", {}))
    schedule, schedule_start = _schedule(data.get("schedule", {}), spec)
    weights = data.get("weights", {})
    if not isinstance(weights, Mapping) or set(weights) - {"start", "lower", "upper"}:
        raise ConfigError("[weights] takes the tables start, lower and upper")
    bounds = WeightBounds(
        p0=_weights(weights.get("start", {}), start, "weights.start", spec),
        p_min=_weights(weights.get("lower", {}), lower, "weights.lower", spec),
        p_max=_weights(weights.get("upper", {}), upper, "weights.upper", spec),
        names=spec.weight_names,
        log=log,
    )
    tuners = data.get("tuners", {})
    if not isinstance(tuners, Mapping):
        raise ConfigError("[tuners] must be a table of tables, one per tuner")
    registry = available_tuners()
    for name, options in tuners.items():
        if name not in registry:
            raise ConfigError(
                f"[tuners.{name}]: no such tuner; known: {', '.join(sorted(registry))}"
            )
        make_options(name, options)
    tuner = data.get("tuner", "gd")
    if not isinstance(tuner, str) or tuner not in registry:
        raise ConfigError(f"unknown tuner {tuner!r}; choose from {', '.join(sorted(registry))}")
    if not isinstance(backend, str) or backend not in spec.backends:
        raise ConfigError(
            f"unknown backend {backend!r}; choose from {', '.join(sorted(spec.backends))}"
        )
    return TuningConfig(
        planner=planner,
        bounds=bounds,
        tuner=tuner,
        backend=backend,
        held=_held(data, spec),
        tuner_options={name: dict(options) for name, options in tuners.items()},
        max_iter=_max_iter(data),
        import_settings=coerce(ImportSettings, data.get("import", {}), "import"),
        dask=_dask(data),
        component=component,
        plant=plant,
        schedule=schedule,
        schedule_start=schedule_start,
        cost=coerce(CostScales, data.get("cost", {}), "cost"),
        params=params,
    )


def _bounds_around(
    spec: Component, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[bool, ...]]:
    """The component's bounds, widened by three decades past a start value (a parameter
    file's, perhaps tuned onto a bound) on or beyond them; a start of 0 searched linearly."""
    lower, upper, log = spec.p_min.copy(), spec.p_max.copy(), list(spec.weight_log)
    for i, value in enumerate(start):
        if value == 0.0:
            lower[i], log[i] = 0.0, False
        elif log[i] and value <= lower[i]:
            lower[i] = value * 1e-3
        if value >= upper[i]:
            upper[i] = value * 1e3
    return lower, upper, tuple(log)


def _component_settings(spec: Component, params: str | None, backend: Any) -> tuple[Any, Any]:
    """Another component's settings and start weights: its parameter file's, or its defaults.

    The file is read here, so a file of another node, a value of the wrong type or an
    osqp the reference backend cannot import is refused before any drive is loaded.
    """
    from .components.autoware_mpc import MpcSettings, _osqp, weight_vector, weights_from_params
    from .components.autoware_params import read_params

    if params is None:
        return spec.settings(), spec.p0
    file = read_params(params)
    settings = MpcSettings.from_params(file)
    if settings.qp_solver_type == "osqp" and backend == "reference":
        _osqp()  # one message, with the fix, when the osqp package is missing
    return settings, weight_vector(weights_from_params(file))


def load_config(path: str | os.PathLike[str]) -> TuningConfig:
    try:
        with open(path, "rb") as stream:
            data = tomllib.load(stream)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    try:
        return config_from_dict(data)
    except LattuneError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_config(
    path: str | os.PathLike[str], config: TuningConfig, *, overwrite: bool = True
) -> None:
    def write(stream: IO[bytes]) -> None:
        stream.write(tomli_w.dumps(config.to_dict()).encode())

    atomic_write(path, write, overwrite=overwrite)
