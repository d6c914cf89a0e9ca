"""The settings of a tuning run as one TOML file, shared by ``--batch --config`` and the app.

Every setting has its component's default, so an empty file is a valid config; a saved
config lists everything, so a result can be reproduced from it. Values are checked
against the dataclasses' type hints (:func:`lattune_core.options.coerce`).

    component = "NAME"             # what is tuned (lattune-tui --list-components)
    tuner = "gd"
    backend = "fast"               # one of the component's backends (absent: its default)
    held = ["w_u"]                 # parameters held at their start values (absent: its default)
    max_iter = 50                  # the run's iteration cap (absent: none; --max-iter overrides)
    dask = "local:2"               # on Dask: local:N, tcp://host:8786 or a scheduler file
    params = "FILE"                # the component's own parameter file: settings, start values
    params_sha256 = "…"            # written by a save: a changed file is refused on reload
    vehicle = "FILE"               # the car's own file, for a component that takes one
                                   # (Apollo's vehicle_param.pb.txt): its car replaces the
                                   # settings'; vehicle_sha256 pins it as params_sha256 does
    [SECTION]   the component's settings (its settings_section: [planner] for the paper's);
                not with params, whose file holds them
    [plant]     model = "ideal" | "delay_lag", delay_s, tau_s, rate_limit, tuned = ["delay_s"],
                steer_bias (rad: the steering report's offset, where the component reads one)
                (absent: the component's default plant; delay_lag without values: the
                car's actuator, from its settings' steering latency where the component
                knows it, else from its default plant)
    [schedule]  speeds = [5.0, 15.0, 27.0] (m/s; absent: constant weights)
    [schedule.start]   w_d = [5.0, 0.5, 0.02] (one value per knot, or one for all)
    [weights.start] / [weights.lower] / [weights.upper]   by the component's parameter names
    [tuners.gd] / [tuners.ukf] / ...   options of each tuner
    [import]    how a ROS 2 bag is imported: pose_topic, reference_topic, reference_csv,
                steering_topic, curvature, wheelbase, rate_hz, min_speed, max_distance, smoothing
    [cost]      scale = "given" | "noise", steering = "auto" | "on" | "off" (its optional
                channels), and each of the component's cost channels by name: its scale in J
    [limits]    lateral_jerk_max = 2.5, lateral_error_max = 0.3: upper limits on KPIs that
                every drive's tuned run must respect (docs/kpis.md; --limit NAME=VALUE)
    [objective] mode = "imitate" (J, the default) | "kpi" (--objective), and for kpi the
                weight of each KPI graded, e.g. lateral_error_rms = 3.0 (docs/kpis.md)
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import tomli_w

from .atomic import atomic_write
from .bounds import WeightBounds, weights_dict
from .components import DEFAULT_COMPONENT, Component, get_component, settings_to_dict
from .cost import CostScales
from .drive import DriveLog
from .errors import ConfigError, LattuneError
from .evaluate.compute import parse_dask
from .io.import_settings import ImportSettings
from .limits import Limit, limits_from
from .objective import ObjectiveSpec, objective_from
from .options import coerce, coerce_value
from .parameters import CONSTANT, Schedule
from .plants import Plant
from .problem import TuningProblem, expand_bounds
from .sim import Simulation
from .tuning import available_tuners, make_options


@dataclass(frozen=True)
class TuningConfig:
    """Everything a tuning run needs besides the drives."""

    planner: Any = None  # the component's settings (None: its defaults)
    bounds: WeightBounds | None = None  # None: the component's
    tuner: str = "gd"
    backend: str | None = None  # None: the component's default
    held: tuple[str, ...] | None = None  # None: the component's default
    tuner_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    max_iter: int | None = None
    import_settings: ImportSettings = field(default_factory=ImportSettings)
    dask: str | None = None  # where the closed loops run: a --dask value (None: this machine)
    cost: CostScales = field(default_factory=CostScales)
    component: str = DEFAULT_COMPONENT
    plant: Plant | None = None  # None: the component's default plant
    schedule: Schedule = CONSTANT
    # per-knot start values of scheduled weights ([schedule.start]); others start at bounds.p0
    schedule_start: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    params: str | None = None  # the component's parameter file its settings and start came from
    params_sha256: str | None = None  # that file's hash when it was read
    vehicle: str | None = None  # the component's vehicle file its settings' car came from
    vehicle_sha256: str | None = None  # that file's hash when it was read
    limits: tuple[Limit, ...] = ()  # upper limits on KPIs ([limits])
    objective: ObjectiveSpec = field(default_factory=ObjectiveSpec)  # [objective]

    def __post_init__(self) -> None:
        spec = get_component(self.component)
        if self.planner is None:
            object.__setattr__(self, "planner", spec.settings())
        if self.bounds is None:
            bounds = WeightBounds(
                spec.p0, spec.p_min, spec.p_max, spec.weight_names, spec.weight_log
            )
            object.__setattr__(self, "bounds", bounds)
        if self.backend is None:
            object.__setattr__(self, "backend", spec.default_backend)
        if self.held is None:
            object.__setattr__(self, "held", spec.held_default)
        if self.plant is None:
            object.__setattr__(self, "plant", spec.default_plant)

    @property
    def spec(self) -> Component:
        """The component's contract."""
        return get_component(self.component)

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
            limits=self.limits,
            objective=self.objective,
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

    def to_dict(self) -> dict[str, Any]:
        """Every setting, the tuners' defaults included, as plain TOML/JSON values."""
        spec = get_component(self.component)
        # a parameter file holds the settings (its hash pins it); else the settings section
        settings = {} if self.params is not None else settings_to_dict(self.planner)
        schedule: dict[str, Any] = {}
        if self.schedule.speeds:
            schedule = {"speeds": list(self.schedule.speeds)}
            if self.schedule_start:
                schedule["start"] = {k: list(v) for k, v in self.schedule_start.items()}
        return {
            "component": self.component,
            "tuner": self.tuner,
            "backend": self.backend,
            "held": list(self.held),
            **({} if self.max_iter is None else {"max_iter": self.max_iter}),
            **({} if self.dask is None else {"dask": self.dask}),
            **({} if self.params is None else {"params": self.params}),
            **({} if self.params_sha256 is None else {"params_sha256": self.params_sha256}),
            **({} if self.vehicle is None else {"vehicle": self.vehicle}),
            **({} if self.vehicle_sha256 is None else {"vehicle_sha256": self.vehicle_sha256}),
            **({spec.settings_section: settings} if settings else {}),
            "plant": plant_table(self.plant),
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
            "cost": self.cost.to_table(spec.channels),
            **({"limits": {x.name: x.value for x in self.limits}} if self.limits else {}),
            **(
                {"objective": self.objective.to_dict()} if self.objective != ObjectiveSpec() else {}
            ),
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


def plant_table(plant: Plant) -> dict[str, Any]:
    """``plant`` as its ``[plant]`` table: every value written, so reading it back never
    takes the component's actuator (:func:`_plant`); an unlimited rate has no line."""
    table = {k: v for k, v in dataclasses.asdict(plant).items() if k != "tuned"}
    table["tuned"] = list(plant.tuned)
    if not np.isfinite(table["rate_limit"]):
        del table["rate_limit"]  # TOML has inf, JSON has not
    if not table["steer_bias"]:
        del table["steer_bias"]  # a sensor without offset, as most plants have
    return table


_ACTUATOR = ("delay_s", "tau_s", "rate_limit")


def _plant(table: Any, component: Component, settings: Any) -> Plant:
    """``[plant]``: its model and, for delay_lag, the actuator and the steering report's
    offset ``steer_bias`` (see :mod:`.plants`).

    No table: the component's default plant. A ``delay_lag`` table that gives none of
    the actuator's values (the model and ``tuned`` alone) takes those of the component's
    actuator (:meth:`Component.plant_defaults`: the settings' car, or its default plant).
    """
    if not isinstance(table, Mapping):
        raise ConfigError("[plant] must be a table: model, delay_s, tau_s, rate_limit, tuned")
    default = component.default_plant
    if not table:
        return default
    values = dict(table)
    if "model" in values and not isinstance(values["model"], str):
        raise ConfigError('plant.model must be a string: "ideal" or "delay_lag"')
    model = values.get("model", default.model)
    if model == "delay_lag" and not set(_ACTUATOR) & set(values):
        values |= component.plant_defaults(settings)
    return coerce(Plant, {**values, "model": model}, "plant")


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
        "tuner", "backend", "held", "fixed", "max_iter", "dask", "weights", "tuners",
        "import", "component", "plant", "schedule", "cost", "params", "params_sha256",
        "limits", "objective", "vehicle", "vehicle_sha256",
    }  # fmt: skip
    component = coerce_value(str, data.get("component", DEFAULT_COMPONENT), "component")
    spec = get_component(component)  # one clear message for a component that does not exist
    unknown = sorted(set(data) - known - {spec.settings_section})
    if unknown:
        raise ConfigError(
            f"unknown config key(s): {', '.join(unknown)} "
            f"({component}'s settings go in [{spec.settings_section}])"
        )
    params = coerce_value(str | None, data.get("params"), "params")
    params_sha256 = coerce_value(str | None, data.get("params_sha256"), "params_sha256")
    backend = data.get("backend", spec.default_backend)
    if not isinstance(backend, str) or backend not in spec.backends:
        raise ConfigError(
            f"unknown backend {backend!r}; choose from {', '.join(sorted(spec.backends))}"
        )
    if params is None:
        if params_sha256 is not None:
            raise ConfigError("params_sha256 is the hash of a params file: give params too")
        section = spec.settings_section
        planner = spec.settings_from_dict(data.get(section, {}), section)
        start, lower, upper, log = spec.p0, spec.p_min, spec.p_max, spec.weight_log
    else:
        planner, start, params_sha256 = _from_parameter_file(spec, data, params, params_sha256)
        lower, upper, log = _bounds_around(spec, start)
    vehicle = coerce_value(str | None, data.get("vehicle"), "vehicle")
    vehicle_sha256 = coerce_value(str | None, data.get("vehicle_sha256"), "vehicle_sha256")
    if vehicle is not None:
        planner, vehicle_sha256 = _with_vehicle(spec, planner, vehicle, vehicle_sha256)
    elif vehicle_sha256 is not None:
        raise ConfigError("vehicle_sha256 is the hash of a vehicle file: give vehicle too")
    validate = spec.backend(backend).validate
    if validate is not None:  # a setting this backend cannot run, refused before any drive
        validate(planner, params or f"[{spec.settings_section}]")
    plant = _plant(data.get("plant", {}), spec, planner)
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
    cost = CostScales.from_table(data.get("cost", {}))
    cost.check(spec.channels, component)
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
        cost=cost,
        params=params,
        params_sha256=params_sha256,
        vehicle=vehicle,
        vehicle_sha256=vehicle_sha256,
        limits=limits_from(data.get("limits", {})),
        objective=objective_from(data.get("objective", {})),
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


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The hash a saved config pins its parameter file by."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _hashed(key: str, path: str, sha256: str | None) -> str:
    """The file's hash, refused where it differs from the one a saved config pinned."""
    try:
        digest = file_sha256(path)
    except OSError as exc:
        raise ConfigError(f"{key} = {path!r}: cannot read: {exc.strerror or exc}") from None
    if sha256 is not None and sha256 != digest:
        raise ConfigError(
            f"{key} = {path!r} changed since this config was saved (sha256 {sha256[:12]}… "
            f"then, {digest[:12]}… now): restore it, or remove {key}_sha256 to use it as it is"
        )
    return digest


