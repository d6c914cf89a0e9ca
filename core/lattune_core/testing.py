"""The conformance kit: does a component keep what its contract promises?

A plugin author runs :func:`check_component` in their own suite, on a drive of their
choice, and lattune runs it on its built-in components. Each check is one promise of
the contract (:mod:`lattune_core.components.api`, :mod:`lattune_core.backends`); the
first one broken raises :class:`BrokenPromise`, an ``AssertionError`` naming it:

- ``found by name``: the registry gives this very record for its name (a Dask worker and
  a saved config find it by name only);
- ``declared hooks``: its steering scale (and steering-rate scale) is a positive number,
  its actuator's defaults make a ``delay_lag`` plant, its match says of the drive a reason
  in words or None, and each gain schedule's knots are increasing speeds, each one of its
  parameters;
- ``warm-up``: its warm-up (if it has one) runs;
- ``determinism``: two runs of the same θ give bit-identical traces (``run_many`` too);
- ``stoppable``: ``run`` (``run_many``, ``sensitivities``) raises ``Stopped`` when
  ``should_stop`` says so;
- ``trace shapes``: states n × channels, inputs n − 1, softened a list of samples;
- ``checks``: its checks give (notes, failure), its envelope strings, and the run at the
  start values does not fail on the drive (choose a drive it can follow);
- ``named series``: every series a column of the trace, and a channel that compares a
  recorded field in the column its series of that name says;
- ``config round trip``: ``TuningConfig(component=NAME)`` through TOML and
  :func:`~lattune_core.config.config_from_dict` gives the same settings, bounds and held
  set, and the same cost to the bit;
- ``sensitivities``: dx/dθ (n × channels × P) against central differences of the run;
- ``one-step function``: ``step`` from the run's state at k gives its state at k + 1;
- ``pickling``: the simulation, a trace and the settings survive pickle (what Dask ships);
- ``parameter file round trip``: read → render → read gives the same settings and values,
  rendered with other values it reads back those, and a config with ``params = FILE``
  has the file's settings and start values, saved and reloaded too;
- ``vehicle file``: the file given reads into settings of its type, and a config with
  ``vehicle = FILE`` has them, saved and reloaded too.

A check the component has nothing for (no sensitivities, no parameter file given) is
skipped, with the reason, in the returned :class:`Conformance`.
"""

from __future__ import annotations

import dataclasses
import pickle
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .backends import Backend
from .components import Component, get_component, installed, resolve, settings_to_dict
from .config import TuningConfig, config_from_dict
from .drive import DriveLog
from .plants import Plant
from .sim import Simulation, Stopped, Trace, run_from_trace

# dx/dθ against central differences: each parameter stepped by this fraction of its value
# (of its range where it is 0; the compiled QPs' rounding swamps steps much smaller), a
# column's error allowed as this fraction of its size, plus this fraction of the largest
# column (a column that small is rounding in the runs' difference)
FD_STEP = 1e-3
FD_TOLERANCE = 1e-3
FD_FLOOR = 1e-6
STEP_TOLERANCE = 1e-9  # |one step − the run's next state|, relative to the state's size
STEP_SAMPLES = 20  # the samples k the one-step function is checked at, spread over the drive


class BrokenPromise(AssertionError):
    """A component breaks a promise of its contract; ``promise`` names which."""

    def __init__(self, component: str, promise: str, detail: str) -> None:
        super().__init__(f"{component} breaks its promise '{promise}': {detail}")
        self.component = component
        self.promise = promise


@dataclass
class Conformance:
    """What :func:`check_component` checked, and what it skipped with the reason."""

    component: str
    backend: str
    checked: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def check_component(
    component: Component | str,
    drive: DriveLog,
    *,
    backend: str | None = None,
    params: str | Path | None = None,
    theta: np.ndarray | None = None,
    settings: Any = None,
    vehicle: str | Path | None = None,
) -> Conformance:
    """Check every promise of ``component`` (its ``backend``, None: its default) on
    ``drive`` at the parameters ``theta`` (None: its start values p₀); ``params``: one of
    its parameter files that the backend can run, for the file's round trip (None: the
    file it ships, if its format renders one without a template); ``settings``: the
    component's settings to run with (None: its defaults), e.g. ones whose run is smooth
    enough in θ for central differences; ``vehicle``: one of its vehicle files, for that
    file's round trip."""
    spec = get_component(component) if isinstance(component, str) else component
    impl = spec.backend(backend)
    report = Conformance(spec.name, backend or spec.default_backend)
    at = None if theta is None else np.asarray(theta, float)
    kit = _Kit(spec, impl, drive, report, at, settings)
    kit.found_by_name()
    kit.declared_hooks()
    kit.warm_up()
    trace = kit.determinism()
    kit.stoppable()
    kit.trace_shapes(trace)
    kit.checks(trace)
    kit.named_series(trace)
    kit.config_round_trip()
    kit.sensitivities(trace)
    kit.one_step(trace)
    kit.pickling(trace)
    kit.parameter_file(None if params is None else Path(params))
    kit.vehicle_file(None if vehicle is None else Path(vehicle))
    return report


