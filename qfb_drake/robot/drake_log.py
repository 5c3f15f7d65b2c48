"""Drake's Python logger (``logging.getLogger("drake")``, which pydrake feeds from C++) at a
level for one block, and as it was after it; pydrake syncs its C++ threshold to the level."""

from __future__ import annotations

import contextlib
import logging


@contextlib.contextmanager
def drake_log_level(level: int):
    """Drake's logger at ``level`` inside the block (a process-wide setting: nothing else
    should log through Drake meanwhile), its own level restored after."""
    logger = logging.getLogger("drake")
    before = logger.level
    logger.setLevel(level)
    try:
        yield logger
    finally:
        logger.setLevel(before)
