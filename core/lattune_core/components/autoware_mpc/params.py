"""Autoware's lateral controller parameter file: read it typed, write it back with tuned values.

``autoware_mpc_lateral_controller`` loads a ROS 2 parameter file in the layout of its
``param/lateral_controller_defaults.param.yaml`` (``/**: ros__parameters:`` and one key a
parameter, ``steering_offset`` nested). :func:`read_params` reads every key into
:class:`LateralControllerSettings` and refuses, with one message, a file of another node
or a value of the wrong type: the node declares each parameter with a type
(``declare_parameter<double>`` and so on) and rclcpp refuses an integer where a double is
declared, so ``1`` for a weight is refused here too, with the fix.

:func:`write_params` goes the other way through ruamel.yaml's round trip (PyYAML drops
comments and order), so the exported file is the user's own file: every key in its order,
every comment, only the tuned values replaced, each marked with its earlier value, and the
provenance as comments at the top (ruamel may even out the spaces between a key and its
value). It drops into autoware_launch as the file it replaces.
"""

from __future__ import annotations

import dataclasses
import io
import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML, CommentedMap, CommentedSeq
from ruamel.yaml.error import YAMLError

from ...atomic import atomic_write
from ...errors import ConfigError

NODE_PACKAGE = "autoware_mpc_lateral_controller"
# A key no other node's file has: without it the file belongs to another node.
_SIGNATURE_KEY = "mpc_prediction_horizon"


class ParamFileError(ConfigError):
    """A parameter file lattune cannot use; the message names the file and the key."""


@dataclass(frozen=True)
class SteeringOffsetSettings:
    """``steering_offset.*``: the offset remover (off in re-simulation, kept for the export)."""

    enable_auto_steering_offset_removal: bool
    update_vel_threshold: float
    update_steer_threshold: float
    average_num: int
    steering_offset_limit: float


@dataclass(frozen=True)
class LateralControllerSettings:
    """Every parameter the node declares (``declare_parameter`` in mpc_lateral_controller.cpp),
    with its type: each is required, as rclcpp refuses a node without a declared value.

    ``extra`` holds keys the node does not declare (it ignores them; Autoware's own file has
    two, ``acceleration_limit`` and ``velocity_time_constant``, the node reading
    ``mpc_acceleration_limit`` and ``mpc_velocity_time_constant``); they are kept so that a
    written file loses nothing.
    """

    traj_resample_dist: float
    use_steer_prediction: bool
    use_delayed_initial_state: bool
    enable_path_smoothing: bool
    path_filter_moving_ave_num: int
    curvature_smoothing_num_traj: int
    curvature_smoothing_num_ref_steer: int
    extend_trajectory_for_end_yaw_control: bool
    qp_solver_type: str
    mpc_prediction_horizon: int
    mpc_prediction_dt: float
    mpc_weight_lat_error: float
    mpc_weight_heading_error: float
    mpc_weight_heading_error_squared_vel: float
    mpc_weight_steering_input: float
    mpc_weight_steering_input_squared_vel: float
    mpc_weight_lat_jerk: float
    mpc_weight_steer_rate: float
    mpc_weight_steer_acc: float
    mpc_low_curvature_weight_lat_error: float
    mpc_low_curvature_weight_heading_error: float
    mpc_low_curvature_weight_heading_error_squared_vel: float
    mpc_low_curvature_weight_steering_input: float
    mpc_low_curvature_weight_steering_input_squared_vel: float
    mpc_low_curvature_weight_lat_jerk: float
    mpc_low_curvature_weight_steer_rate: float
    mpc_low_curvature_weight_steer_acc: float
    mpc_low_curvature_thresh_curvature: float
    mpc_weight_terminal_lat_error: float
    mpc_weight_terminal_heading_error: float
    mpc_zero_ff_steer_deg: float
    mpc_acceleration_limit: float
    mpc_velocity_time_constant: float
    mpc_min_prediction_length: float
    vehicle_model_type: str
    input_delay: float
    vehicle_model_steer_tau: float
    steer_rate_lim_dps_list_by_curvature: tuple[float, ...]
    curvature_list_for_steer_rate_lim: tuple[float, ...]
    steer_rate_lim_dps_list_by_velocity: tuple[float, ...]
    velocity_list_for_steer_rate_lim: tuple[float, ...]
    steering_lpf_cutoff_hz: float
    error_deriv_lpf_cutoff_hz: float
    stop_state_entry_ego_speed: float
    stop_state_entry_target_speed: float
    converged_steer_rad: float
    keep_steer_control_until_converged: bool
    new_traj_duration_time: float
    new_traj_end_dist: float
    mpc_converged_threshold_rps: float
    steering_offset: SteeringOffsetSettings
    publish_debug_trajectories: bool
    extra: Mapping[str, Any] = field(default_factory=dict)

    def replace(self, values: Mapping[str, Any]) -> LateralControllerSettings:
        """A copy with ``values`` (flat parameter names, ``steering_offset.x`` nested) set."""
        flat = {k: v for k, v in values.items() if "." not in k}
        nested = {k.split(".", 1)[1]: v for k, v in values.items() if "." in k}
        for key in flat:
            if key not in _declared(type(self)):
                raise ParamFileError(f"{key} is not a parameter of {NODE_PACKAGE}")
        offset = dataclasses.replace(self.steering_offset, **nested)
        return dataclasses.replace(self, **flat, steering_offset=offset)


