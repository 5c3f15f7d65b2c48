r"""Run a sweep: in this process, on a local Dask cluster, or on a running Dask cluster.

:func:`run_sweep` opens the store (:mod:`qfb_drake.sweep.store`), plans the runs not yet done,
cuts them into tasks of ``chunk`` runs and executes them:

* ``workers = 0`` (and no scheduler): in this process, one task after the other (for debugging
  and for small sweeps);
* ``workers = N``: a local Dask cluster of N worker processes
  (``LocalCluster(n_workers=N, processes=True, threads_per_worker=1)``);
* ``scheduler = "tcp://HOST:PORT"``: a running ``dask.distributed`` cluster (docs/sweeps.md).

The runs are planned and submitted in bounded batches: the store's pending runs are read block
by block (:meth:`qfb_drake.sweep.store.Store.pending`), cut into tasks as they come
(:func:`make_tasks` is a generator), and Dask holds at most :func:`window` tasks at a time,
topped up as results return, so a sweep of 10⁷ runs starts its first runs at once and holds a
bounded number of tasks in memory (client, scheduler and workers alike). Results stream back
with ``as_completed`` and only this (client) process writes the store, one transaction per run. Each task is a pure function of the spec and its run indices
(:func:`run_task`), so a task Dask reruns on another worker after a worker died gives the same
records, and the store's primary key keeps one record per run. A task Dask gives up on
(``KilledWorker``: its workers died ``distributed.scheduler.allowed-failures`` + 1 times) or that
raised is recorded as ``failed`` with the reason and is run again by the next
:func:`run_sweep` on the same store. A run that raises anything at all — a ValueError, the
``SystemExit`` pydrake raises for a failed Drake assertion (e.g. a joint's lower limit above its
upper), any other ``BaseException`` but ``KeyboardInterrupt`` — is caught in the task
(:func:`run_task`) and becomes a ``failed`` record with the reason, so it never ends the
process or kills a Dask worker.

Executors, chosen per case (:func:`plan_executors`; the spec's ``executor``): ``diagram`` runs
:func:`qfb_drake.run.simulate.simulate` per run (any arm, law, joint level, kinematics; one
diagram per structure and process, reconfigured per run); ``batch`` advances all the runs of a
task together with :mod:`qfb_drake.sweep.batch` (the free hand, and serial revolute arms at the
kinematic joint level); ``auto`` (the default) takes ``batch`` for every case it can take and
says which cases go through the diagram and why (stderr, and ``diagram_cases`` in the returned
status); ``diagram`` or ``batch`` force one path.
"""

from __future__ import annotations

import json
import math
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


def plan_executors(spec: SweepSpec) -> tuple[list[str], dict[int, str]]:
    """``(executor of each case, {case: why it goes through the diagram})``. ``auto``: the
    batch stepper for every case it can take (:func:`qfb_drake.sweep.batch_scope.case_unsupported`),
    the diagram for the others; ``diagram``: every case through the diagram; ``batch``: every
    case through the batch stepper, ValueError naming a case it cannot take."""
    from qfb_drake.sweep.batch_scope import case_unsupported

    if spec.executor == "diagram":
        return ["diagram"] * spec.n_cases, {c: "the spec asks for executor: diagram" for c in range(spec.n_cases)}
    executors, reasons = [], {}
    for case in range(spec.n_cases):
        reason = case_unsupported(spec, case)
        if reason and spec.executor == "batch":
            raise ValueError(f"sweep spec: executor 'batch' cannot run this spec: case {case} "
                             f"({spec.case_label(case)}): {reason}")
        executors.append("diagram" if reason else "batch")
        if reason:
            reasons[case] = reason
    return executors, reasons


def describe_plan(spec: SweepSpec, executors: list[str], reasons: dict[int, str]) -> list[str]:
    """One line per case that goes through the diagram, with why (and one for the batched)."""
    batched = executors.count("batch")
    lines = [f"sweep: {batched} of {spec.n_cases} case(s) through the batch stepper"]
    lines += [f"sweep: case {case} ({spec.case_label(case)}): {spec.draws} run(s) through the diagram: {why}"
              for case, why in reasons.items()]
    return lines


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

    start = time.perf_counter()  # wall_s: the run's whole cost (its configuration read and checked too)
    record = base_record(spec, index)
    try:
        config = spec.config(index)
        result = simulate(config, built=built_diagram_for(config))
        metrics = measure(result.t, result["deta"], result["h"], result["switch_count"],
                          quaternion_columns(result), result.completed, spec.tolerance_deg)
        record.update(status="done", completed=result.completed, message=result.message,
                      executor="diagram", **health_columns(result.health), **metrics)
        record["wall_s"] = time.perf_counter() - start
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # noqa: BLE001 - anything a run raises (SystemExit included) fails it
        record.update(status="failed", error=failure_reason(e))
    return record


def failure_reason(error: BaseException) -> str:
    """``Type: message`` of what a run raised (the store's ``error`` column)."""
    return f"{type(error).__name__}: {error}"


def run_task(spec_source: dict, indices: list[int], executor: str) -> list[dict]:
    """The records of runs ``indices`` (a pure function of the spec and the indices, wall time
    aside). Runs on a worker; the spec travels as its plain mapping."""
    spec = _spec(spec_source)
    crash = os.environ.get(CRASH_INDEX_ENV)
    if crash is not None and int(crash) in indices:
        os.kill(os.getpid(), signal.SIGKILL)
    if executor != "batch":
        return [run_diagram(spec, i) for i in indices]
    from qfb_drake.sweep import batch

    try:
        return batch.run_batch(spec, indices)
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # noqa: BLE001 - as in run_diagram: the task's runs fail, with why
        return [failed_record(spec, i, failure_reason(e)) for i in indices]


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


