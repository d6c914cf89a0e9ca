"""Autoware's ``.param.yaml`` as the component's parameter file (the contract's
:class:`~lattune_core.components.ParameterFile`): read into the controller's settings and
start weights, and written back with only the tuned weights changed."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ...errors import ConfigError
from .params import load_text, read_params, write_params
from .port import PARAMETERS, MpcSettings, weights_from_params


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
        if template is None:
            raise ConfigError(
                "an Autoware parameter file is written into the one tuning started from: "
                "--params FILE.param.yaml"
            )
        tuned = {p.key: values[p.name] for p in PARAMETERS if p.name in values}
        lines = [*provenance, f"started from {template}"]
        return write_params(load_text(template), tuned, lines, str(template))


FORMAT = ParamYaml()
