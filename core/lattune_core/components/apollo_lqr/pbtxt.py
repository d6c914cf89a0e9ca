"""Apollo's control and vehicle confs (protobuf text): read into Apollo's messages, written back.

Apollo's control module loads ``control_conf.pb.txt`` (a ControlConf, the lateral LQR's
settings in its ``lat_controller_conf``) and the vehicle from ``vehicle_param.pb.txt``
(a VehicleConfig's ``vehicle_param``). :func:`read_control_conf` and
:func:`read_vehicle_param` parse them with protobuf's ``text_format`` into the messages
generated from Apollo's own ``.proto`` files (either file may also hold the inner
message alone), and refuse a file Apollo would refuse, or one without the lateral
section, in one :class:`ConfigError` line naming the file and line.

:func:`write_control_conf` goes the other way on the text itself, not through the
message: protobuf would print the fields in field-number order and drop the comments,
while the file Apollo loads should stay the user's file. Every token of the template is
kept where it is; only the value tokens of the named fields change (``# lattune: was
OLD`` at the end of the line), a named singular field the template leaves unset is added
at the end of its section, and the provenance goes first as ``#`` lines. A template
written back with nothing changed is the template, byte for byte, after the provenance.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from google.protobuf import text_format
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message

from ...atomic import atomic_write
from ...errors import ConfigError
from ...io.apollo.proto.modules.common_msgs.config_msgs import vehicle_config_pb2
from ...io.apollo.proto.modules.control.proto import control_conf_pb2, lat_controller_conf_pb2

ControlConf = control_conf_pb2.ControlConf
LatControllerConf = lat_controller_conf_pb2.LatControllerConf
VehicleConfig = vehicle_config_pb2.VehicleConfig
VehicleParam = vehicle_config_pb2.VehicleParam
LATERAL = "lat_controller_conf"
VEHICLE = "vehicle_param"


class ConfFileError(ConfigError):
    """An Apollo conf file lattune cannot use; the message names the file and the line."""


# --------------------------------------------------------------------------- reading


def read_control_conf(path: str | os.PathLike[str]) -> Any:
    """The ControlConf in ``path``, or the LatControllerConf when the file is that section alone.

    A ControlConf without ``lat_controller_conf`` is refused: Apollo's lateral controller
    would run on defaults of 0.
    """
    conf = _parse_either(path, ControlConf, LatControllerConf)
    if isinstance(conf, ControlConf) and not conf.HasField(LATERAL):
        raise ConfFileError(
            f"{path}: no {LATERAL} section: the file is a ControlConf without Apollo's lateral "
            f"controller's settings; give the control_conf.pb.txt that has it, or that section "
            "alone"
        )
    return conf


def lateral_conf(conf: Message) -> Any:
    """The LatControllerConf of a ControlConf, or the message itself if it is one."""
    return conf.lat_controller_conf if isinstance(conf, ControlConf) else conf  # type: ignore[attr-defined]


def read_vehicle_param(path: str | os.PathLike[str]) -> Any:
    """The VehicleParam in ``path``: a VehicleConfig's ``vehicle_param`` (Apollo's
    ``vehicle_param.pb.txt``), or its fields alone."""
    conf = _parse_either(path, VehicleConfig, VehicleParam)
    if isinstance(conf, VehicleConfig):
        if not conf.HasField(VEHICLE):
            raise ConfFileError(f"{path}: no {VEHICLE} section: the file is no vehicle_param")
        return conf.vehicle_param
    return conf


def _text(path: str | os.PathLike[str]) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise ConfFileError(f"{path}: cannot read it: {reason}") from None


def _parse_either(path: str | os.PathLike[str], whole: type, part: type) -> Any:
    return _parse_text(_text(path), str(path), whole, part)


def _parse_text(text: str, source: str, whole: type, part: type) -> Any:
    """``text`` as the ``whole`` message, else as the ``part`` alone; if neither, the error of
    the parse that got farther (the file is most likely that one, wrong where it stopped)."""
    if not text.strip():
        raise ConfFileError(f"{source}: the file is empty")
    errors = []
    for kind in (whole, part):
        try:
            return text_format.Parse(text, kind())
        except text_format.ParseError as error:
            errors.append((error.GetLine() or 0, kind, error))
    line, kind, error = max(errors, key=lambda e: e[0])
    detail = re.sub(r"^\d+:\d+ : ", "", str(error))
    detail = re.sub(r"^'.*?': ", "", detail)  # the line itself, given below
    lines = text.splitlines()
    shown = lines[line - 1].strip() if 0 < line <= len(lines) else ""
    raise ConfFileError(
        f"{source}: line {line} ({shown!r}): {detail.rstrip('.')} "
        f"(read as Apollo's {kind.DESCRIPTOR.full_name})"
    )


# --------------------------------------------------------------------------- the text's layout

_TOKEN = re.compile(
    r"""(?P<space>\s+)
      |(?P<comment>\#[^\n]*)
      |(?P<string>"(?:[^"\\\n]|\\.)*"|'(?:[^'\\\n]|\\.)*')
      |(?P<punct>[{}<>\[\]:,;])
      |(?P<word>[^\s{}<>\[\]:,;#"']+)""",
    re.VERBOSE,
)
_CLOSE = {"{": "}", "<": ">"}
Path_ = tuple[tuple[str, int], ...]  # (field, occurrence) from the top, e.g. scheduler #2


@dataclass(frozen=True)
class _Token:
    kind: str
    text: str
    start: int
    end: int


@dataclass
class _Block:
    """A message in the text: where its last field ends and the indentation of its fields."""

    end: int
    indent: str


class _Layout:
    """Where each scalar value and each message block of a protobuf text sits.

    Values are keyed by their path of (field, occurrence) pairs, so the third
    ``scheduler`` block of ``lat_err_gain_scheduler`` is (…, ("scheduler", 2)) whether
    the text writes the blocks one after the other or in a ``[…]`` list.
    """

    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = [
            _Token(m.lastgroup or "", m.group(), m.start(), m.end())
            for m in _TOKEN.finditer(text)
            if m.lastgroup not in ("space", "comment")
        ]
        self.values: dict[Path_, _Token] = {}
        self.counts: dict[tuple[Path_, str], int] = {}
        self.blocks: dict[Path_, _Block] = {}
        self._at = 0
        self._message((), None, 0, "")

    def _peek(self) -> _Token | None:
        return self.tokens[self._at] if self._at < len(self.tokens) else None

    def _next(self) -> _Token:
        token = self._peek()
        if token is None:
            raise ConfFileError("the text ends inside a message")
        self._at += 1
        return token

    def _indent(self, at: int) -> str | None:
        start = self.text.rfind("\n", 0, at) + 1
        head = self.text[start:at]
        return head if not head.strip() else None

    def _line_indent(self, at: int) -> str:
        start = self.text.rfind("\n", 0, at) + 1
        line = self.text[start:at]
        return line[: len(line) - len(line.lstrip())]

    def _message(self, path: Path_, close: str | None, end: int, outer: str) -> None:
        indent: str | None = None
        while (token := self._peek()) is not None and token.text != close:
            name = self._next()
            if indent is None:
                indent = self._indent(name.start)
            if self._peek() is not None and self._peek().text == ":":  # type: ignore[union-attr]
                self._next()
            end = self._value(path, name.text)
            if self._peek() is not None and self._peek().text in ",;":  # type: ignore[union-attr]
                end = self._next().end
        if close is not None:
            self._next()
        self.blocks[path] = _Block(end, indent if indent is not None else outer + "  ")

    def _value(self, path: Path_, name: str) -> int:
        """Read one value (or a ``[…]`` list of them) of field ``name``; where it ends."""
        token = self._next()
        if token.text == "[":
            while self._peek() is not None and self._peek().text != "]":  # type: ignore[union-attr]
                self._one(path, name, self._next())
                if self._peek() is not None and self._peek().text == ",":  # type: ignore[union-attr]
                    self._next()
            return self._next().end
        return self._one(path, name, token)

    def _one(self, path: Path_, name: str, token: _Token) -> int:
        k = self.counts.get((path, name), 0)
        self.counts[(path, name)] = k + 1
        here = (*path, (name, k))
        if token.text in _CLOSE:
            self._message(here, _CLOSE[token.text], token.end, self._line_indent(token.start))
            return self.tokens[self._at - 1].end
        while (more := self._peek()) is not None and token.kind == more.kind == "string":
            token = _Token("string", self.text[token.start : more.end], token.start, more.end)
            self._next()
        self.values[here] = token
        return token.end


# --------------------------------------------------------------------------- writing


@dataclass(frozen=True)
class _Step:
    field: FieldDescriptor
    index: int | None


_STEP = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def _steps(name: str) -> list[_Step]:
    """``lat_err_gain_scheduler.scheduler[2].ratio`` as fields of LatControllerConf, checked."""
    steps: list[_Step] = []
    descriptor: Descriptor | None = LatControllerConf.DESCRIPTOR
    parts = name.split(".")
    for k, part in enumerate(parts):
        match = _STEP.match(part)
        if descriptor is None or match is None:
            raise ConfigError(f"{name}: not a field path of {LATERAL} (field.sub[index].field)")
        field = descriptor.fields_by_name.get(match.group(1))
        if field is None:
            raise ConfigError(f"{name}: {LATERAL} has no field {match.group(1)!r} here")
        repeated = field.label == FieldDescriptor.LABEL_REPEATED
        index = int(match.group(2)) if match.group(2) is not None else None
        if index is not None and not repeated:
            raise ConfigError(f"{name}: {field.name} is not repeated, so takes no [index]")
        last = k == len(parts) - 1
        is_message = field.type == FieldDescriptor.TYPE_MESSAGE
        if last == is_message:
            what = "a message: name a number inside it" if is_message else "no message"
            raise ConfigError(f"{name}: {field.name} is {what}")
        if repeated and index is None and not last:
            raise ConfigError(f"{name}: {field.name} is repeated: say which, {field.name}[k]")
        steps.append(_Step(field, index))
        descriptor = field.message_type
    return steps


_NUMBER_TYPES = {
    FieldDescriptor.TYPE_DOUBLE: "a number",
    FieldDescriptor.TYPE_FLOAT: "a number",
    FieldDescriptor.TYPE_INT32: "an integer",
    FieldDescriptor.TYPE_INT64: "an integer",
    FieldDescriptor.TYPE_UINT32: "an integer ≥ 0",
    FieldDescriptor.TYPE_UINT64: "an integer ≥ 0",
    FieldDescriptor.TYPE_BOOL: "true or false",
}


def _formatted(name: str, field: FieldDescriptor, value: Any) -> str:
    """``value`` as the text of ``field``'s type, or a refusal naming what it takes."""
    takes = _NUMBER_TYPES.get(field.type)
    if takes is None:
        raise ConfigError(f"{name}: {field.name} is no number or bool field; lattune sets none")
    if field.type == FieldDescriptor.TYPE_BOOL:
        if isinstance(value, bool):
            return "true" if value else "false"
    elif isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        if takes == "a number":
            return repr(float(value))
        if float(value).is_integer() and (value >= 0 or "≥ 0" not in takes):
            return str(int(value))
    raise ConfigError(f"{name}: {field.name} takes {takes}, not {value!r}")


def _old_value(token: _Token) -> Any:
    text = token.text.lower()
    if text in ("true", "t", "false", "f"):
        return text in ("true", "t")
    try:
        return float(text[:-1] if text.endswith("f") and not text.startswith("0x") else text)
    except ValueError:
        return token.text


@dataclass(frozen=True)
class _Edit:
    start: int
    end: int
    text: str
    note: str  # "was OLD" at the end of the line, or "" for a field added


def control_conf_text(
    template: str,
    values: Mapping[str, float | int | bool | Sequence[float]],
    provenance: Mapping[str, str] | Sequence[str] | None = None,
    source: str = "<text>",
) -> str:
    """The conf ``template`` (a ControlConf or its ``lat_controller_conf`` alone) with ``values``.

    ``values`` maps field paths inside ``lat_controller_conf`` (``matrix_q[0]``, ``cf``,
    ``lat_err_gain_scheduler.scheduler[2].ratio``; ``matrix_q`` with a list sets every
    entry) to new values of the field's type; ``provenance`` goes first, as ``# key: value``
    lines (a mapping) or one ``#`` line each (a sequence). Everything else is the template's text.
    """
    conf = _parse_template(template, source)
    whole = {n for n, v in values.items() if isinstance(v, Sequence) and not isinstance(v, str)}
    for name in values:
        if name not in whole and re.sub(r"\[\d+\]$", "", name) in whole:
            raise ConfigError(f"{name}: named twice, also in the list given for the whole field")
    layout = _Layout(template)
    prefix: Path_ = ((LATERAL, 0),) if isinstance(conf, ControlConf) else ()
    edits: list[_Edit] = []
    for name, value in values.items():
        edits += _edits(layout, prefix, name, value, source)
    notes: dict[int, list[str]] = {}
    for edit in edits:
        if edit.note:
            notes.setdefault(_line_end(template, edit.start), []).append(edit.note)
    changes = [(e.start, 1, e.end, e.text) for e in edits]  # an added field after a note
    for end, said in notes.items():
        line = template[template.rfind("\n", 0, end) + 1 : end]
        note = "lattune: " + "; ".join(said)
        changes.append((end, 0, end, f" ({note})" if _has_comment(line) else f"  # {note}"))
    text = template
    for start, _, end, new in sorted(changes, reverse=True):
        text = text[:start] + new + text[end:]
    lines = (
        [f"{key}: {v}" for key, v in provenance.items()]
        if isinstance(provenance, Mapping)
        else list(provenance or ())
    )
    header = "".join(f"# {' '.join(str(line).split())}\n" for line in lines)
    return header + text


def _parse_template(template: str, source: str) -> Any:
    conf = _parse_text(template, source, ControlConf, LatControllerConf)
    if isinstance(conf, ControlConf) and not conf.HasField(LATERAL):
        raise ConfFileError(f"{source}: no {LATERAL} section to write the values into")
    return conf


def _line_end(text: str, at: int) -> int:
    end = text.find("\n", at)
    return len(text) if end < 0 else end


def _has_comment(line: str) -> bool:
    return any(m.lastgroup == "comment" for m in _TOKEN.finditer(line))


def _edits(layout: _Layout, prefix: Path_, name: str, value: Any, source: str) -> Iterator[_Edit]:
    steps = _steps(name)
    *outer, last = steps
    parent: Path_ = (*prefix, *((s.field.name, s.index or 0) for s in outer))
    field = last.field
    count = layout.counts.get((parent, field.name), 0)
    if field.label == FieldDescriptor.LABEL_REPEATED:
        if last.index is None:
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise ConfigError(f"{name}: repeated: give a list, or one entry as {name}[k]")
            if len(value) != count:
                raise ConfigError(
                    f"{name}: {source} has {count} entries, {len(value)} given: a conf's "
                    f"{field.name} keeps its length"
                )
            for k, entry in enumerate(value):
                yield from _edits(layout, prefix, f"{name}[{k}]", entry, source)
            return
        if last.index >= count:
            raise ConfigError(
                f"{name}: {source} has {count} {field.name} entr{'y' if count == 1 else 'ies'}"
                + (f" here, [0] to [{count - 1}]" if count else "")
            )
    text = _formatted(name, field, value)
    token = layout.values.get((*parent, (field.name, last.index or 0)))
    if token is not None:
        if _old_value(token) != _old_value(_Token("word", text, 0, 0)):
            yield _Edit(token.start, token.end, text, f"was {token.text}")
        return
    block = layout.blocks.get(parent)
    if block is None:
        section = ".".join(f"{n}[{k}]" for n, k in parent[len(prefix) :]) or LATERAL
        raise ConfigError(f"{name}: {source} has no {section} to set {field.name} in")
    yield _Edit(block.end, block.end, f"\n{block.indent}{field.name}: {text}", "")


def write_control_conf(
    target: str | os.PathLike[str],
    template_path: str | os.PathLike[str],
    values: Mapping[str, float | int | bool | Sequence[float]],
    provenance: Mapping[str, str],
    *,
    overwrite: bool = False,
) -> Path:
    """Write :func:`control_conf_text` of the conf at ``template_path`` to ``target``.

    Atomically, and never over an existing file unless ``overwrite``; on any refusal
    (a bad template, a value of the wrong type, an unknown field) nothing is written.
    """
    text = control_conf_text(_text(template_path), values, provenance, str(template_path))
    try:
        atomic_write(target, lambda stream: stream.write(text.encode("utf-8")), overwrite=overwrite)
    except FileExistsError:
        raise ConfFileError(f"{target}: exists already; choose another name or overwrite") from None
    except OSError as exc:
        raise ConfFileError(f"{target}: cannot write: {exc.strerror or exc}") from None
    return Path(target)
