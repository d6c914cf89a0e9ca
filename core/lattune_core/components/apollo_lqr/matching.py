"""Which recordings are Apollo's: drives imported from a Cyber RT record."""

from __future__ import annotations

from collections.abc import Sequence

from ...drive import DriveLog

APOLLO_IMPORTER = "lattune_core.io.apollo.record"


def matches(drives: Sequence[DriveLog]) -> str | None:
    """The reason when every drive comes from an Apollo record, else None."""
    if all(d.metadata.get("importer") == APOLLO_IMPORTER for d in drives):
        return "the drive is an Apollo record"
    return None
