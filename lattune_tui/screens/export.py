"""Write the tuned weights to a file: the result document (JSON), ROS 2 parameters (YAML) or,
for a component with a parameter file of its own (Autoware's ``.param.yaml``), the file
tuning started from with the tuned values in it.

The JSON is the same document ``lattune-tui --batch`` writes, provenance included,
because both go through the engine's ``export.write_result``, with every segment
the drive was tuned on: written atomically, and never over an existing file unless
the user confirms it here. The ``.param.yaml`` is the one ``--out FILE.param.yaml`` writes
(every key of the ``params`` file kept in order, the provenance as comments).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import Screen
from textual.widgets import Header, Input, Label, RadioButton, RadioSet, Static

from lattune_core import DriveLog, TuningResult
from lattune_core.components import get_component
from lattune_core.config import TuningConfig
from lattune_core.export import (
    ExportError,
    parameter_file,
    result_document,
    ros2_parameters,
    write_result,
    yaml_comments,
)

from ..format import display_path
from ..places import user_folder
from ..widgets.field import Field
from ..widgets.footer import Footer
from ..widgets.toggles import TickRadio
from .confirm import ConfirmScreen
from .styled_once import StyledOnce

NODE_DEFAULT = "lateral_planner"
FORMATS = {"json": ".json", "yaml": ".yaml"}  # and "param": the component's own file


def export_format(path: Path, component: str) -> str:
    """The format a path's name says: ``param`` (the component's own file), ``yaml`` or ``json``."""
    if get_component(component).takes_file(path.name.lower()):
        return "param"
    return "yaml" if path.suffix.lower() in (".yaml", ".yml") else "json"


def file_stem(path: Path, suffixes: Sequence[str] = ()) -> str:
    """The name without its format's extension (``.param.yaml`` counts as one)."""
    name = path.name
    for suffix in suffixes:
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def default_path(
    drives: Sequence[DriveLog], method: str, directory: Path | None = None, suffix: str = ".json"
) -> Path:
    """``<log name>-<tuner>.json`` (or ``suffix``) in ``directory``, else next to the log
    (not lattune's own folders: else the working directory, or home; :mod:`..places`).

    A campaign of several logs is named after the folder that holds them all. The
    first name not taken yet (``-2``, ``-3``, … appended), so that a second run's
    export does not start on top of the first one's file.
    """
    sources = sorted({Path(d.source) for d in drives if d.source})
    if len(sources) > 1:
        folder = Path(os.path.commonpath([s.parent for s in sources]))
        stem, here = folder.name or "campaign", folder
    elif sources:
        stem, here = sources[0].stem, sources[0].parent
    else:
        stem, here = "drive", Path()
    if directory is None:
        directory = user_folder((here, Path.cwd()))
    path = directory / f"{stem}-{method}{suffix}"
    number = 2
    while path.exists():
        path = directory / f"{stem}-{method}-{number}{suffix}"
        number += 1
    return path


