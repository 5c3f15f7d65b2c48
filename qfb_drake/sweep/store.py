r"""The sweep store: one SQLite file (standard library), one row per run, nothing lost.

* **Atomic.** WAL journal mode and one transaction per finished run: a process killed at any
  instant (SIGKILL included, in the middle of a commit included) leaves the file with every
  committed run and none of the interrupted one; SQLite rolls the torn transaction back when the
  file is next opened. ``synchronous = NORMAL``: in WAL mode a commit survives the death of the
  process; only an operating-system crash or power loss may lose the last commits (never
  corrupt the file), and a resumed sweep simply redoes them.
* **No duplicates.** The run index is the primary key. A run recorded as ``done`` is never
  written again; a ``failed`` one (its task raised, or Dask gave up on it) is replaced when it
  is redone.
* **One spec, one model, one code per store.** The ``meta`` table holds the spec (as JSON),
  its hash (:meth:`SweepSpec.digest`) and its identity (:func:`qfb_drake.sweep.identity.identity`:
  the versions, the code's hash, the model files' hashes); opening the store with a different
  spec, or after a model file or the code changed, raises ValueError naming what changed.
  ``draws`` may grow (the new runs are appended).
* **One writer.** Only the sweep's client process writes; workers return records. An open
  :class:`Store` holds ``fcntl.flock`` on ``<store>.lock``: a second ``qfb sweep run`` on a store
  in use is refused (never runs anything twice), and the kernel drops the lock when its process
  dies, so a killed writer never blocks the next.
* **Refused, not repaired.** A file that is not a sweep store (another SQLite database, any
  other file, a damaged store) is refused with ValueError naming it, and left untouched.
* **Bounded.** The runs not yet done are read block by block (:meth:`Store.pending`), never
  all at once: a store of 10⁷ runs plans in constant memory.

Columns: ``idx`` (primary key), ``case_index``, ``draw``, ``status`` (``done``/``failed``),
``error`` (why a run failed), the varied values (:meth:`SweepSpec.varied_values`), ``completed``
and ``message`` (the simulation's), ``health_status`` and ``health`` (the run's
``qfb_drake.run.health.RunHealth``: its ``status`` and the JSON of its ``to_dict()``, from either
executor: the batch stepper's equals the diagram's), the metrics (:data:`qfb_drake.sweep.metrics.METRICS`),
``wall_s`` and ``executor``. SQLite stores NaN as NULL; :func:`read_columns` gives NaN back for
REAL columns.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import socket
import sqlite3
import time
from pathlib import Path

import numpy as np

from qfb_drake.output.publish import lock_file
from qfb_drake.sweep.identity import changes, identity
from qfb_drake.sweep.metrics import METRICS
from qfb_drake.sweep.spec import INITIAL_ERROR_COLUMNS, SweepSpec, column_name, from_dict

#: Test hook: seconds to sleep inside each run's transaction, after the insert and before the
#: commit (so that a test's SIGKILL can land in the middle of a commit).
COMMIT_SLEEP_ENV = "QFB_SWEEP_COMMIT_SLEEP"

_FIXED_HEAD = (("idx", "INTEGER PRIMARY KEY"), ("case_index", "INTEGER NOT NULL"),
               ("draw", "INTEGER NOT NULL"),
               ("status", "TEXT NOT NULL CHECK (status IN ('done', 'failed'))"), ("error", "TEXT"))
_METRIC_TYPES = {"converged": "INTEGER", "t_converge": "REAL", "total_rotation_deg": "REAL",
                 "final_angle_deg": "REAL", "switches": "INTEGER", "deta0": "REAL"}
_FIXED_TAIL = (("completed", "INTEGER"), ("message", "TEXT"), ("health_status", "TEXT"),
               ("health", "TEXT")) + tuple(
    (m, _METRIC_TYPES[m]) for m in METRICS) + (("wall_s", "REAL"), ("executor", "TEXT"))


def _sql_type(value) -> str:
    if isinstance(value, bool) or isinstance(value, (int, np.integer)):
        return "INTEGER"
    if isinstance(value, (float, np.floating)):
        return "REAL"
    return "TEXT"


def record_columns(spec: SweepSpec) -> list[tuple[str, str]]:
    """(name, SQL type) of every column of the spec's store, in order."""
    sample = spec.varied_values(0)
    varied = [(name, _sql_type(value)) for name, value in sample.items()]
    for d in spec.random:  # a choice between numbers and strings: store as the widest
        kinds = {_sql_type(v) for v in d.extremes()}
        if len(kinds) > 1:
            varied = [(n, "TEXT" if n == column_name(d.name) else t) for n, t in varied]
    return list(_FIXED_HEAD) + varied + list(_FIXED_TAIL)


