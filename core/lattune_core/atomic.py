"""Write a file so that readers see the old file or the complete new one, never half of it.

The bytes go to a temporary file in the target's directory, are flushed to disk,
and then take the target's name in one step: ``os.replace`` to overwrite, or
``os.link`` to refuse atomically when a file already has the name.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import IO


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[bytes]], None], *, overwrite: bool = True
) -> None:
    """Call ``write`` on a temporary file, then give it ``path``'s name.

    Raises FileExistsError when ``overwrite`` is false and ``path`` exists, and
    OSError (unwritable directory, full disk) with any earlier file left intact.
    """
    target = Path(path)
    temp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    # O_EXCL: never clobber someone else's file; mode 0o666 lets the umask decide as for open().
    fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        if overwrite:
            os.replace(temp, target)
        else:
            os.link(temp, target)
    finally:
        temp.unlink(missing_ok=True)
    _fsync_dir(target.parent)


def _fsync_dir(directory: Path) -> None:
    """Make the rename itself durable; not all platforms can open a directory."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)