class ExportScreen(StyledOnce, Screen[Path | None]):
    """Choose a format and a path, see what will be written, write it."""

    HELP = """\
**JSON**: the result document with provenance (log path and SHA-256, config, tuner
options, costs, deviations, messages), exactly what `lattune-tui --batch --out` writes.
**YAML**: a ROS 2 parameter file with the tuned weights under the node you name.
**The component's own file** (Autoware's .param.yaml, for one): the params file tuning
started from, every key kept in order, the tuned values in it and the provenance as
comments, for the stack to load.

The path starts in the folder of the last export, else next to the log (the working
directory, or your home, for lattune's own sample logs), named after the log and the
tuner, in the format of the last export. The format follows the file's extension;
**Ctrl+T** switches it. With no parameter file given in the set-up, the component's own
file is written into the defaults file it ships. **Ctrl+S** (or Enter in the path) writes
the file atomically; an existing file is replaced only after you confirm. Escape goes back
without writing.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+s", "write", "Write", id="export.write"),
        Binding("ctrl+t", "toggle_format", "Format", id="export.format"),
        Binding("escape", "cancel", "Cancel", id="export.cancel"),
    ]

    def __init__(
        self,
        result: TuningResult,
        drives: Sequence[DriveLog],
        config: TuningConfig,
        directory: Path | None = None,
        sections: Mapping[str, Any] | None = None,
        fmt: str = "json",
    ) -> None:
        """``fmt``: the format first offered (the last export's), if this result has it."""
        super().__init__()
        self.result = result
        self.drives = tuple(drives)
        self.config = config
        self.directory = directory
        self.sections = sections  # the campaign's keys: drives, validation
        self.own = get_component(result.component).file_format()  # its parameter file, if any
        self.suffixes = dict(FORMATS)
        if self.own is not None:
            self.suffixes["param"] = self.own.suffixes[0]
        self.formats = tuple(self.suffixes)
        # the path offered, until the user edits it
        self._proposed = self._default(self.suffixes.get(fmt, FORMATS["json"]))
        # each format's preview (and YAML's per node), made once: a parameter file's, with
        # its KPI lines, took 0.13 s, on every key typed into the path
        self._previews: dict[tuple[str, str], str] = {}

    def compose(self) -> ComposeResult:
        yield Header()
        with Vertical(id="export-form") as form:
            form.border_title = "Export"
            # short labels: the three stay whole on one row at 80 columns (with "its own
            # .param.yaml" the longer ones cut the last); the help says what each writes
            # composed with the offered format pressed: pressed at mount instead, before the
            # RadioSet's own mount, two stayed pressed ("(•) JSON … (•) its own .pb.txt")
            first = export_format(Path(self._proposed).expanduser(), self.result.component)
            with RadioSet(id="format", compact=True):
                yield TickRadio("JSON result", value=first == "json", id="format-json")
                yield TickRadio("ROS 2 YAML", value=first == "yaml", id="format-yaml")
                if self.own is not None:
                    label = f"its own {self.own.suffixes[0]}"
                    yield TickRadio(label, value=first == "param", id="format-param")
            with Horizontal(classes="form-row"):
                yield Label("path", classes="form-label")
                yield Field(
                    self._proposed,
                    compact=True,
                    select_on_focus=False,
                    id="export-path",
                )
            with Horizontal(classes="form-row", id="node-row"):
                yield Label("ROS 2 node", classes="form-label")
                yield Field(NODE_DEFAULT, compact=True, select_on_focus=False, id="export-node")
            yield Static("", id="export-status", markup=False)
        with VerticalScroll(id="preview-box") as preview:
            preview.border_title = "Will be written"
            yield Static("", id="preview", markup=False)
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = f"Export · {self.result.method}"
        self.query_one("#export-path", Input).focus()
        self._status("Enter or Ctrl+S writes; an existing file is replaced only if you say so.")
        self._sync()

    def _path(self) -> Path:
        return Path(self.query_one("#export-path", Input).value.strip()).expanduser()

    def _node(self) -> str:
        return self.query_one("#export-node", Input).value.strip() or NODE_DEFAULT

    def _format(self) -> str:
        """The format the path's extension names: param, yaml or json."""
        return export_format(self._path(), self.result.component)

    def _preview(self) -> str:
        if self._format() == "param":
            try:
                return parameter_file(self.result, self.drives, self.config, self.sections)
            except (ExportError, OSError) as exc:
                return str(exc)
        if self._format() == "yaml":
            comments = yaml_comments(self.result, self.drives, self.sections)
            return ros2_parameters(self.result, self._node(), comments)
        try:
            document = result_document(self.result, self.drives, self.config, self.sections)
        except ExportError as exc:
            return str(exc)
        return json.dumps(document, indent=2)

    def _sync(self) -> None:
        """Match the format buttons, the node field and the preview to the path's extension."""
        chosen = self._format()
        # Press the one that applies; the RadioSet releases the others. Its Changed is not
        # sent: it would arrive after keys typed meanwhile, and _format_chosen would take
        # the mirror's move for the user's choice and rewrite the path under the typing.
        with self.prevent(RadioSet.Changed):
            self.query_one(f"#format-{chosen}", RadioButton).value = True
        self.query_one("#node-row").display = chosen == "yaml"
        key = (chosen, self._node() if chosen == "yaml" else "")
        if key not in self._previews:  # the path's name changes nothing written
            self._previews[key] = self._preview()
        self.query_one("#preview", Static).update(self._previews[key])

    @on(Input.Changed)
    def _edited(self) -> None:
        self._sync()

    @on(RadioSet.Changed)
    def _format_chosen(self, event: RadioSet.Changed) -> None:
        wanted = (event.pressed.id or "").removeprefix("format-")
        if wanted != self._format():
            self._set_suffix(self.suffixes[wanted])

    def _default(self, suffix: str) -> str:
        path = default_path(self.drives, self.result.method, self.directory, suffix)
        return display_path(path)

    def _set_suffix(self, suffix: str) -> None:
        """The other format: the path offered is offered afresh (its first free name in that
        format, not the other's ``-2``); a path the user typed keeps its name."""
        path = self._path()
        field = self.query_one("#export-path", Input)
        if field.value.strip() == self._proposed:
            self._proposed = field.value = self._default(suffix)
            return
        own = tuple(self.own.suffixes) if self.own is not None else ()
        name = f"{file_stem(path, own)}{suffix}" if path.name else f"weights{suffix}"
        field.value = str(path.with_name(name) if path.name else Path(name))

    def action_toggle_format(self) -> None:
        """The next format: JSON, YAML (and the component's own file, if it has one)."""
        following = self.formats[(self.formats.index(self._format()) + 1) % len(self.formats)]
        self._set_suffix(self.suffixes[following])

    def action_cancel(self) -> None:
        self.dismiss(None)

    @on(Input.Submitted)
    def _submitted(self) -> None:
        self.action_write()

    def action_write(self) -> None:
        path = self._path()
        if path.exists():
            self.app.push_screen(
                ConfirmScreen("Overwrite?", f"{display_path(path)} exists. Replace it?"),
                lambda yes: (
                    self._write(path, force=True)
                    if yes
                    else self._status("not written: the existing file is kept", error=True)
                ),
            )
            return
        self._write(path, force=False)

    def _write(self, path: Path, *, force: bool) -> None:
        try:
            written = write_result(
                path,
                self.result,
                self.drives,
                self.config,
                force=force,
                node=self._node(),
                sections=self.sections,
            )
        except ExportError as exc:
            self._status(str(exc), error=True)
            return
        self.notify(f"wrote {display_path(written)}", title="Exported")
        self.dismiss(written)

    def _status(self, text: str, *, error: bool = False) -> None:
        status = self.query_one("#export-status", Static)
        status.update(text)
        status.set_class(error, "-error")
