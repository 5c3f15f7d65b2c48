"""Drake's Python logger (``logging.getLogger("drake")``, which pydrake feeds from C++): a level
for one block (:func:`drake_log_level`), and the warnings of one model load collected instead of
printed (:func:`collected_drake_warnings`), safe when loads overlap in several threads."""

from __future__ import annotations

import contextlib
import logging
import threading


@contextlib.contextmanager
def drake_log_level(level: int):
    """Drake's logger at ``level`` inside the block (a process-wide setting; pydrake syncs its
    C++ threshold to it), its own level restored after: for a single-threaded script (an
    experiment). Not for blocks that overlap in threads, nor in the library:
    :func:`collected_drake_warnings` is."""
    logger = logging.getLogger("drake")
    before = logger.level
    logger.setLevel(level)
    try:
        yield logger
    finally:
        logger.setLevel(before)


class _Collectors(logging.Filter):
    """One filter on Drake's logger for every load in progress: a record logged in a thread that
    is collecting goes to that thread's list (WARNING and above) and no further; records of other
    threads pass. While any load collects, the logger is held at WARNING or below (so the
    warnings are emitted even where the user silenced Drake), and the user's level comes back
    when the last one ends."""

    def __init__(self):
        super().__init__()
        self.lock = threading.Lock()
        self.sinks: dict[int, list[str]] = {}
        self.saved_level: int | None = None

    def filter(self, record) -> bool:
        sink = self.sinks.get(threading.get_ident())
        if sink is None:
            return True
        if record.levelno >= logging.WARNING:
            sink.append(record.getMessage())
        return False

    def enter(self) -> list[str]:
        logger, messages = logging.getLogger("drake"), []
        with self.lock:
            if not self.sinks:
                self.saved_level = logger.level
                logger.addFilter(self)
                if logger.getEffectiveLevel() > logging.WARNING:
                    logger.setLevel(logging.WARNING)
            self.sinks[threading.get_ident()] = messages
        return messages

    def leave(self) -> None:
        logger = logging.getLogger("drake")
        with self.lock:
            del self.sinks[threading.get_ident()]
            if not self.sinks:
                logger.removeFilter(self)
                if logger.level != self.saved_level:
                    logger.setLevel(self.saved_level)


_COLLECTORS = _Collectors()


@contextlib.contextmanager
def collected_drake_warnings():
    """The list that receives the messages of Drake's warnings logged by this thread inside the
    block (parser warnings of a model load); none of them reaches a handler."""
    messages = _COLLECTORS.enter()
    try:
        yield messages
    finally:
        _COLLECTORS.leave()
