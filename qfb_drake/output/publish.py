"""An output folder claimed for a run: checked first, locked, written through a staging folder.

A run's results are several files (logs, record, figure, replay, report page) and must never be
seen half-written or mixed with another run's. :class:`OutputFolder` gives that:

* **Checked before the run.** Claiming the folder makes it (parents too) and creates its lock
  file and a staging folder inside it, so ``--out`` on a file, under a file, on a read-only
  mount or without permission is an :class:`OutputError` naming the folder before anything
  is simulated.
* **One run at a time.** The claim holds ``fcntl.flock`` on ``<folder>/.qfb.lock`` until it
  is released; a second run into the same folder is refused at once. The kernel drops the lock
  when its process dies, so a killed run never blocks the next one.
* **Staged, then published.** Every file is written into ``<folder>/.qfb-stage-*`` (the same
  file system, so a rename is atomic). :meth:`OutputFolder.publish` syncs the staged files to
  disk, removes the folder's old record and the old files of the same run that this run does
  not rewrite (a stale ``run_replay.html`` after ``--no-replay``), renames the new files into
  place and the new record last. A crash, a full disk or an interrupt before the publication
  leaves the folder as it was (the staging folder is removed, or removed by the next claim); a
  crash among the final renames leaves no record, never a record beside files it does not
  describe. The record lists every other file with its size and SHA-256
  (:func:`qfb_drake.output.files.record_files`), so a result can be checked.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
from pathlib import Path
from typing import Self

LOCK_NAME = ".qfb.lock"
STAGE_PREFIX = ".qfb-stage-"


class OutputError(OSError):
    """The results cannot be written where asked (the message names the folder)."""


def _reason(error: OSError) -> str:
    return error.strerror or str(error)


def lock_file(path, create: bool = True) -> int | None:
    """An exclusive ``fcntl.flock`` on the file ``path`` (made when ``create``): its descriptor,
    or None when another open file holds the lock. The kernel drops it when the descriptor is
    closed or its process dies. OSError if the file cannot be opened."""
    fd = os.open(path, os.O_RDWR | os.O_CLOEXEC | (os.O_CREAT if create else 0), 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def _fsync(path: Path, flags: int = os.O_RDONLY) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class OutputFolder:
    """``folder`` claimed for one run or several in turn (module docstring). A context manager:
    leaving it removes the staging folder and releases the lock."""

    def __init__(self, folder):
        self.path = Path(folder)
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"output folder {self.path} is a file, not a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._lock = lock_file(self.path / LOCK_NAME)
        except OSError as e:
            raise OutputError(f"output folder {self.path} cannot be written: {_reason(e)}") from None
        if self._lock is None:
            raise OutputError(f"output folder {self.path} is in use by another run (it holds "
                              f"{self.path / LOCK_NAME}); wait for it to end or choose another folder")
        for stale in self.path.glob(STAGE_PREFIX + "*"):  # left by a killed run: no live one holds the lock
            shutil.rmtree(stale, ignore_errors=True)
        try:
            self.stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=self.path))
        except OSError as e:
            self.close()
            raise OutputError(f"output folder {self.path} cannot be written: {_reason(e)}") from None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Remove the staging folder (what was not published) and release the lock."""
        if getattr(self, "stage", None) is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
            self.stage = None
        if self._lock is not None:
            os.close(self._lock)  # releases the flock
            self._lock = None

    def publish(self, names: list[str], record: str, owned=()) -> dict[str, Path]:
        """Move the staged files ``names`` into the folder, ``record`` (one of them) last, after
        removing the folder's old ``record`` and its files in ``owned`` that ``names`` does not
        replace. Returns the published paths by name."""
        if record not in names:
            raise ValueError(f"the record {record} is not among the staged files {names}")
        for name in names:
            _fsync(self.stage / name)
        (self.path / record).unlink(missing_ok=True)
        for name in set(owned) - set(names):
            (self.path / name).unlink(missing_ok=True)
        for name in names:
            if name != record:
                os.replace(self.stage / name, self.path / name)
        os.replace(self.stage / record, self.path / record)
        _fsync(self.path)
        return {name: self.path / name for name in names}
