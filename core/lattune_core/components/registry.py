"""Finding components: entry points of the group ``lattune.components``, and run-time ones.

Every component, the built-in ones too, is an entry point ``NAME = "module:COMPONENT"``
(or ``module``, whose ``COMPONENT`` it is) of an installed distribution, so that a
plugin package is found the way lattune's own components are, by Dask workers too.
A plugin that fails to import is listed with its error and breaks nothing else; two
distributions giving one name different targets is an error naming both. Tests and
notebooks may :func:`register` a component object at run time (this process only).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from ..errors import ConfigError
from .api import Component, resolve

GROUP = "lattune.components"
DEFAULT_COMPONENT = "paper_mpc"


@dataclass(frozen=True)
class Entry:
    """One component as found: where it comes from, and the record or why it cannot load."""

    name: str
    target: str
    distribution: str
    version: str
    component: Component | None = None
    error: str | None = None


_lock = threading.Lock()
_found: dict[str, list[EntryPoint]] | None = None
_loaded: dict[str, Entry] = {}
_runtime: dict[str, Component] = {}


def _scan() -> dict[str, list[EntryPoint]]:
    global _found
    with _lock:
        if _found is None:
            found: dict[str, list[EntryPoint]] = {}
            for ep in entry_points(group=GROUP):
                same = [e for e in found.get(ep.name, []) if e.value == ep.value]
                if not same:  # one distribution seen twice on sys.path (editable + build)
                    found.setdefault(ep.name, []).append(ep)
            _found = found
        return _found


def rescan() -> None:
    """Forget what was found (after installing a plugin into the running interpreter)."""
    global _found
    with _lock:
        _found = None
        _loaded.clear()


def _dist(ep: EntryPoint) -> tuple[str, str]:
    dist = ep.dist
    if dist is None:
        return "?", "?"
    return dist.metadata["Name"], dist.version


def _load(name: str, eps: list[EntryPoint]) -> Entry:
    if len(eps) > 1:
        who = " and ".join(f"{_dist(e)[0]} {_dist(e)[1]} ({e.value})" for e in eps)
        dist, version = _dist(eps[0])
        return Entry(name, eps[0].value, dist, version, error=f"two plugins name {name!r}: {who}")
    ep = eps[0]
    dist, version = _dist(ep)
    try:
        component = resolve(ep.value, "COMPONENT")
    except Exception as exc:  # a broken plugin is listed, never fatal
        return Entry(name, ep.value, dist, version, error=f"{type(exc).__name__}: {exc}")
    if not isinstance(component, Component):
        return Entry(
            name, ep.value, dist, version,
            error=f"{ep.value} is a {type(component).__name__}, not a Component",
        )  # fmt: skip
    if component.name != name:
        return Entry(
            name, ep.value, dist, version,
            error=f"{ep.value} names itself {component.name!r}, its entry point {name!r}",
        )  # fmt: skip
    return Entry(name, ep.value, dist, version, component=component)


def entries() -> list[Entry]:
    """Every component found, loaded or with its error, by name."""
    out = {name: entry(name) for name in _scan()}
    for name, component in _runtime.items():
        out.setdefault(name, Entry(name, "(registered at run time)", "-", "-", component))
    return [out[name] for name in sorted(out)]


def entry(name: str) -> Entry:
    with _lock:
        cached = _loaded.get(name)
    if cached is not None:
        return cached
    if name in _runtime and name not in _scan():
        return Entry(name, "(registered at run time)", "-", "-", _runtime[name])
    eps = _scan().get(name)
    if eps is None:
        raise ConfigError(f"unknown component {name!r}; choose from {', '.join(names())}")
    found = _load(name, eps)
    with _lock:
        _loaded[name] = found
    return found


def installed(name: str) -> bool:
    """Whether ``name`` is an installed entry point (so other processes find it too)."""
    return name in _scan()


def names() -> list[str]:
    """The names of the components that load."""
    return [e.name for e in entries() if e.component is not None]


def get_component(name: str) -> Component:
    """The component ``name``; a clear :class:`ConfigError` when it is unknown or broken."""
    if name in _runtime:
        return _runtime[name]
    found = entry(name)
    if found.component is None:
        raise ConfigError(f"component {name!r} ({found.distribution}) cannot load: {found.error}")
    return found.component


def for_file(path: str | Path) -> list[str]:
    """The components whose own parameter file ``path`` is named like."""
    name = Path(path).name.lower()
    return [e.name for e in entries() if e.component is not None and e.component.takes_file(name)]


def register(component: Component) -> None:
    """Make ``component`` available in this process (an installed plugin needs no call)."""
    if component.name in _scan():
        raise ConfigError(f"component {component.name!r} is already installed as a plugin")
    _runtime[component.name] = component


def unregister(name: str) -> None:
    _runtime.pop(name, None)
