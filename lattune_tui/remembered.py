"""Choices the app keeps across restarts (the last export's format), in a small JSON file.

Beside the recent list, in the same state directory (:func:`.recent.state_dir`), and
state like it: an unreadable or unwritable file is ignored, and a value of the wrong
type reads as not chosen.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from lattune_core.atomic import atomic_write

from .recent import state_dir

FILE_NAME = "choices.json"


class Remembered:
    """Named string choices, each the last one made."""

    def __init__(self, directory: Path | None = None) -> None:
        self.path = (directory or state_dir()) / FILE_NAME

    def _load(self) -> dict[str, str]:
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        if not isinstance(data, dict):
            return {}
        return {k: v for k, v in data.items() if isinstance(v, str)}

    def get(self, name: str, default: str) -> str:
        return self._load().get(name, default)

    def set(self, name: str, value: str) -> None:
        """Keep ``value`` as the choice ``name`` (kept or not: it is never worth an error)."""
        text = json.dumps({**self._load(), name: value}, indent=2) + "\n"
        with contextlib.suppress(OSError):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(self.path, lambda stream: stream.write(text.encode()))