@dataclass
class _Kit:
    spec: Component
    impl: Backend
    drive: DriveLog
    report: Conformance
    at: np.ndarray | None = None  # the parameters checked at (None: p₀)
    settings: Any = None  # the settings run with (None: the component's defaults)

    @cached_property
    def sim(self) -> Simulation:
        """Its simulation (ideal plant, constant parameters), once found by name."""
        return Simulation(self.settings, component=self.spec.name)

    @property
    def theta(self) -> np.ndarray:
        return np.asarray(self.spec.p0 if self.at is None else self.at, dtype=float)

    def fail(self, promise: str, detail: str) -> BrokenPromise:
        return BrokenPromise(self.spec.name, promise, detail)

    def done(self, promise: str) -> None:
        self.report.checked.append(promise)

    def run(self, theta: np.ndarray | None = None, sim: Simulation | None = None) -> Trace:
        theta = self.theta if theta is None else theta
        return self.impl.run(self.drive, sim or self.sim, theta, None)

    def found_by_name(self) -> None:
        promise = "found by name"
        try:
            found = get_component(self.spec.name)
        except Exception as exc:
            raise self.fail(promise, f"the registry does not know it: {exc}") from None
        if found is not self.spec:
            raise self.fail(promise, f"the registry's {self.spec.name!r} is another record")
        if not installed(self.spec.name):
            self.report.notes.append(
                "registered at run time, not as an entry point: Dask workers will not find it"
            )
        self.done(promise)

    def config_round_trip(self) -> None:
        promise = "config round trip"
        config = TuningConfig(self.sim.planner, component=self.spec.name)
        data = config.to_dict()
        try:
            back = config_from_dict(tomllib.loads(tomli_w.dumps(data)))
        except Exception as exc:
            raise self.fail(promise, f"its saved config does not load: {exc}") from None
        if back.planner != config.planner:
            raise self.fail(promise, f"settings {config.planner!r} came back as {back.planner!r}")
        if settings_to_dict(back.planner) != settings_to_dict(config.planner):
            raise self.fail(promise, "its settings save to other values once reloaded")
        for name in ("p0", "p_min", "p_max"):
            if not np.array_equal(getattr(back.bounds, name), getattr(config.bounds, name)):
                raise self.fail(promise, f"its parameters' {name} changed on the way")
        if tuple(back.held) != tuple(config.held):
            raise self.fail(promise, f"held {list(config.held)} came back as {list(back.held)}")
        before = run_from_trace(self.drive, config.simulation(), self.run(config.bounds.p0))
        after = run_from_trace(
            self.drive, back.simulation(), self.run(back.bounds.p0, back.simulation())
        )
        if not _same(before.cost, after.cost):
            raise self.fail(
                promise, f"J = {before.cost!r} before the round trip, {after.cost!r} after"
            )
        self.done(promise)

    def warm_up(self) -> None:
        promise = "warm-up"
        try:
            self.spec.warm()
        except Exception as exc:
            raise self.fail(promise, f"{type(exc).__name__}: {exc}") from None
        self.done(promise)

    def stoppable(self) -> None:
        """Each way to run stops when asked (raises Stopped): the app's stop, a tuner's
        budget and a lost Dask cluster all rely on it."""
        promise = "stoppable"
        thetas = self.theta[None, :]
        calls = {"run": (self.impl.run, self.theta)}
        for name in ("run_many", "sensitivities"):
            if getattr(self.impl, name) is not None:
                calls[name] = (getattr(self.impl, name), thetas)
        for name, (call, theta) in calls.items():
            try:
                call(self.drive, self.sim, theta, lambda: True)
            except Stopped:
                continue
            raise self.fail(promise, f"{name} ran to its end although should_stop said stop")
        self.done(promise)

    def determinism(self) -> Trace:
        promise = "determinism"
        first, second = self.run(), self.run()
        for name in ("states", "inputs", "softened"):
            if not _identical(getattr(first, name), getattr(second, name)):
                raise self.fail(promise, f"two runs of the same θ gave different {name}")
        if first.failure != second.failure:
            raise self.fail(promise, f"two runs failed differently: {first.failure!r}")
        if self.impl.run_many is not None:
            many = self.impl.run_many(self.drive, self.sim, np.stack([self.theta] * 2), None)
            if len(many) != 2 or not all(_identical(t.states, first.states) for t in many):
                raise self.fail(promise, "run_many's traces differ from run's")
        self.done(promise)
        return first

    def trace_shapes(self, trace: Trace) -> None:
        promise = "trace shapes"
        n, channels = self.drive.n_samples, len(self.spec.channels)
        states = np.asarray(trace.states)
        if states.shape != (n, channels):
            raise self.fail(
                promise,
                f"states are {states.shape}, the drive's {n} samples × its {channels} cost "
                f"channels ({', '.join(self.spec.channel_names)}) expected",
            )
        if np.asarray(trace.inputs).shape[:1] != (n - 1,):
            raise self.fail(promise, f"inputs are {np.shape(trace.inputs)}, {n - 1} rows expected")
        if np.asarray(trace.softened).ndim != 1:
            raise self.fail(promise, "softened must list sample indices (one dimension)")
        self.done(promise)

    def checks(self, trace: Trace) -> None:
        promise = "checks"
        out = resolve(self.spec.checks, "")(self.drive, self.sim, trace)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise self.fail(promise, f"{self.spec.checks} gave {out!r}, not (notes, failure)")
        notes, failure = out
        if not (isinstance(notes, tuple) and all(isinstance(n, str) for n in notes)):
            raise self.fail(promise, f"its notes must be a tuple of strings, not {notes!r}")
        if failure is not None and not isinstance(failure, str):
            raise self.fail(promise, f"its failure must be None or a string, not {failure!r}")
        warnings = self.spec.envelope_warnings([self.drive])
        if not all(isinstance(w, str) for w in warnings):
            raise self.fail(promise, f"its envelope's warnings must be strings: {warnings!r}")
        run = run_from_trace(self.drive, self.sim, trace)
        if not run.ok or not np.isfinite(run.cost):
            raise self.fail(promise, f"at its start values the run fails here: {run.failure}")
        self.done(promise)

    def named_series(self, trace: Trace) -> None:
        promise = "named series"
        columns = trace.states.shape[1]
        for name, column in self.spec.series.items():
            if not (isinstance(column, int) and 0 <= column < columns):
                raise self.fail(
                    promise, f"series {name!r} is column {column!r} of a trace of {columns}"
                )
        for i, channel in enumerate(self.spec.channels):
            named = self.spec.series.get(channel.recorded) if channel.recorded else None
            if named is not None and named != i:
                raise self.fail(
                    promise,
                    f"cost channel {channel.name!r} compares column {i} with the recorded "
                    f"{channel.recorded}, but series {channel.recorded!r} is column {named}",
                )
        self.done(promise)

    def _difference(self, j: int, h: float, lo: float, hi: float, trace: Trace) -> np.ndarray:
        """∂x/∂θ_j by differences of second order: central inside the bounds, one-sided
        (−3x₀ + 4x₁ − x₂)/2h on a bound, so that no run leaves them."""

        def at(offset: float) -> np.ndarray:
            theta = self.theta.copy()
            theta[j] += offset
            return self.run(theta).states

        value = self.theta[j]
        if value - h >= lo and value + h <= hi:
            return (at(h) - at(-h)) / (2 * h)
        sign = 1.0 if value + 2 * h <= hi else -1.0
        return sign * (-3 * trace.states + 4 * at(sign * h) - at(2 * sign * h)) / (2 * h)

    def sensitivities(self, trace: Trace) -> None:
        promise = "sensitivities"
        if self.impl.sensitivities is None:
            self.report.skipped[promise] = f"the {self.impl.name} backend computes none"
            return
        pairs = self.impl.sensitivities(self.drive, self.sim, self.theta[None, :], None)
        if len(pairs) != 1:
            raise self.fail(promise, f"one θ gave {len(pairs)} runs")
        with_sens, sens = pairs[0]
        n, channels = trace.states.shape
        expected = (n, channels, len(self.theta))
        if np.shape(sens) != expected:
            raise self.fail(promise, f"dx/dθ is {np.shape(sens)}, {expected} expected")
        scale = np.abs(trace.states).max()
        if np.abs(with_sens.states - trace.states).max() > STEP_TOLERANCE * max(scale, 1.0):
            raise self.fail(promise, "the run with sensitivities has other states than run")
        lo, hi = self.spec.p_min, self.spec.p_max
        # each column as the effect of a relative change, |θ_j| ∂x/∂θ_j, so that columns of
        # parameters decades apart compare; a column far below the largest is rounding there
        exact, central = [], []
        for j in range(len(self.theta)):
            scale = abs(self.theta[j]) or hi[j] - lo[j]
            h = FD_STEP * scale
            central.append(self._difference(j, h, lo[j], hi[j], trace) * scale)
            exact.append(sens[:, :, j] * scale)
        floor = FD_FLOOR * max(max(np.linalg.norm(c) for c in central), 1e-300)
        for name, e, c in zip(self.spec.weight_names, exact, central, strict=True):
            size = max(np.linalg.norm(e), np.linalg.norm(c))
            error = np.linalg.norm(e - c)
            if error > FD_TOLERANCE * size + floor:
                ratio = np.linalg.norm(e) / max(np.linalg.norm(c), 1e-300)
                raise self.fail(
                    promise,
                    f"dx/d{name} is off central differences by {error / max(size, 1e-300):.2g} "
                    f"of its size (its norm {ratio:.3g} times theirs)",
                )
        self.done(promise)

    def one_step(self, trace: Trace) -> None:
        promise = "one-step function"
        if self.impl.step is None:
            self.report.skipped[promise] = f"the {self.impl.name} backend has none"
            return
        n = self.drive.n_samples
        ks = np.unique(np.linspace(0, n - 2, min(STEP_SAMPLES, n - 1)).astype(int))
        for k in ks:
            k = int(k)
            states, failed = self.impl.step(
                self.drive, self.sim, k, trace.states[k][None, :], self.theta[None, :]
            )
            if np.any(failed):
                raise self.fail(promise, f"the step from sample {k} failed where the run did not")
            want = trace.states[k + 1]
            error = np.abs(np.asarray(states)[0] - want).max()
            if not error <= STEP_TOLERANCE * max(np.abs(want).max(), 1.0):
                raise self.fail(
                    promise,
                    f"the step from sample {k} is {error:.3g} off the run's state at {k + 1}",
                )
        self.done(promise)

    def pickling(self, trace: Trace) -> None:
        promise = "pickling"
        try:
            sim = pickle.loads(pickle.dumps(self.sim))
            back = pickle.loads(pickle.dumps(trace))
            settings = pickle.loads(pickle.dumps(self.sim.planner))
        except Exception as exc:
            raise self.fail(promise, f"{type(exc).__name__}: {exc}") from None
        if sim != self.sim or settings != self.sim.planner:
            raise self.fail(promise, "its simulation or settings change in a pickle round trip")
        if sim.spec is not self.spec:
            raise self.fail(promise, "an unpickled simulation finds another component by name")
        if not all(_identical(getattr(back, f.name), getattr(trace, f.name))
                   for f in dataclasses.fields(trace)):  # fmt: skip
            raise self.fail(promise, "a trace changes in a pickle round trip")
        self.done(promise)

    def parameter_file(self, path: Path | None) -> None:
        promise = "parameter file round trip"
        fmt = self.spec.file_format()
        if fmt is None:
            self.report.skipped[promise] = "it has no parameter file"
            return
        with tempfile.TemporaryDirectory() as folder:
            if path is None:
                try:
                    text = fmt.render(None, {}, ())
                except Exception as exc:
                    self.report.skipped[promise] = f"no file given, and none shipped: {exc}"
                    return
                path = Path(folder) / f"shipped{fmt.suffixes[0]}"
                path.write_text(text, encoding="utf-8")
            settings, values = fmt.read(path)
            again = Path(folder) / f"again{fmt.suffixes[0]}"
            again.write_text(fmt.render(path, values, ("checked by lattune",)), encoding="utf-8")
            if fmt.read(again) != (settings, values):
                raise self.fail(promise, "read → render → read gave other settings or values")
            changed = {name: _other(value) for name, value in values.items()}
            tuned = Path(folder) / f"tuned{fmt.suffixes[0]}"
            tuned.write_text(fmt.render(path, changed, ("checked by lattune",)), encoding="utf-8")
            settings_back, values_back = fmt.read(tuned)
            if values_back != changed:
                raise self.fail(promise, f"rendered with {changed}, it reads {values_back}")
            if settings_back != settings:
                raise self.fail(promise, "rendering other values changed its settings")
            self.config_with(promise, path, settings, values)
        self.done(promise)

    def config_with(
        self, promise: str, path: Path, settings: Any, values: Mapping[str, float]
    ) -> None:
        """A config with ``params = FILE`` has the file's settings and start values, and
        saved (with the file's hash) and reloaded, the same again."""
        data = {"component": self.spec.name, "backend": self.report.backend, "params": str(path)}
        try:
            config = config_from_dict(data)
            back = config_from_dict(tomllib.loads(tomli_w.dumps(config.to_dict())))
        except Exception as exc:
            raise self.fail(promise, f"a config with params = FILE does not load: {exc}") from None
        if config.planner != settings:
            raise self.fail(promise, "a config with params = FILE has other settings than FILE")
        start = dict(zip(self.spec.weight_names, config.bounds.p0.tolist(), strict=True))
        moved = sorted(name for name, value in values.items() if start[name] != value)
        if moved:
            raise self.fail(promise, f"a config with params = FILE starts {', '.join(moved)} "
                            "elsewhere than FILE says")  # fmt: skip
        if back.planner != config.planner or not np.array_equal(back.bounds.p0, config.bounds.p0):
            raise self.fail(promise, "a saved config with params = FILE reloads otherwise")

    def declared_hooks(self) -> None:
        promise = "declared hooks"
        settings = self.sim.planner
        scale = self.spec.steer_rad(settings)
        if not (np.isfinite(scale) and scale > 0):
            raise self.fail(promise, f"its steering scale is {scale!r} rad per unit")
        defaults = self.spec.plant_defaults(settings)
        try:
            Plant("delay_lag", **defaults)
        except Exception as exc:
            raise self.fail(promise, f"its actuator {defaults} makes no plant: {exc}") from None
        rate = self.spec.steer_rate_scale(settings)
        if rate is not None and not (np.isfinite(rate) and rate > 0):
            raise self.fail(promise, f"its steering rate is {rate!r} rad/s per 1/(m·s) of κ̇")
        said = self.spec.match([self.drive])
        if said is not None and (not isinstance(said, str) or not said.strip()):
            raise self.fail(promise, f"its match says {said!r}: a reason in words, or None")
        for schedule in self.spec.schedules_of(settings):
            speeds = np.asarray(schedule.speeds, float)
            unknown = [p for p in schedule.parameters if p not in self.spec.weight_names]
            if unknown or speeds.size != len(schedule.parameters) or np.any(np.diff(speeds) <= 0):
                raise self.fail(
                    promise,
                    f"gain schedule {schedule.label!r}: speeds {schedule.speeds} for "
                    f"{schedule.parameters} (increasing speeds, one of its parameters each)",
                )
        self.done(promise)

    def vehicle_file(self, path: Path | None) -> None:
        promise = "vehicle file"
        fmt = self.spec.vehicle_format()
        if fmt is None:
            return  # it promises none
        if path is None:
            self.report.skipped[promise] = "no vehicle file given"
            return
        read = fmt.read(path, self.sim.planner)
        if type(read) is not type(self.sim.planner):
            raise self.fail(promise, f"it reads into a {type(read).__name__}")
        data = {"component": self.spec.name, "backend": self.report.backend, "vehicle": str(path)}
        try:
            config = config_from_dict(data)
            back = config_from_dict(tomllib.loads(tomli_w.dumps(config.to_dict())))
        except Exception as exc:
            raise self.fail(promise, f"a config with vehicle = FILE does not load: {exc}") from None
        if config.planner != fmt.read(path, self.spec.settings()):
            raise self.fail(promise, "a config with vehicle = FILE has other settings than FILE")
        if back.planner != config.planner:
            raise self.fail(promise, "a saved config with vehicle = FILE reloads otherwise")
        self.done(promise)


def _other(value: float) -> float:
    """A value other than ``value``, as tuning would write (0 stays a number)."""
    return 1.25 * value if value else 0.5


def _same(a: float, b: float) -> bool:
    return a == b or (np.isnan(a) and np.isnan(b))


def _identical(a: Any, b: Any) -> bool:
    """Bit for bit: same shape and dtype, same numbers (NaN where NaN)."""
    if isinstance(a, Mapping) or not isinstance(a, np.ndarray | list | tuple):
        return a == b
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
