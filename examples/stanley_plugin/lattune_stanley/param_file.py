"""The controller's own parameter file, ``NAME.stanley.yaml`` (the contract's
:class:`~lattune_core.components.ParameterFile`): ``stanley.gains`` are the start values
of the gains, ``stanley.vehicle`` the settings. Written back with only the gains changed,
every other key, its order and its comments kept (ruamel.yaml's round trip), and lattune's
provenance as the first comment lines (a file tuned again gets the new ones instead)."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import fields
from importlib.resources import files
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from lattune_core.errors import ConfigError
from lattune_core.options import coerce

from .settings import GAIN_NAMES, StanleySettings

SECTION = "stanley"
PROVENANCE = "# lattune: "  # how the provenance lines start, so that a new tuning replaces them


def _document(text: str, where: str) -> Any:
    try:
        document = YAML().load(text)
    except YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML: {exc}") from None
    top = document.get(SECTION) if isinstance(document, Mapping) else None
    if not isinstance(top, Mapping):
        raise ConfigError(f"{where}: no '{SECTION}:' table (a .stanley.yaml file has one)")
    unknown = sorted(set(top) - {"gains", "vehicle"})
    if unknown:
        raise ConfigError(f"{where}: {SECTION}.{', '.join(unknown)}: not gains or vehicle")
    return document


def _table(document: Any, key: str, known: Sequence[str], where: str) -> Mapping[str, Any]:
    table = document[SECTION].get(key, {})
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: {SECTION}.{key} must be a table of {', '.join(known)}")
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(
            f"{where}: {SECTION}.{key}: unknown {', '.join(unknown)}; known: {', '.join(known)}"
        )
    return table


class StanleyYaml:
    """``NAME.stanley.yaml``: the gains and the vehicle of one Stanley controller."""

    suffixes = (".stanley.yaml",)
    description = "the Stanley controller's gains and vehicle (.stanley.yaml)"

    def read(self, path: Path) -> tuple[StanleySettings, dict[str, float]]:
        where = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from None
        document = _document(text, where)
        names = [f.name for f in fields(StanleySettings)]
        vehicle = dict(_table(document, "vehicle", names, where))
        settings = coerce(StanleySettings, vehicle, f"{where}: {SECTION}.vehicle")
        gains = {}
        for name, value in _table(document, "gains", GAIN_NAMES, where).items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}: {SECTION}.gains.{name} must be a number: {value!r}")
            gains[name] = float(value)
        return settings, gains

    def render(
        self, template: Path | None, values: Mapping[str, float], provenance: Sequence[str]
    ) -> str:
        """The template (None: the file this package ships) with the gains in ``values``
        set; the other names in ``values`` (a tuned plant's) are not this file's."""
        source = files(__package__) / "default.stanley.yaml" if template is None else template
        where = str(source)
        lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
        while lines and lines[0].startswith(PROVENANCE):
            lines.pop(0)
        yaml = YAML()
        document = _document("".join(lines), where)
        gains = document[SECTION].setdefault("gains", {})
        _table(document, "gains", GAIN_NAMES, where)
        for name in GAIN_NAMES:
            if name in values:
                gains[name] = float(values[name])
        stream = io.StringIO()
        yaml.dump(document, stream)
        return "".join(f"{PROVENANCE}{line}\n" for line in provenance) + stream.getvalue()


FORMAT = StanleyYaml()
