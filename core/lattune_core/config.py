"""The settings of a tuning run as one TOML file, shared by ``--batch --config`` and the app.

Every setting has the paper's default, so an empty file is a valid config; a
saved config lists everything, so a result can be reproduced from it.

    tuner = "gd"
    backend = "fast"               # or "casadi", the reference planner
    fixed = ["w_u"]                # weights held at their start values ([] = all five free)
    dask = "local:2"               # on Dask: local:N, tcp://host:8786 or a scheduler file
    [planner]   horizon, ts, x_min, x_max, u_min, u_max, soft_penalty
    [weights.start] / [weights.lower] / [weights.upper]   w_d, w_theta, w_kappa, w_kappa_dot, w_u
    [tuners.gd] / [tuners.ukf] / ...   options of each tuner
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
from .backends import BACKENDS, DEFAULT_BACKEND
from .compute import parse_dask
from .errors import ConfigError, LattuneError
from .settings import HELD_DEFAULT, WEIGHT_NAMES, PlannerSettings, WeightBounds, weights_dict
from .tuning import available_tuners, make_options


@dataclass(frozen=True)
class TuningConfig:
    """Everything a tuning run needs besides the drives."""

    planner: PlannerSettings = field(default_factory=PlannerSettings)
    bounds: WeightBounds = field(default_factory=WeightBounds)
    tuner: str = "gd"
    backend: str = DEFAULT_BACKEND
    fixed: tuple[str, ...] = HELD_DEFAULT
    tuner_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    dask: str | None = None

    def options_for(self, method: str) -> Any:
        """The options dataclass of ``method``: defaults overridden by this config."""
        return make_options(method, self.tuner_options.get(method, {}))

    def with_options(self, method: str, **changes: Any) -> TuningConfig:
        merged = {**self.tuner_options.get(method, {}), **changes}
        make_options(method, merged)
        return dataclasses.replace(self, tuner_options={**self.tuner_options, method: merged})

    def to_dict(self) -> dict[str, Any]:
        """Every setting, the tuners' defaults included, as plain TOML/JSON values."""
        planner = dataclasses.asdict(self.planner)
        planner["x_min"], planner["x_max"] = list(planner["x_min"]), list(planner["x_max"])
        return {
            "tuner": self.tuner,
            "backend": self.backend,
            "fixed": list(self.fixed),
            **({} if self.dask is None else {"dask": self.dask}),
            "planner": planner,
            "weights": {
                "start": weights_dict(self.bounds.p0),
                "lower": weights_dict(self.bounds.p_min),
                "upper": weights_dict(self.bounds.p_max),
            },
            "tuners": {
                name: _plain(dataclasses.asdict(self.options_for(name)))
                for name in sorted(available_tuners())
            },
        }


def _plain(values: Mapping[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def _weights(table: Any, default: np.ndarray, where: str) -> np.ndarray:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table of {', '.join(WEIGHT_NAMES)}")
    unknown = sorted(set(table) - set(WEIGHT_NAMES))
    if unknown:
        raise ConfigError(f"{where}: unknown weight(s) {', '.join(unknown)}")
    out = default.copy()
    for i, name in enumerate(WEIGHT_NAMES):
        if name in table:
            value = table[name]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}.{name} must be a number, got {value!r}")
            out[i] = float(value)
    return out


def config_from_dict(data: Mapping[str, Any]) -> TuningConfig:
    """Validate and build a config; unknown keys are refused so typos do not pass silently."""
    known = {"tuner", "backend", "fixed", "dask", "planner", "weights", "tuners"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown config key(s): {', '.join(unknown)}")
    try:
        planner = PlannerSettings(**_planner_args(data.get("planner", {})))
    except TypeError as exc:
        raise ConfigError(f"[planner]: {exc}") from None
    weights = data.get("weights", {})
    if not isinstance(weights, Mapping) or set(weights) - {"start", "lower", "upper"}:
        raise ConfigError("[weights] takes the tables start, lower and upper")
    default = WeightBounds()
    bounds = WeightBounds(
        p0=_weights(weights.get("start", {}), default.p0, "weights.start"),
        p_min=_weights(weights.get("lower", {}), default.p_min, "weights.lower"),
        p_max=_weights(weights.get("upper", {}), default.p_max, "weights.upper"),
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
    if tuner not in registry:
        raise ConfigError(f"unknown tuner {tuner!r}; choose from {', '.join(sorted(registry))}")
    backend = str(data.get("backend", DEFAULT_BACKEND))
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose from {', '.join(sorted(BACKENDS))}")
    fixed = tuple(data.get("fixed", HELD_DEFAULT))
    bad = [f for f in fixed if f not in WEIGHT_NAMES]
    if bad:
        raise ConfigError(f"fixed: unknown weight(s) {', '.join(map(str, bad))}")
    return TuningConfig(
        planner=planner,
        bounds=bounds,
        tuner=tuner,
        backend=backend,
        fixed=fixed,
        tuner_options={name: dict(options) for name, options in tuners.items()},
        dask=None if data.get("dask") is None else parse_dask(data["dask"], "dask").address,
    )


def _planner_args(table: Any) -> dict[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError("[planner] must be a table")
    args = dict(table)
    for key in ("x_min", "x_max"):
        if key in args:
            args[key] = tuple(float(v) for v in args[key])
    return args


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
