r"""Run a sweep: in this process, on a local Dask cluster, or on a running Dask cluster.

:func:`run_sweep` opens the store (:mod:`qfb_drake.sweep.store`), plans the runs not yet done,
cuts them into tasks of ``chunk`` runs and executes them:

* ``workers = 0`` (and no scheduler): in this process, one task after the other (for debugging
  and for small sweeps);
* ``workers = N``: a local Dask cluster of N worker processes
  (``LocalCluster(n_workers=N, processes=True, threads_per_worker=1)``);
* ``scheduler = "tcp://HOST:PORT"``: a running ``dask.distributed`` cluster (docs/sweeps.md).

Results stream back with ``as_completed`` and only this (client) process writes the store, one
transaction per run. Each task is a pure function of the spec and its run indices
(:func:`run_task`), so a task Dask reruns on another worker after a worker died gives the same
records, and the store's primary key keeps one record per run. A task Dask gives up on
(``KilledWorker``: its workers died ``distributed.scheduler.allowed-failures`` + 1 times) or that
raised is recorded as ``failed`` with the reason and is run again by the next
:func:`run_sweep` on the same store.

Executors (the spec's ``executor``): ``diagram`` runs :func:`qfb_drake.run.simulate.simulate` per
run (any arm, law, joint level, kinematics; the diagram is built anew for each run);
``batch`` advances all the runs of a task together with :mod:`qfb_drake.sweep.batch` (the free
hand); ``auto`` takes ``batch`` when the batch stepper supports the spec.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

from qfb_drake.sweep.records import base_record, failed_record, health_columns
from qfb_drake.sweep.spec import SweepSpec, from_dict
from qfb_drake.sweep.store import open_store

#: Test hook: the worker that starts a task holding this run index kills itself (SIGKILL).
CRASH_INDEX_ENV = "QFB_SWEEP_TEST_CRASH_INDEX"

_SPECS: dict[str, SweepSpec] = {}  # per worker process: parsed specs by digest


def resolve_executor(spec: SweepSpec) -> str:
    """``diagram`` or ``batch`` for the spec (``auto``: batch where it is supported)."""
    if spec.executor != "auto":
        if spec.executor == "batch":
            from qfb_drake.sweep import batch

            reason = batch.unsupported(spec)
            if reason:
                raise ValueError(f"sweep spec: executor 'batch' cannot run this spec: {reason}")
        return spec.executor
    from qfb_drake.sweep import batch

    return "diagram" if batch.unsupported(spec) else "batch"


def default_chunk(spec: SweepSpec, executor: str) -> int:
    """Runs per task: the spec's ``chunk``, else 1 (diagram) or 200 (batch)."""
    return spec.chunk or (200 if executor == "batch" else 1)


def built_diagram_for(config):
    """The one diagram of this process for ``config``'s structure
    (:func:`qfb_drake.run.diagram.structure_of`), built on first use and reused: gains, initial
    error, position offset and duration reach it through its Context."""
    from qfb_drake.run.config import to_yaml
    from qfb_drake.run.diagram import build_diagram, structure_of

    structure = structure_of(config)
    key = to_yaml(structure)
    if key not in _DIAGRAMS:
        _DIAGRAMS[key] = build_diagram(structure)
    return _DIAGRAMS[key]


def run_diagram(spec: SweepSpec, index: int) -> dict:
    """Simulate run ``index`` with the Drake diagram (one per structure and process, reset
    rather than rebuilt) and measure it; never raises."""
    from qfb_drake.output.analysis import quaternion_columns
    from qfb_drake.run.simulate import simulate
    from qfb_drake.sweep.metrics import measure

    record = base_record(spec, index)
    try:
        config = spec.config(index)
        start = time.perf_counter()
        result = simulate(config, built=built_diagram_for(config))
        wall = time.perf_counter() - start
        metrics = measure(result.t, result["deta"], result["h"], result["switch_count"],
                          quaternion_columns(result), result.completed, spec.tolerance_deg)
        record.update(status="done", completed=result.completed, message=result.message,
                      wall_s=wall, executor="diagram", **health_columns(result.health), **metrics)
    except Exception as e:  # a run that cannot be set up or measured: failed, with the reason
        record.update(status="failed", error=f"{type(e).__name__}: {e}")
    return record


def run_task(spec_source: dict, indices: list[int], executor: str) -> list[dict]:
    """The records of runs ``indices`` (a pure function of the spec and the indices, wall time
    aside). Runs on a worker; the spec travels as its plain mapping."""
    spec = _spec(spec_source)
    crash = os.environ.get(CRASH_INDEX_ENV)
    if crash is not None and int(crash) in indices:
        os.kill(os.getpid(), signal.SIGKILL)
    if executor == "batch":
        from qfb_drake.sweep import batch

        return batch.run_batch(spec, indices)
    return [run_diagram(spec, i) for i in indices]