def _plain(value):
    """A value as SQLite stores it: bools as 0/1, lists/dicts as JSON, NaN as NULL."""
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return None if math.isnan(value) else value
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, sort_keys=True)
    return value


class Store:
    """An open sweep store (module docstring). Use :func:`open_store`."""

    def __init__(self, path, spec: SweepSpec, connection: sqlite3.Connection, lock: int):
        self.path = Path(path)
        self.spec = spec
        self._db = connection
        self._lock = lock
        self.columns = [name for name, _ in record_columns(spec)]
        placeholders = ", ".join("?" for _ in self.columns)
        updates = ", ".join(f'"{c}" = excluded."{c}"' for c in self.columns if c != "idx")
        self._insert = (f"INSERT INTO runs ({', '.join(repr(c) for c in self.columns)}) VALUES ({placeholders}) "
                        f"ON CONFLICT (idx) DO UPDATE SET {updates} WHERE runs.status != 'done'")
        self._sleep = float(os.environ.get(COMMIT_SLEEP_ENV, "0") or 0)

    def close(self) -> None:
        self._db.close()
        os.close(self._lock)  # releases the writer's flock

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def pending_count(self) -> int:
        """How many planned runs are not done (never run, or failed)."""
        (done,) = self._db.execute("SELECT COUNT(*) FROM runs WHERE status = 'done' AND idx < ?",
                                   (self.spec.n_runs,)).fetchone()
        return self.spec.n_runs - done

    def pending(self, block: int = 1 << 16):
        """The planned runs not done, in index order, as an iterator that reads the store one
        ``block`` of indices at a time (memory bounded by the block, not by the sweep)."""
        for start in range(0, self.spec.n_runs, block):
            stop = min(start + block, self.spec.n_runs)
            done = {row[0] for row in self._db.execute(
                "SELECT idx FROM runs WHERE status = 'done' AND idx >= ? AND idx < ?", (start, stop))}
            yield from (i for i in range(start, stop) if i not in done)

    def write(self, record: dict, running: int | None = None) -> None:
        """Record one finished run in its own transaction (a done run is never overwritten).
        ``running``: how many runs the writer still has in flight (for :func:`status`)."""
        values = [_plain(record.get(c)) for c in self.columns]
        with _transaction(self._db):
            self._db.execute(self._insert, values)
            if running is not None:
                self._db.execute("INSERT OR REPLACE INTO meta VALUES ('writer', ?)",
                                 (json.dumps(_writer(running)),))
            if self._sleep:
                print(f"commit-begin {record['idx']}", flush=True)
                time.sleep(self._sleep)
        if self._sleep:
            print(f"commit-end {record['idx']}", flush=True)

    def finish(self) -> None:
        """Mark the writer as gone (nothing running)."""
        with _transaction(self._db):
            self._db.execute("DELETE FROM meta WHERE key = 'writer'")


@contextlib.contextmanager
def _transaction(db: sqlite3.Connection):
    """BEGIN IMMEDIATE ... COMMIT (ROLLBACK on an exception): all or nothing."""
    db.execute("BEGIN IMMEDIATE")
    try:
        yield
    except BaseException:
        db.execute("ROLLBACK")
        raise
    db.execute("COMMIT")


def _writer(running: int) -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(), "running": running, "time": time.time()}


def _connect(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, timeout=30.0, isolation_level=None)  # transactions explicit
    db.execute("PRAGMA journal_mode = WAL")
    db.execute("PRAGMA synchronous = NORMAL")
    return db


SCHEMA = "2"  # 2: the identity (model files, code) is kept and checked