def make_tasks(spec: SweepSpec, indices, executors: list[str]):
    """The runs ``indices`` (any iterable, read once) cut into ``(runs, executor)`` tasks of
    ``default_chunk`` runs, yielded as they fill: runs of one case for the batch stepper (one
    array over runs per tick; at most one unfilled task per case is held), consecutive runs of
    the diagram's cases for the diagram."""
    filling: dict = {}
    for i in indices:
        case = spec.locate(i)[0]
        executor = executors[case]
        key = case if executor == "batch" else "diagram"
        task = filling.setdefault(key, [])
        task.append(i)
        if len(task) == default_chunk(spec, executor):
            yield filling.pop(key), executor
    for key, task in filling.items():
        yield task, ("diagram" if key == "diagram" else "batch")


def window(threads: int) -> int:
    """How many tasks Dask may hold at once: two per worker thread (one running, one waiting,
    so no worker idles while the client writes), at least 4."""
    return max(4, 2 * threads)


def run_sweep(spec: SweepSpec, store_path, workers: int = 0, scheduler: str | None = None,
              progress: bool = True, client=None) -> dict:
    """Run every planned run of ``spec`` not yet done in the store at ``store_path``.

    ``workers``/``scheduler``/``client`` choose where (module docstring; ``client``: an existing
    ``dask.distributed.Client``). Returns the store's :func:`qfb_drake.sweep.store.status`.
    """
    from qfb_drake.sweep.store import status

    if workers < 0:
        raise ValueError(f"--workers must be >= 0; got {workers}")
    if workers > max_workers():
        raise ValueError(f"--workers {workers} is more than {max_workers()} (4 per core of the "
                         f"{usable_cpus()} this process may use): each is a process with its own arm and diagrams")
    executors, reasons = plan_executors(spec)
    if progress:
        sys.stderr.write("\n".join(describe_plan(spec, executors, reasons)) + "\n")
    with open_store(store_path, spec) as store:
        count = store.pending_count()
        report = _Progress(count, spec.n_runs - count, progress)
        if count:
            tasks = make_tasks(spec, store.pending(), executors)
            if client is None and scheduler is None and workers == 0:
                _run_here(spec, tasks, store, report)
            else:
                _run_dask(spec, tasks, store, report, workers, scheduler, client)
        store.finish()
    state = status(store_path)
    state["diagram_cases"] = {spec.case_label(case): why for case, why in reasons.items()}
    return state


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one; os.cpu_count()
    counts the machine's, which may be many more than a container or a batch job is given)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def max_workers() -> int:
    """The most local worker processes a sweep starts: 4 per usable core."""
    return 4 * usable_cpus()


def _run_here(spec, tasks, store, report) -> None:
    for task, executor in tasks:
        records = run_task(spec.source, task, executor)
        for k, record in enumerate(records):
            store.write(record, running=len(records) - k - 1)
            report.update(record)


def _run_dask(spec, tasks, store, report, workers, scheduler, client) -> None:
    import dask
    from dask.distributed import Client, LocalCluster

    cluster = own_client = None
    try:
        if client is None:
            if scheduler is not None:
                own_client = Client(scheduler, timeout="30s")
            else:
                # no dashboard and no HTTP pages (the scheduler's HTTP server still binds
                # 127.0.0.1:8787 but serves nothing); the cluster listens on 127.0.0.1 only
                with dask.config.set({"distributed.scheduler.http.routes": [],
                                      "distributed.worker.http.routes": []}):
                    cluster = LocalCluster(n_workers=max(workers, 1), processes=True, threads_per_worker=1,
                                           dashboard_address=None)
                own_client = Client(cluster)
            client = own_client
        _stream(client, spec, tasks, store, report)
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()


def _stream(client, spec, tasks, store, report) -> None:
    """Submit ``tasks`` (a generator) keeping at most :func:`window` of them on the cluster,
    write each result as it returns, top up; on the way out (an interrupt) cancel the rest."""
    from dask.distributed import as_completed

    prefix = f"qfb-sweep-{spec.digest()[:10]}"
    futures: dict = {}
    finished = as_completed()
    threads, asked = 0, -math.inf

    def top_up() -> None:
        nonlocal threads, asked
        if time.monotonic() - asked > 5.0:  # worker threads (a cluster may grow or shrink)
            threads, asked = sum(client.nthreads().values()), time.monotonic()
        while len(futures) < window(threads):
            item = next(tasks, None)
            if item is None:
                return
            task, executor = item
            future = client.submit(run_task, spec.source, task, executor, pure=False,
                                   key=f"{prefix}-{executor}-{task[0]}-{len(task)}-{time.time_ns()}")
            futures[future] = task
            finished.add(future)

    try:
        top_up()
        for future in finished:
            task = futures.pop(future)
            try:
                records = future.result()
            except Exception as e:  # noqa: BLE001 - KilledWorker, or the task itself raised
                records = [failed_record(spec, i, failure_reason(e)) for i in task]
            future.release()
            top_up()
            running = sum(len(t) for t in futures.values())
            for record in records:
                store.write(record, running=running)
                report.update(record)
    finally:
        client.cancel(list(futures))