def _with_vehicle(spec: Component, settings: Any, path: str, sha256: str | None) -> tuple[Any, str]:
    """``settings`` with the car of the component's vehicle file ``path``, and its hash."""
    fmt = spec.vehicle_format()
    if fmt is None:
        raise ConfigError(f"vehicle = {path!r}: {spec.name} takes no vehicle file")
    digest = _hashed("vehicle", path, sha256)
    return fmt.read(Path(path), settings), digest


def _from_parameter_file(
    spec: Component, data: Mapping[str, Any], params: str, sha256: str | None
) -> tuple[Any, np.ndarray, str]:
    """The settings and start values of the component's parameter file ``params``.

    The file is read here, so a file of another component or a value of the wrong type is
    refused before any drive is loaded; a saved config's hash refuses a file edited since.
    """
    fmt = spec.file_format()
    if fmt is None:
        raise ConfigError(f"params = {params!r}: {spec.name} has no parameter file")
    if spec.settings_section in data:
        raise ConfigError(
            f"params = {params!r} holds {spec.name}'s settings: give the file or "
            f"[{spec.settings_section}], not both"
        )
    digest = _hashed("params", params, sha256)
    settings, values = fmt.read(Path(params))
    unknown = sorted(set(values) - set(spec.weight_names))
    if unknown:
        raise ConfigError(f"{params}: sets {', '.join(unknown)}, not parameters of {spec.name}")
    pairs = zip(spec.weight_names, spec.p0, strict=True)
    start = np.array([float(values.get(name, p)) for name, p in pairs])
    return settings, start, digest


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