_DIAGRAMS: dict = {}  # structure (YAML) -> BuiltDiagram, per worker process


def _spec(source: dict) -> SweepSpec:
    key = json.dumps(source, sort_keys=True)
    if key not in _SPECS:
        _SPECS[key] = from_dict(source)
    return _SPECS[key]


class _Progress:
    def __init__(self, total: int, resumed: int, enabled: bool):
        self.total, self.resumed, self.enabled = total, resumed, enabled
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self._last = 0.0

    def update(self, record: dict) -> None:
        self.done += 1
        self.failed += record.get("status") == "failed"
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 1.0 and self.done < self.total):
            return
        self._last = now
        elapsed = now - self.start
        eta = elapsed / self.done * (self.total - self.done)
        end = "\r" if sys.stderr.isatty() and self.done < self.total else "\n"
        sys.stderr.write(f"sweep: {self.done}/{self.total} runs ({self.failed} failed, {self.resumed} "
                         f"already done), {elapsed:6.0f} s, eta {eta:6.0f} s{end}")
        sys.stderr.flush()


def make_tasks(spec: SweepSpec, indices: list[int], executor: str) -> list[list[int]]:
    """The runs cut into tasks of ``default_chunk`` runs; for the batch stepper each task holds
    runs of one case (one array over runs per tick), for the diagram consecutive indices."""
    size = default_chunk(spec, executor)
    groups = [indices]
    if executor == "batch":
        by_case: dict[int, list[int]] = {}
        for i in indices:
            by_case.setdefault(spec.locate(i)[0], []).append(i)
        groups = list(by_case.values())
    return [g[i:i + size] for g in groups for i in range(0, len(g), size)]


def run_sweep(spec: SweepSpec, store_path, workers: int = 0, scheduler: str | None = None,
              progress: bool = True, client=None) -> dict:
    """Run every planned run of ``spec`` not yet done in the store at ``store_path``.

    ``workers``/``scheduler``/``client`` choose where (module docstring; ``client``: an existing
    ``dask.distributed.Client``). Returns the store's :func:`qfb_drake.sweep.store.status`.
    """
    from qfb_drake.sweep.store import status

    if workers < 0:
        raise ValueError(f"--workers must be >= 0; got {workers}")
    executor = resolve_executor(spec)
    with open_store(store_path, spec) as store:
        pending = store.pending()
        report = _Progress(len(pending), spec.n_runs - len(pending), progress)
        tasks = make_tasks(spec, pending, executor)
        if tasks:
            if client is None and scheduler is None and workers == 0:
                _run_here(spec, tasks, executor, store, report)
            else:
                _run_dask(spec, tasks, executor, store, report, workers, scheduler, client)
        store.finish()
    return status(store_path)


def _run_here(spec, tasks, executor, store, report) -> None:
    for k, task in enumerate(tasks):
        records = run_task(spec.source, task, executor)
        for record in records:  # after this task, the next one is in flight
            store.write(record, running=0 if k + 1 == len(tasks) else len(tasks[k + 1]))
            report.update(record)


def _run_dask(spec, tasks, executor, store, report, workers, scheduler, client) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = own_client = None
    try:
        if client is None:
            if scheduler is not None:
                own_client = Client(scheduler, timeout="30s")
            else:
                cluster = LocalCluster(n_workers=max(workers, 1), processes=True, threads_per_worker=1,
                                       dashboard_address=None)
                own_client = Client(cluster)
            client = own_client
        prefix = f"qfb-sweep-{spec.digest()[:10]}-{executor}"
        futures = {}
        for task in tasks:
            future = client.submit(run_task, spec.source, task, executor, pure=False,
                                   key=f"{prefix}-{task[0]}-{len(task)}-{time.time_ns()}")
            futures[future] = task
        in_flight = sum(len(t) for t in tasks)
        slots, asked = 0, 0.0
        for future in as_completed(list(futures)):
            if time.monotonic() - asked > 5.0:  # worker threads, i.e. runs that can run at once
                slots, asked = sum(client.nthreads().values()), time.monotonic()
            task = futures.pop(future)
            try:
                records = future.result()
            except Exception as e:  # KilledWorker, or the task itself raised
                reason = f"{type(e).__name__}: {e}"
                records = [failed_record(spec, i, reason) for i in task]
            future.release()
            for record in records:
                in_flight -= 1
                store.write(record, running=min(in_flight, slots * len(task)))
                report.update(record)
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
