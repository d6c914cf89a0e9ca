"""The command's exit codes, output formats and usage error, apart from the batch runner.

A module of its own so that ``lattune-tui --version`` and a mistyped option are answered
without loading the engine and the log readers that :mod:`.batch` imports.
"""

from __future__ import annotations

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
OUTPUT_FORMATS = ("table", "json")  # what stdout gets: tables and words, or the document


class BatchError(Exception):
    """Bad input or usage: reported as one line, exit code 2, nothing written."""
