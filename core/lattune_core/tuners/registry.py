"""Finding tuners: entry points of the group ``lattune.tuners``, and what each can tune.

Every tuner, the built-in ones too, is an entry point ``NAME = "module:TUNER"`` (or
``module``, whose ``TUNER`` it is) naming a :class:`~lattune_core.tuning.TunerSpec` of an
installed distribution, exactly as components are found (group ``lattune.components``).
A plugin that fails to load is listed with its error and breaks nothing else; two
distributions giving one name different targets is an error naming both. A source tree
run without being installed (its metadata naming none) still has the built-in ones.
:func:`~lattune_core.tuning.register_tuner` adds one at run time (this process only).

:func:`fit` says whether a tuner can run for a component's backend, from the tuner's
:class:`~lattune_core.tuning.Needs` and the backend's capabilities: the ukf needs a
one-step function, a tuner that takes gradients gets them by finite differences where
the backend computes no sensitivities.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points

from ..components import Component, resolve
from ..tuning import TUNERS, TunerSpec

GROUP = "lattune.tuners"


@dataclass(frozen=True)
class TunerEntry:
    """One tuner as found: where it comes from, and the spec or why it cannot load."""

    name: str
    target: str
    distribution: str
    version: str
    spec: TunerSpec | None = None
    error: str | None = None


_lock = threading.Lock()
_found: dict[str, TunerEntry] | None = None


def _dist(ep: EntryPoint) -> tuple[str, str]:
    dist = ep.dist
    return ("?", "?") if dist is None else (dist.metadata["Name"], dist.version)


def _load(name: str, eps: list[EntryPoint]) -> TunerEntry:
    dist, version = _dist(eps[0])
    if len(eps) > 1:
        who = " and ".join(f"{_dist(e)[0]} {_dist(e)[1]} ({e.value})" for e in eps)
        return TunerEntry(
            name, eps[0].value, dist, version, error=f"two tuners name {name!r}: {who}"
        )
    target = eps[0].value
    try:
        spec = resolve(target, "TUNER")
    except Exception as exc:  # a broken plugin is listed, never fatal
        return TunerEntry(name, target, dist, version, error=f"{type(exc).__name__}: {exc}")
    if not isinstance(spec, TunerSpec):
        error = f"{target} is a {type(spec).__name__}, not a TunerSpec"
    elif spec.name != name:
        error = f"{target} names itself {spec.name!r}, its entry point {name!r}"
    else:
        return TunerEntry(name, target, dist, version, spec=spec)
    return TunerEntry(name, target, dist, version, error=error)


def scan() -> dict[str, TunerEntry]:
    """The entry points, loaded once; each that loads joins ``TUNERS``."""
    global _found
    with _lock:
        if _found is None:
            grouped: dict[str, list[EntryPoint]] = {}
            for ep in entry_points(group=GROUP):
                if all(e.value != ep.value for e in grouped.get(ep.name, [])):
                    grouped.setdefault(ep.name, []).append(ep)
            found = {name: _load(name, eps) for name, eps in grouped.items()}
            from . import BUILT_IN  # a source tree run uninstalled: its metadata names none

            for spec in BUILT_IN:
                if spec.name not in found:
                    found[spec.name] = TunerEntry(
                        spec.name, "(built in, not installed)", "lattune-core", "-", spec=spec
                    )
            for entry in found.values():
                if entry.spec is not None:
                    TUNERS.setdefault(entry.name, entry.spec)
            _found = found
        return _found


def rescan() -> None:
    """Forget what was found (after installing a plugin into the running interpreter)."""
    global _found
    with _lock:
        if _found is not None:
            for name, entry in _found.items():
                if entry.spec is not None and TUNERS.get(name) is entry.spec:
                    del TUNERS[name]
        _found = None


def entries() -> list[TunerEntry]:
    """Every tuner found, loaded or with its error, and those registered at run time."""
    found = dict(scan())
    for name, spec in TUNERS.items():
        if found.get(name) is None or found[name].spec is not spec:
            found[name] = TunerEntry(name, "(registered at run time)", "-", "-", spec=spec)
    return [found[name] for name in sorted(found)]


@dataclass(frozen=True)
class Fit:
    """Whether a tuner can run for a component's backend: ``reason`` why not (None: it
    can), ``note`` how it will (its gradients by finite differences)."""

    reason: str | None = None
    note: str | None = None


def fit(spec: TunerSpec, component: Component, backend: str | None = None) -> Fit:
    """What :class:`Fit` says of ``spec`` for ``component``'s ``backend`` (None: its default)."""
    needs = spec.needs
    name = backend or component.default_backend
    try:
        caps = component.capabilities(name)
    except Exception as exc:  # a backend that does not import: said, not fatal
        return Fit(reason=f"its {name} backend cannot load: {type(exc).__name__}: {exc}")
    if needs.one_step and not (caps.one_step and component.step_model is not None):
        return Fit(
            reason=f"it needs a one-step function and a step model, which {component.name}"
            f" ({name}) has not"
        )
    if (needs.gradients or needs.exact) and not caps.sensitivities:
        if needs.exact:
            return Fit(reason=f"it needs exact sensitivities, which the {name} backend lacks")
        return Fit(note="gradients by finite differences (2 runs per free parameter and drive)")
    return Fit()
