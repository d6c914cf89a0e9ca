"""Autoware's ``.param.yaml`` as the component's parameter file (the contract's
:class:`~lattune_core.components.ParameterFile`): read into the controller's settings and
start weights, and written back with only the tuned weights changed: into the file tuning
started from, or, with none, into the defaults file the component ships (Autoware's
``lateral_controller_defaults.param.yaml``, whose settings and weights are its defaults)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from .params import load_text, read_params, write_params
from .port import PARAMETERS, MpcSettings, weights_from_params

# Autoware's own file, as its package ships it (Apache-2.0, the licence beside it)
DEFAULTS = Path(__file__).with_name("lateral_controller_defaults.param.yaml")


class ParamYaml:
    """``lateral_controller.param.yaml``: every key, its order and comments kept on write."""

    suffixes = (".param.yaml",)
    description = "Autoware's lateral controller parameters (.param.yaml)"

    def read(self, path: Path) -> tuple[MpcSettings, dict[str, float]]:
        file = read_params(path)
        return MpcSettings.from_params(file), weights_from_params(file)

    def render(
        self, template: Path | None, values: Mapping[str, float], provenance: Sequence[str]
    ) -> str:
        source = f"started from {template}"
        if template is None:
            template, source = DEFAULTS, f"started from Autoware's shipped {DEFAULTS.name}"
        tuned = {p.key: values[p.name] for p in PARAMETERS if p.name in values}
        return write_params(load_text(template), tuned, [*provenance, source], str(template))


FORMAT = ParamYaml()
