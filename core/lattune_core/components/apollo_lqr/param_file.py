"""Apollo's ``control_conf.pb.txt`` as the component's parameter file (the contract's
:class:`~lattune_core.components.ParameterFile`): read into the controller's settings and
start values, and written back with only the tuned fields' value tokens changed: into the
conf tuning started from, or, with none, into the ``control_conf.pb.txt`` the component
ships (Apollo's own, whose lateral settings are its defaults)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from .pbtxt import ControlConf, control_conf_text, read_control_conf
from .settings import LqrSettings
from .tuned import NAMES, conf_field, values_of, with_values

_DEFAULTS = values_of(LqrSettings())
# Apollo's control conf as its control module ships it (Apache-2.0, the licence beside it)
DEFAULTS = Path(__file__).with_name("control_conf.pb.txt")


class ControlConfText:
    """A ControlConf with its ``lat_controller_conf``, or that section alone."""

    suffixes = (".pb.txt",)
    description = "Apollo's control conf (control_conf.pb.txt, lat_controller_conf)"

    def read(self, path: Path) -> tuple[LqrSettings, dict[str, float]]:
        conf = read_control_conf(path)
        if not isinstance(conf, ControlConf):  # the lateral section alone
            whole = ControlConf()
            whole.lat_controller_conf.CopyFrom(conf)
            conf = whole
        settings = LqrSettings.from_message(conf)
        # the tuned fields travel as θ (the start values); the settings keep the defaults
        # there, so that they are what the file holds besides the parameters
        return with_values(settings, _DEFAULTS), values_of(settings)

    def render(
        self, template: Path | None, values: Mapping[str, float], provenance: Sequence[str]
    ) -> str:
        source = f"started from {template}"
        if template is None:
            template, source = DEFAULTS, f"started from Apollo's shipped {DEFAULTS.name}"
        fields = {conf_field(name): float(values[name]) for name in NAMES if name in values}
        lines = [*provenance, source]
        return control_conf_text(template.read_text(), fields, lines, str(template))


FORMAT = ControlConfText()