def _writer_lock(path: Path, create: bool = True) -> int | None:
    """Take ``<store>.lock`` for this process (module docstring); ValueError if another process
    holds it. ``create=False``: None when there is no lock file (so no writer)."""
    lock = Path(f"{path}.lock")
    try:
        fd = lock_file(lock, create)
    except FileNotFoundError:
        if not create:
            return None
        raise ValueError(f"sweep store {path}: its folder does not exist") from None
    except OSError as e:
        raise ValueError(f"sweep store {path}: cannot create its lock file {lock}: {e.strerror or e}") from None
    if fd is None:
        try:
            writer = json.loads(_read_meta(path).get("writer") or "{}")
        except ValueError:  # the other writer is creating the store
            writer = {}
        who = " (pid {pid} on {host})".format(**writer) if "pid" in writer else ""
        raise ValueError(f"sweep store {path} is in use by another `qfb sweep run`{who}; a store has one "
                         "writer at a time: wait for it to end (`qfb sweep status` shows its progress)")
    return fd


def _read_meta(path: Path) -> dict:
    """The store's meta table, read only; ValueError if ``path`` is not a sweep store."""
    if not path.exists():
        raise ValueError(f"sweep store {path} does not exist")
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=30.0)
        try:
            meta = dict(db.execute("SELECT key, value FROM meta"))
        finally:
            db.close()
    except sqlite3.DatabaseError as e:
        raise ValueError(f"{path} is not a sweep store, or is damaged: {e}") from None
    if not {"digest", "spec", "draws"} <= set(meta):
        raise ValueError(f"{path} is not a sweep store: its meta table lacks the spec")
    return meta


def open_store(path, spec: SweepSpec) -> Store:
    """Open (or create) the store at ``path`` for ``spec`` as its one writer (module docstring);
    ValueError if it is in use, holds another spec or identity, or is not a sweep store."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"sweep store {path} is a folder, not a file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"sweep store {path}: cannot make its folder: {e.strerror or e}") from None
    if path.exists() and path.stat().st_size > 0:
        try:
            _read_meta(path)  # refuses another file before anything writes to it
        except ValueError:
            lock = _writer_lock(path, create=False)  # "in use" if another writer is creating it
            if lock is not None:
                os.close(lock)
            raise
    lock = _writer_lock(path)
    try:
        db = _connect(path)
    except sqlite3.DatabaseError as e:
        os.close(lock)
        raise ValueError(f"sweep store {path} cannot be opened: {e}") from None
    store = Store(path, spec, db, lock)
    try:
        with _transaction(db):
            _claim(db, path, spec)
    except sqlite3.DatabaseError as e:
        store.close()
        raise ValueError(f"{path} is not a sweep store, or is damaged: {e}") from None
    except BaseException:
        store.close()
        raise
    return store


def _claim(db: sqlite3.Connection, path: Path, spec: SweepSpec) -> None:
    """Inside the opening transaction: check the store's spec, identity, draws and columns
    against ``spec``, then record them."""
    db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    stored = dict(db.execute("SELECT key, value FROM meta"))
    if "digest" in stored and stored["digest"] != spec.digest():
        old = json.loads(stored["spec"])
        raise ValueError(
            f"store {path} holds the results of another sweep spec (hash "
            f"{stored['digest'][:12]}, this spec {spec.digest()[:12]}); changed: "
            f"{', '.join(_differences(old, spec.source)) or 'see the spec'}. "
            "Use another --store, or the spec the store was made with "
            "(`qfb sweep status STORE --spec` prints it).")
    now = identity(spec)
    if "digest" in stored and stored.get("schema") != SCHEMA:
        raise ValueError(f"store {path} was written by another version of qfb_drake (store schema "
                         f"{stored.get('schema')}, this one {SCHEMA}); use another --store")
    if "identity" in stored and json.loads(stored["identity"]) != now:
        raise ValueError(
            f"store {path} holds results made with other model files or code; changed since: "
            f"{'; '.join(changes(json.loads(stored['identity']), now))}. Resuming would mix the "
            "results of both; use another --store (or restore what changed)")
    if "draws" in stored and int(stored["draws"]) > spec.draws:
        raise ValueError(
            f"store {path} already plans {stored['draws']} draws per case; this spec has "
            f"draws: {spec.draws} (draws may only grow)")
    columns = ", ".join(f'"{n}" {t}' for n, t in record_columns(spec))
    db.execute(f"CREATE TABLE IF NOT EXISTS runs ({columns})")
    have = [row[1] for row in db.execute("PRAGMA table_info(runs)")]
    if have != [n for n, _ in record_columns(spec)]:
        raise ValueError(f"store {path} was written by another version of qfb_drake (its "
                         "columns differ); use another --store")
    for key, value in (("digest", spec.digest()), ("spec", json.dumps(spec.source)),
                       ("identity", json.dumps(now, sort_keys=True)), ("draws", str(spec.draws)),
                       ("n_cases", str(spec.n_cases)), ("schema", SCHEMA)):
        db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))


def _differences(old: dict, new: dict) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [k for k in keys if k not in ("draws", "chunk") and old.get(k) != new.get(k)]


def read_spec(path) -> SweepSpec:
    """The spec a store was made with (with its current draws)."""
    meta = _read_meta(Path(path))
    data = json.loads(meta["spec"])
    data["draws"] = int(meta["draws"])
    return from_dict(data)


def _rows(path, where: str = "") -> tuple[list[str], list[tuple]]:
    db = sqlite3.connect(f"file:{Path(path)}?mode=ro", uri=True, timeout=30.0)
    try:
        cursor = db.execute(f"SELECT * FROM runs {where} ORDER BY idx")
        return [d[0] for d in cursor.description], cursor.fetchall()
    finally:
        db.close()


def read_records(path, status: str | None = "done") -> list[dict]:
    """The store's runs as dicts in index order (``status=None``: done and failed)."""
    where = "" if status is None else f"WHERE status = '{status}'"
    names, rows = _rows(path, where)
    return [dict(zip(names, row)) for row in rows]


