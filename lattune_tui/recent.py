"""The recently opened drive logs, kept in a small JSON file so the open screen can offer them.

The file lives in ``$LATTUNE_STATE_DIR`` (for tests), else ``$XDG_STATE_HOME/lattune``,
else ``~/.local/state/lattune``. It is state, not configuration: an unreadable or
unwritable file is ignored rather than stopping the app.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from lattune_core.atomic import atomic_write

FILE_NAME = "recent.json"
LIMIT = 10


def state_dir() -> Path:
    """Where the app keeps its state, following the XDG base directory rules."""
    override = os.environ.get("LATTUNE_STATE_DIR")
    if override:
        return Path(override)
    xdg = os.environ.get("XDG_STATE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".local" / "state"
    return base / "lattune"


class RecentFiles:
    """Most recent first, at most :data:`LIMIT`, absolute paths."""

    def __init__(self, directory: Path | None = None) -> None:
        self.path = (directory or state_dir()) / FILE_NAME

    def load(self) -> list[Path]:
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return []
        if not isinstance(data, dict) or not isinstance(data.get("recent"), list):
            return []
        return [Path(item) for item in data["recent"] if isinstance(item, str)][:LIMIT]

    def add(self, path: Path) -> list[Path]:
        """Put ``path`` first and save; returns the new list (saved or not)."""
        path = path.expanduser().resolve()
        entries = [path, *(p for p in self.load() if p != path)][:LIMIT]
        text = json.dumps({"recent": [str(p) for p in entries]}, indent=2) + "\n"
        with contextlib.suppress(OSError):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(self.path, lambda stream: stream.write(text.encode()))
        return entries
