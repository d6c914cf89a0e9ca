"""The component contract: what a component declares, and all the host reads from it.

A component is what lattune re-simulates in closed loop (a planner or a controller).
It is one :class:`Component` record, found by entry point (group ``lattune.components``,
see :mod:`.registry`); the engine and the app know no component by name and read
everything below from the record:

- its parameters p: names, start values, bounds, which are searched in log space and
  which are held by default (to fix the scale of a cost that is scale-invariant);
- its settings: a frozen dataclass, saved and loaded through :func:`settings_to_dict` /
  :meth:`Component.settings_from_dict` as the config's ``[SECTION]`` (``settings_section``);
- its cost channels (:class:`CostChannel`): column i of a trace's states against the
  recorded field of channel i, with the Q_J weight; the ``[cost]`` scales are keyed by
  these names;
- its named series (``series``): which trace column is the lateral offset d, the heading
  error θ, the curvature κ and, where it has one, the steering δ; plots, KPIs and
  deviations read them. The steering is in the component's own unit (``steer_unit``, as
  plots label it); ``steer_scale`` gives the road-wheel radians per unit, which the KPIs
  (in SI) convert it by, from the settings (the car's steer ratio);
- its backends (``module:NAME`` of a :class:`~lattune_core.backends.Backend`), whose
  functions give its capabilities (:class:`Capabilities`);
- its checks (``module:function``: a run's notes and where it diverged), its envelope
  (the drives it cannot follow, said before tuning), its parameter file
  (:class:`ParameterFile`, if it has one), its vehicle file (:class:`VehicleFile`: the car
  its settings describe, read from the car's own file), its actuator (the car's steering
  latency, the ``delay_lag`` plant's defaults), its gain schedules (``gain_schedules``:
  parameters that are one curve over speed, shown as a table of knots), its warm-up
  (``module:function``, compiling its kernels off the UI thread) and its step model (what
  the ukf filters);
- its match (``matches``, ``module:function(drives) -> reason or None``): whether recorded
  drives are its kind (an Apollo record, an Autoware bag with its steering report and
  control command), which the set-up proposes it for, saying the reason;
- its default plant (:class:`~lattune_core.plants.Plant`): the car a new set-up drives, and
  for a ``delay_lag`` one the actuator a ``[plant]`` naming ``delay_lag`` without values
  starts from (the vehicle the component ships its defaults for), unless its actuator hook
  reads the car's latency from its settings.

``docs/components.md`` walks through writing one.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError
from ..extras import install_hint
from ..plants import IDEAL, Plant

REQUIRED_SERIES = ("d", "theta", "kappa")
DEFAULT_SERIES: Mapping[str, int] = {"d": 0, "theta": 1, "kappa": 2}  # a trace's columns


def resolve(target: str, default: str) -> Any:
    """The object ``module:NAME`` names (``module`` alone: its ``default``)."""
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name or default)


@dataclass(frozen=True)
class CostChannel:
    """One term of the tuning cost J: a simulated state against its recorded counterpart.

    Channel i compares column i of a trace's states with the
    :class:`~lattune_core.drive.DriveLog` field ``recorded`` (None: with 0, an unmeasured
    state kept from drifting; a component's ``channel_weights`` may make it the settings'
    car's). ``optional``: a drive may lack that field, and the channel
    then weighs 0 (the ``[cost]`` switch ``optional = "auto" | "on" | "off"``). ``scale``
    is the default of its ``[cost]`` scale, in ``unit``.
    """

    name: str
    weight: float
    recorded: str | None
    label: str
    unit: str = ""
    scale: float = 1.0
    optional: bool = False


@dataclass(frozen=True)
class Capabilities:
    """What a component's backend can do, which decides the tuners that apply to it."""

    sensitivities: bool  # exact forward sensitivities dx/dθ (else finite differences)
    one_step: bool  # a one-step function, the UKF's process model
    threadsafe: bool  # runs may go on in several threads at once
    schedules: bool  # its parameters may be scheduled over speed


@runtime_checkable
class ParameterFile(Protocol):
    """A component's own parameter file (Autoware's ``.param.yaml``, Apollo's ``.pb.txt``).

    ``read`` gives the settings and the start values of the parameters it sets (by
    name), refusing a file it cannot use with a :class:`~lattune_core.errors.ConfigError`;
    ``render`` gives the text of ``template`` (the file tuning started from; None: the
    file the component ships, if any) with only ``values`` changed and the
    ``provenance`` lines in its comments. The host writes that text atomically.
    """

    suffixes: tuple[str, ...]
    description: str

    def read(self, path: Path) -> tuple[Any, dict[str, float]]: ...

    def render(
        self, template: Path | None, values: Mapping[str, float], provenance: Sequence[str]
    ) -> str: ...


@runtime_checkable
class VehicleFile(Protocol):
    """The car a component runs on, from the car's own file (Apollo's ``vehicle_param.pb.txt``).

    ``read`` gives ``settings`` with the file's car in them (wheel base, steer ratio,
    steering limits and latency), refusing a file it cannot use with a
    :class:`~lattune_core.errors.ConfigError` that names it.
    """

    suffixes: tuple[str, ...]
    description: str

    def read(self, path: Path, settings: Any) -> Any: ...


@dataclass(frozen=True)
class GainSchedule:
    """One curve over speed among a component's parameters (Apollo's gain schedulers): the
    knots' speeds (m/s, from the settings) and the parameter each knot's value is."""

    label: str
    speeds: tuple[float, ...]
    parameters: tuple[str, ...]


def settings_to_dict(settings: Any) -> dict[str, Any]:
    """A settings dataclass as plain TOML/JSON values (tuples as lists, nested too)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        if isinstance(value, np.ndarray):
            return value.tolist()
        return value

    return plain(settings)


@dataclass(frozen=True, eq=False)
class Component:
    """One tunable component (see the module docstring for what each field is for).

    ``settings`` makes the default settings, whose type a simulation's settings must have;
    ``log`` says per parameter whether it is searched in log space (empty: all).
    """

    name: str
    summary: str
    weight_names: tuple[str, ...]
    p0: np.ndarray
    p_min: np.ndarray
    p_max: np.ndarray
    held_default: tuple[str, ...]
    channels: tuple[CostChannel, ...]
    backends: Mapping[str, str]
    default_backend: str
    settings: Callable[[], Any]
    checks: str
    series: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_SERIES))
    default_plant: Plant = IDEAL
    log: tuple[bool, ...] = ()
    schedules: bool = True
    settings_section: str = "component"
    parameter_file: str | None = None  # module:NAME of a ParameterFile
    warmup: str | None = None  # module:function compiling the kernels
    step_model: str | None = None  # module:NAME of what the ukf filters (with a one-step backend)
    envelope: str | None = None  # module:function(drives, settings) -> warnings, before a run
    backend_help: Mapping[str, str] = field(default_factory=dict)
    units: Mapping[str, str] = field(default_factory=dict)  # per parameter, for forms
    setting_labels: Mapping[str, str] = field(default_factory=dict)  # per setting, for forms
    vehicle_file: str | None = None  # module:NAME of a VehicleFile
    actuator: str | None = None  # module:function(settings) -> {"delay_s": …, "tau_s": …}
    steer_unit: str = "rad"  # the unit of its steer series (road-wheel rad unless said)
    steer_scale: str | None = None  # module:function(settings) -> road-wheel rad per unit
    gain_schedules: str | None = None  # module:function(settings) -> [GainSchedule]
    channel_weights: str | None = None  # module:function(settings) -> {channel: Q_J weight}
    matches: str | None = None  # module:function(drives) -> why they are its kind, or None
    # module:function(settings) -> steering rad/s per 1/(m·s) of the plant's κ̇ rate limit,
    # for a component that steers by angle (its forms say the limit in rad/s); None: as κ̇
    steer_rate: str | None = None
    rate_limited: bool = True  # its delay_lag plant may take a rate limit (forms show the field)

    def __post_init__(self) -> None:
        n = len(self.weight_names)
        where = f"component {self.name!r}"
        if not n or len(set(self.weight_names)) != n:
            raise ConfigError(f"{where}: its parameter names must be given, each once")
        arrays = {"p0": self.p0, "p_min": self.p_min, "p_max": self.p_max}
        for key, value in arrays.items():
            value = np.asarray(value, dtype=float)
            if value.shape != (n,):
                raise ConfigError(
                    f"{where}: {key} has {value.size} values for {n} parameters "
                    f"({', '.join(self.weight_names)})"
                )
            object.__setattr__(self, key, value)
        if self.log and len(self.log) != n:
            raise ConfigError(f"{where}: log has {len(self.log)} flags for {n} parameters")
        bad = [
            f"{name} = {p:g} outside [{lo:g}, {hi:g}]"
            for name, p, lo, hi in zip(
                self.weight_names, self.p0, self.p_min, self.p_max, strict=True
            )
            if not (lo <= p <= hi) or not np.isfinite(p)
        ]
        if bad:
            raise ConfigError(
                f"{where}: its start values disagree with its bounds: {'; '.join(bad)}"
            )
        unknown = [h for h in self.held_default if h not in self.weight_names]
        if unknown:
            raise ConfigError(f"{where}: held parameter(s) {', '.join(unknown)} are not its own")
        if self.default_backend not in self.backends:
            raise ConfigError(
                f"{where}: default backend {self.default_backend!r} is not one of "
                f"{', '.join(sorted(self.backends))}"
            )
        missing = [s for s in REQUIRED_SERIES if s not in self.series]
        if missing:
            raise ConfigError(f"{where}: its series must name {', '.join(missing)}")
        if not self.channels:
            raise ConfigError(f"{where}: it declares no cost channel")

    @property
    def weight_log(self) -> tuple[bool, ...]:
        return self.log or (True,) * len(self.weight_names)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)

    def backend(self, name: str | None = None) -> Any:
        """The :class:`~lattune_core.backends.Backend` ``name`` (its default: None)."""
        name = name or self.default_backend
        try:
            target = self.backends[name]
        except KeyError:
            raise ConfigError(
                f"unknown backend {name!r} for {self.name}; choose from "
                f"{', '.join(sorted(self.backends))}"
            ) from None
        return resolve(target, "BACKEND")

    def capabilities(self, backend: str | None = None) -> Capabilities:
        impl = self.backend(backend)
        return Capabilities(
            sensitivities=impl.sensitivities is not None,
            one_step=impl.step is not None,
            threadsafe=bool(impl.threadsafe),
            schedules=self.schedules,
        )

    def stepper(self) -> Any:
        """Its step model for the ukf (size, measured, process_noise, initial, commands,
        step; see the paper planner's), or None."""
        return None if self.step_model is None else resolve(self.step_model, "MODEL")

    def file_format(self) -> ParameterFile | None:
        """Its parameter file's format, or None; ConfigError when the module that reads it
        needs a package not installed (Apollo's protobuf, an optional extra)."""
        return self._file_reader(self.parameter_file, "parameter file")

    def channels_for(self, settings: Any = None) -> tuple[CostChannel, ...]:
        """Its cost channels with the weights ``settings`` give them (its ``channel_weights``:
        a steering channel in a unit of the car's own weighed as the angle it stands for on
        that car); the declared ones where it has none."""
        if self.channel_weights is None:
            return self.channels
        weigh = resolve(self.channel_weights, "channel_weights")
        weights = weigh(self.settings() if settings is None else settings)
        return tuple(
            dataclasses.replace(c, weight=float(weights.get(c.name, c.weight)))
            for c in self.channels
        )

    def vehicle_format(self) -> VehicleFile | None:
        """Its vehicle file's format, or None (it takes none); ConfigError as
        :meth:`file_format`'s when the module that reads it cannot load here."""
        return self._file_reader(self.vehicle_file, "vehicle file")

    def _file_reader(self, target: str | None, what: str) -> Any:
        """The FORMAT that ``target`` names, or None; a ConfigError naming the package that
        its module needs where that is not installed."""
        if target is None:
            return None
        try:
            return resolve(target, "FORMAT")
        except ImportError as exc:
            missing = exc.name or str(exc)
            hint = install_hint(target, missing)
            raise ConfigError(
                f"{self.name}'s {what} cannot be read here: it needs the module {missing}, "
                "which is not installed"
                + (f": {hint}" if hint else f" (an optional package of {self.name}'s)")
            ) from None

    def plant_defaults(self, settings: Any = None) -> dict[str, float]:
        """The ``delay_lag`` plant's actuator for this car: the dead time and lag where the
        settings' car says them (its steering latency), else the default plant's dead time,
        lag and rate limit when that is a ``delay_lag``; empty: the plant's own defaults."""
        if self.actuator is None:
            plant = self.default_plant
            if plant.model != "delay_lag":
                return {}
            return {"delay_s": plant.delay_s, "tau_s": plant.tau_s, "rate_limit": plant.rate_limit}
        latency = resolve(self.actuator, "plant_defaults")
        return dict(latency(self.settings() if settings is None else settings))

    def steer_rad(self, settings: Any = None) -> float:
        """Road-wheel radians per unit of its steer series (1: it is in rad)."""
        if self.steer_scale is None:
            return 1.0
        scale = resolve(self.steer_scale, "steer_scale")
        return float(scale(self.settings() if settings is None else settings))

    def schedules_of(self, settings: Any = None) -> list[GainSchedule]:
        """Its gain schedules in ``settings`` (none: it has none)."""
        if self.gain_schedules is None:
            return []
        schedules = resolve(self.gain_schedules, "gain_schedules")
        return list(schedules(self.settings() if settings is None else settings))

    def takes_file(self, path: str | Path) -> bool:
        """Whether ``path`` is named like its parameter file (never, when its format's
        module cannot load here: asking for every component, as ``--params`` does, must not
        fail on one whose optional packages are not installed)."""
        try:
            fmt = self.file_format()
        except ConfigError:
            return False
        return fmt is not None and str(path).endswith(tuple(fmt.suffixes))

    def settings_from_dict(self, values: Mapping[str, Any], where: str) -> Any:
        """Settings from plain values (a config's section, a saved provenance); a value not
        given keeps the component's default."""
        from ..options import coerce

        if not isinstance(values, Mapping):
            raise ConfigError(f"[{where}] must be a table of {self.name}'s settings")
        default = self.settings()
        given = {f.name: getattr(default, f.name) for f in dataclasses.fields(default)}
        unknown = sorted(set(values) - set(given))
        if unknown:
            raise ConfigError(
                f"{where}: unknown setting(s) {', '.join(map(str, unknown))} of {self.name}; "
                f"known: {', '.join(given)}"
            )
        return coerce(type(default), {**given, **values}, where)

    def envelope_warnings(self, drives: Sequence[Any], settings: Any = None) -> list[str]:
        """Where recorded drives ask for more than the settings' bounds allow (said before
        any tuning; a drive beyond them cannot be followed)."""
        if self.envelope is None:
            return []
        check = resolve(self.envelope, "envelope_warnings")
        return list(check(drives, self.settings() if settings is None else settings))

    def steer_rate_scale(self, settings: Any = None) -> float | None:
        """Steering rad/s per 1/(m·s) of κ̇, where it steers by angle; None: it plans κ."""
        if self.steer_rate is None:
            return None
        scale = resolve(self.steer_rate, "steer_rate")
        return float(scale(self.settings() if settings is None else settings))

    def match(self, drives: Sequence[Any]) -> str | None:
        """Why recorded ``drives`` are this component's kind (what the recording holds that
        it reads), or None: it has no match, or they are not."""
        if self.matches is None or not drives:
            return None
        return resolve(self.matches, "matches")(drives)

    def warm(self) -> None:
        """Compile its kernels now (the app does it off the UI thread)."""
        if self.warmup is not None:
            resolve(self.warmup, "warmup")()