def _declared(cls: type) -> dict[str, Any]:
    """The parameters a settings class declares and their types (``extra`` is not one)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.name != "extra"}


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "a bool"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a double"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return "empty" if value is None else type(value).__name__


def _coerce(source: str, key: str, kind: Any, value: Any) -> Any:
    """``value`` as ``kind``, or the message rclcpp's refusal would give, with the fix."""
    where = f"{source}: {key}"
    if kind is float:
        if isinstance(value, float):
            return float(value)
        if isinstance(value, int) and not isinstance(value, bool):
            raise ParamFileError(
                f"{where} is {value}, an integer; the node declares it a double and ROS 2 "
                f"refuses an integer there: write {float(value)!r}"
            )
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return int(value)
    elif kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is str:
        if isinstance(value, str):
            return str(value)
    elif typing.get_origin(kind) is tuple:
        if isinstance(value, list) and all(isinstance(v, float) for v in value):
            return tuple(float(v) for v in value)
        if isinstance(value, list):
            raise ParamFileError(
                f"{where} must be a list of doubles (write 40.0, not 40), got {list(value)}"
            )
    names = {float: "a double", int: "an integer", bool: "a bool (true/false)", str: "a string"}
    wanted = names.get(kind, "a list of doubles")
    raise ParamFileError(f"{where} must be {wanted}, got {_describe(value)} ({value!r})")


def _node_parameters(document: Any, source: str) -> CommentedMap:
    """The ``ros__parameters`` mapping of the file's one node entry (``/**`` in Autoware's)."""
    if not isinstance(document, Mapping) or len(document) != 1:
        raise ParamFileError(
            f"{source}: not a ROS 2 parameter file of one node "
            "(expected '/**:' then 'ros__parameters:')"
        )
    ((node, body),) = document.items()
    if not isinstance(body, Mapping) or not isinstance(body.get("ros__parameters"), Mapping):
        raise ParamFileError(f"{source}: '{node}:' has no 'ros__parameters:' mapping")
    return body["ros__parameters"]


def _load(text: str, source: str) -> Any:
    try:
        return _round_trip().load(text)
    except YAMLError as error:
        raise ParamFileError(f"{source}: not valid YAML ({error})".replace("\n", " ")) from None


def parse_params(text: str, source: str = "<text>") -> LateralControllerSettings:
    """The settings in a parameter file's text; ``source`` names it in messages."""
    params = _node_parameters(_load(text, source), source)
    if _SIGNATURE_KEY not in params:
        sample = ", ".join(list(params)[:4])
        raise ParamFileError(
            f"{source}: not a parameter file of {NODE_PACKAGE} (no {_SIGNATURE_KEY}; "
            f"its keys {sample}{', …' if len(params) > 4 else ''} belong to another node)"
        )
    declared = _declared(LateralControllerSettings)
    missing = [key for key in declared if key not in params]
    if missing:
        raise ParamFileError(
            f"{source}: lacks {', '.join(missing)}; {NODE_PACKAGE} declares every one of them"
        )
    values: dict[str, Any] = {}
    for key, kind in declared.items():
        if kind is SteeringOffsetSettings:
            values[key] = _nested(source, key, params[key])
        else:
            values[key] = _coerce(source, key, kind, params[key])
    extra = {key: params[key] for key in params if key not in declared}
    return LateralControllerSettings(**values, extra=extra)


def _nested(source: str, key: str, body: Any) -> SteeringOffsetSettings:
    if not isinstance(body, Mapping):
        raise ParamFileError(f"{source}: {key} must be a mapping, got {_describe(body)}")
    declared = _declared(SteeringOffsetSettings)
    missing = [name for name in declared if name not in body]
    if missing:
        raise ParamFileError(f"{source}: {key} lacks {', '.join(missing)}")
    return SteeringOffsetSettings(
        **{
            name: _coerce(source, f"{key}.{name}", kind, body[name])
            for name, kind in declared.items()
        }
    )


