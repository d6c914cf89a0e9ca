"""Where a file the user writes goes by default: a folder of the user's, never lattune's own.

The first export and the saved config once defaulted to the log's folder and the working
directory; run from a fresh clone, as the README's commands are, those are the repository's
own ``sample_logs/`` and the repository itself, where a user's file has no place (and
where an installed app's sample logs lie in site-packages). So each candidate is taken
only outside lattune's own tree, and the home directory comes last.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import lattune_tui

# the folder holding lattune_tui: the repository of a clone, site-packages of an install
OWN_TREE = Path(lattune_tui.__file__).resolve().parents[1]


def is_own(folder: Path) -> bool:
    """Whether ``folder`` is inside lattune's own tree (its repository or installation)."""
    return folder.resolve().is_relative_to(OWN_TREE)


def user_folder(candidates: Iterable[Path | None]) -> Path:
    """The first candidate that is not lattune's own, else the home directory."""
    for folder in candidates:
        if folder is not None and not is_own(folder):
            return folder
    return Path.home()
