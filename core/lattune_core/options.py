"""What each option of a dataclass is, and one strict coercion of config values into it.

A tuner's (or the planner's) options dataclass describes itself: choice options are
typed ``Literal[...]``, and every field carries ``metadata={"help": ...}``, one line
in words. :func:`option_specs` reads that for forms and help; :func:`coerce` builds
the dataclass from plain (TOML/JSON) values with the hints as the only rule: an int
must be an int (20.0 is refused), a float takes an int, a tuple comes from a list,
a Literal must be one of its values and a bool must be a bool.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from .errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class OptionSpec:
    """One field: its value type (``kind``), default, allowed values, help and tuple item type."""

    name: str
    kind: type
    default: Any
    choices: tuple[str, ...] | None
    help: str
    item: type | None


def _unwrap_optional(hint: Any) -> tuple[Any, bool]:
    """``X | None`` → (X, True); anything else → (hint, False)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return args[0], True
    return hint, False


def _describe(hint: Any) -> tuple[type, tuple[str, ...] | None, type | None]:
    hint, _ = _unwrap_optional(hint)
    origin = typing.get_origin(hint)
    if origin is Literal:
        values = typing.get_args(hint)
        return type(values[0]), tuple(values), None
    if origin is tuple:
        return tuple, None, typing.get_args(hint)[0]
    if isinstance(hint, type):
        return hint, None, None
    raise TypeError(f"option type {hint!r} is not supported")


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def option_specs(cls: type) -> list[OptionSpec]:
    """The fields of the dataclass ``cls`` as :class:`OptionSpec`, in declaration order."""
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        kind, choices, item = _describe(hints[f.name])
        help_text = f.metadata.get("help", "")
        specs.append(OptionSpec(f.name, kind, _default(f), choices, help_text, item))
    return specs


_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def coerce_value(hint: Any, value: Any, where: str) -> Any:
    """``value`` as the type ``hint`` says, or a ConfigError naming ``where`` and the type."""
    hint, optional = _unwrap_optional(hint)
    if value is None and optional:
        return None
    origin = typing.get_origin(hint)
    if origin is Literal:
        allowed = typing.get_args(hint)
        if not any(type(value) is type(a) and value == a for a in allowed):
            listed = ", ".join(repr(a) for a in allowed)
            raise ConfigError(f"{where} must be one of {listed}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        variadic = len(args) == 2 and args[1] is Ellipsis
        items = args[:1] if variadic else args
        if not isinstance(value, list | tuple) or (not variadic and len(value) != len(args)):
            count = "" if variadic else f"{len(args)} "
            raise ConfigError(
                f"{where} must be a list of {count}{_plural(items[0])}, got {value!r}"
            )
        return tuple(
            coerce_value(items[0] if variadic else items[i], v, f"{where}[{i}]")
            for i, v in enumerate(value)
        )
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            whole = isinstance(value, float) and value.is_integer()
            hint_text = f" (write {int(value)}, without the decimal point)" if whole else ""
            raise ConfigError(f"{where} must be an integer, got {value!r}{hint_text}")
        return value
    if hint is bool or hint is str:
        if not isinstance(value, hint):
            raise ConfigError(f"{where} must be {_NAMES[hint]}, got {value!r}")
        return value
    if dataclasses.is_dataclass(hint):  # a nested settings record (a table in TOML)
        return value if isinstance(value, hint) else coerce(hint, value, where)
    raise TypeError(f"option type {hint!r} is not supported")


def _plural(hint: Any) -> str:
    return {float: "numbers", int: "integers", str: "strings", bool: "booleans"}.get(hint, "values")


def coerce(cls: type[T], mapping: Any, where: str) -> T:
    """An instance of the dataclass ``cls`` from ``mapping`` (missing keys: defaults).

    Unknown keys, values of the wrong type and values its ``__post_init__`` refuses
    all raise one :class:`ConfigError` that starts with ``where``. Keys in the class's
    ``RETIRED`` (options it once had, which every config saved then holds) are dropped.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where} must be a table of options, got {mapping!r}")
    retired = getattr(cls, "RETIRED", frozenset())
    mapping = {key: v for key, v in mapping.items() if key not in retired}
    hints = typing.get_type_hints(cls)
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(mapping) - set(known))
    if unknown:
        raise ConfigError(
            f"{where}: unknown option(s) {', '.join(map(str, unknown))}; known: {', '.join(known)}"
        )
    values = {key: coerce_value(hints[key], v, f"{where}.{key}") for key, v in mapping.items()}
    try:
        return cls(**values)
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