def read_params(path: str | Path) -> LateralControllerSettings:
    """Read ``path``; :class:`ParamFileError` says what is wrong with it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ParamFileError(f"{path}: cannot be read ({error})") from None
    return parse_params(text, str(path))


def settings_values(settings: LateralControllerSettings) -> dict[str, Any]:
    """Every declared parameter as ``name → value`` (``steering_offset.x`` for the nested)."""
    out: dict[str, Any] = {}
    for name in _declared(LateralControllerSettings):
        value = getattr(settings, name)
        if isinstance(value, SteeringOffsetSettings):
            for sub in _declared(SteeringOffsetSettings):
                out[f"{name}.{sub}"] = getattr(value, sub)
        else:
            out[name] = value
    return out


def _round_trip() -> YAML:
    yaml = YAML(typ="rt")
    yaml.preserve_quotes = True
    yaml.width = 4096  # never re-wrap a long comment or flow list
    yaml.indent(mapping=2, sequence=4, offset=2)
    return yaml


def _same_type(old: Any, new: Any) -> bool:
    if isinstance(old, bool) or isinstance(new, bool):
        return isinstance(old, bool) and isinstance(new, bool)
    if isinstance(old, float):
        return isinstance(new, int | float)
    if isinstance(old, int):
        return isinstance(new, int)
    if isinstance(old, str):
        return isinstance(new, str)
    if isinstance(old, list):
        return isinstance(new, Sequence) and all(isinstance(v, int | float) for v in new)
    return False


def write_params(
    source_text: str,
    values: Mapping[str, Any],
    provenance: Sequence[str] = (),
    source: str = "<text>",
) -> str:
    """``source_text`` with ``values`` replaced, every other key, order and comment kept.

    ``values`` maps parameter names (``steering_offset.x`` for the nested ones) to new
    values of the type the file has; a changed value gets ``# lattune: was OLD`` at the end
    of its line and ``provenance`` goes first, one ``#`` line each.
    """
    parse_params(source_text, source)  # the same refusals as reading it
    yaml = _round_trip()
    document = yaml.load(source_text)
    params = _node_parameters(document, source)
    for name, new in values.items():
        *outer, key = name.split(".")
        target = params
        for part in outer:
            target = target.get(part) if isinstance(target, Mapping) else None
        if not isinstance(target, Mapping) or key not in target:
            raise ParamFileError(f"{source}: has no parameter {name} to replace")
        old = target[key]
        if not _same_type(old, new):
            raise ParamFileError(f"{source}: {name} is {_describe(old)}, cannot take {new!r}")
        if isinstance(old, list):
            if [float(v) for v in new] == list(old):
                continue
            new = _flow_like(old, [float(v) for v in new])
        else:
            new = float(new) if isinstance(old, float) else new
            if isinstance(new, float) and not math.isfinite(new):
                raise ParamFileError(f"{name} = {new} is not a finite number")
            if new == old:
                continue
        target[key] = new
        _mark_changed(target, key, old)
    stream = io.StringIO()
    yaml.dump(document, stream)
    header = "".join(f"# {line}\n" if line else "#\n" for line in provenance)
    return header + stream.getvalue()


def _flow_like(old: Any, new: list[float]) -> CommentedSeq:
    """A new list written in the style (``[a, b]`` or one item a line) of the one it replaces."""
    seq = CommentedSeq(new)
    if old.fa.flow_style():
        seq.fa.set_flow_style()
    return seq


def _mark_changed(target: CommentedMap, key: str, old: Any) -> None:
    """Keep the line's own comment and say what the value was before."""
    note = f"lattune: was {old}"
    slot = target.ca.items.get(key)
    comment = slot[2] if slot and len(slot) > 2 and slot[2] is not None else None
    if comment is not None:
        text = comment.value.rstrip("\n")
        comment.value = f"{text} ({note})\n"
    else:
        target.yaml_add_eol_comment(note, key)


def export_params(
    path: str | Path,
    source_text: str,
    values: Mapping[str, Any],
    provenance: Sequence[str] = (),
    *,
    overwrite: bool = False,
) -> None:
    """Write :func:`write_params`'s text to ``path`` atomically (nothing written on a refusal)."""
    text = write_params(source_text, values, provenance, str(path))
    atomic_write(path, lambda stream: stream.write(text.encode("utf-8")), overwrite=overwrite)


def load_text(path: str | Path) -> str:
    """The file's text for :func:`write_params` (the same refusals as :func:`read_params`)."""
    read_params(path)
    return Path(path).read_text(encoding="utf-8")


__all__ = [
    "NODE_PACKAGE",
    "LateralControllerSettings",
    "ParamFileError",
    "SteeringOffsetSettings",
    "export_params",
    "load_text",
    "parse_params",
    "read_params",
    "settings_values",
    "write_params",
]
