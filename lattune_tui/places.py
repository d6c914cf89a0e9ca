"""Where a file the user writes goes by default: a folder of the user's, never lattune's own.

The first export and the saved config once defaulted to the log's folder and the working
directory; run from a fresh clone, as the README's commands are, those are the repository's
own ``sample_logs/`` and the repository itself, where a user's file has no place. So each
candidate is taken only if it is not lattune's own (the top of its clone or installation,
its sample logs, its packages), and the home directory comes last. A folder of the user's
inside a clone (``~/lattune/my_logs``) is the user's.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import lattune_core
import lattune_tui

_APP = Path(lattune_tui.__file__).resolve().parent
_ENGINE = Path(lattune_core.__file__).resolve().parent
ROOT = _APP.parent  # the clone, or site-packages
OWN = (ROOT / "sample_logs", _APP, _ENGINE, _ENGINE.parent)  # the last: core/ of a clone


def is_own(folder: Path) -> bool:
    """Whether ``folder`` is lattune's own: its clone's (or installation's) top, sample logs
    or packages."""
    folder = folder.resolve()
    return folder == ROOT or any(folder.is_relative_to(own) for own in OWN if own != ROOT)


def user_folder(candidates: Iterable[Path | None]) -> Path:
    """The first candidate that is not lattune's own, else the home directory."""
    for folder in candidates:
        if folder is not None and not is_own(folder):
            return folder
    return Path.home()
