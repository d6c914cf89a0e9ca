"""Which recordings are the paper planner's kind: drives in lattune's own layout.

A drive written in that layout (:mod:`lattune_core.io.lattune_layout`) is the planner's
own record, d, θ and κ along the reference, with no importer's metadata; a drive imported
from another stack's recording is that stack's component's to match.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...drive import DriveLog


def matches(drives: Sequence[DriveLog]) -> str | None:
    """The reason when every drive is in lattune's own layout, else None."""
    if all("importer" not in d.metadata for d in drives):
        return "the drive is in lattune's own layout"
    return None