def read_columns(path, status: str | None = "done") -> dict[str, np.ndarray]:
    """The store as numpy arrays, one per column (REAL columns float with NaN for NULL,
    INTEGER columns int, TEXT columns object)."""
    spec = read_spec(path)
    types = dict(record_columns(spec))
    records = read_records(path, status)
    out = {}
    for name, kind in types.items():
        values = [r[name] for r in records]
        if kind == "REAL":
            out[name] = np.array([np.nan if v is None else v for v in values], dtype=float)
        elif kind.startswith("INTEGER") and all(v is not None for v in values):
            out[name] = np.array(values, dtype=np.int64)
        else:
            out[name] = np.array(values, dtype=object)
    return out


def status(path) -> dict:
    """``planned``, ``done``, ``failed``, ``running``, ``pending`` of a store, and the writer."""
    spec = read_spec(path)
    db = sqlite3.connect(f"file:{Path(path)}?mode=ro", uri=True, timeout=30.0)
    try:
        counts = dict(db.execute(f"SELECT status, COUNT(*) FROM runs WHERE idx < {spec.n_runs} GROUP BY status"))
        writer = db.execute("SELECT value FROM meta WHERE key = 'writer'").fetchone()
        reasons = db.execute("SELECT error, COUNT(*) FROM runs WHERE status = 'failed' GROUP BY error "
                             "ORDER BY COUNT(*) DESC LIMIT 5").fetchall()
    finally:
        db.close()
    running, alive = 0, None
    if writer:
        w = json.loads(writer[0])
        alive = w["host"] == socket.gethostname() and _pid_alive(w["pid"])
        if alive or w["host"] != socket.gethostname():
            running = int(w["running"])
    done, failed = counts.get("done", 0), counts.get("failed", 0)
    return {"name": spec.name, "planned": spec.n_runs, "done": done, "failed": failed,
            "running": running, "pending": spec.n_runs - done, "writer": json.loads(writer[0]) if writer else None,
            "writer_alive": alive, "failure_reasons": reasons, "digest": spec.digest()}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def export_csv(path, out, status: str | None = None) -> int:
    """Write the store's runs (all, or those of ``status``) to CSV, all at once (a full disk
    leaves no cut file); returns the row count."""
    names, rows = _rows(path, "" if status is None else f"WHERE status = '{status}'")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f".{out.name}.partial")  # renamed into place whole: never a cut CSV
    try:
        with open(partial, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(names)
            for row in rows:
                writer.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])
        os.replace(partial, out)
    finally:
        partial.unlink(missing_ok=True)
    return len(rows)


__all__ = ["Store", "open_store", "read_spec", "read_records", "read_columns", "status", "export_csv",
           "record_columns", "COMMIT_SLEEP_ENV", "INITIAL_ERROR_COLUMNS"]
