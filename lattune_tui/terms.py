"""The engine's refusals name their fix in the command line's words; the app says its own.

A log too big for the loader's limits is refused with "raise the limit with
--max-record-mb MB, or max_record_mb under [import] in the config": in the app, where no
option is typed, the way there is to start the app with that option (or with a config
that sets it) and open the log again.
"""

from __future__ import annotations

import re

_LIMIT = re.compile(
    r"raise the limit with (--max-[a-z-]+) MB, or (\w+) under \[import\] in the config"
)


def in_app_terms(message: str) -> str:
    """``message`` with the command line's fixes said as the app's user does them."""
    return _LIMIT.sub(
        r"raise the limit: start lattune-tui with \1 MB (or with a --config whose [import] "
        r"sets \2) and open the log again",
        message,
    )
