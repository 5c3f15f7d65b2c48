"""Sweeps on real Dask clusters on localhost: a worker SIGKILLed while it runs a simulation has
its run redone elsewhere (nothing lost or doubled); a run Dask gives up on (KilledWorker) is
recorded as failed with the reason and done on resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import dask
import pytest
from dask.distributed import Client

from qfb_drake.sweep import from_dict, read_records, run_sweep, status
from qfb_drake.sweep.execute import CRASH_INDEX_ENV

ROOT = Path(__file__).resolve().parents[1]
DASK = str(Path(sys.executable).with_name("dask"))


def _spec(draws: int, duration: float) -> dict:
    return {"name": "dask", "seed": 3, "draws": draws, "executor": "diagram",
            "base": {"arm": "free_hand", "duration": duration, "control_period": 0.01, "log_period": 0.02,
                     "K0": 1.0},
            "grid": {"sign_policy": ["continuous", "shortest"]},
            "random": {"initial_error": "uniform_so3"}}


def _values(records):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def _done(store: Path) -> int:
    try:
        return status(store)["done"]
    except ValueError:  # not created yet, or being created
        return 0


@pytest.fixture
def cluster(tmp_path):
    """A `dask scheduler` and two `dask worker --no-nanny` processes (one thread each)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    scheduler_file = tmp_path / "scheduler.json"
    processes = [subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(scheduler_file)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            assert time.time() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        for _ in range(2):
            processes.append(subprocess.Popen(
                [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--memory-limit", "0"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address
    finally:
        for p in reversed(processes):
            p.kill()
            p.wait(timeout=30)


@pytest.mark.slow
def test_a_worker_killed_mid_run_has_its_run_redone_elsewhere(cluster, tmp_path):
    spec = from_dict(_spec(draws=4, duration=20.0))  # 8 runs of ~0.5 s
    store = tmp_path / "runs.sqlite"
    with Client(cluster, timeout="30s") as client:
        client.wait_for_workers(2, timeout=60)
        client.run(lambda: __import__("qfb_drake.run.simulate"))  # import Drake before the clock starts
        outcome = {}
        thread = threading.Thread(target=lambda: outcome.update(state=run_sweep(spec, store, client=client,
                                                                                progress=False)))
        thread.start()
        victim, deadline = None, time.time() + 60
        while victim is None:  # a worker in the middle of a simulation, after one run is stored
            assert time.time() < deadline and thread.is_alive(), "no run in flight to kill"
            if _done(store) >= 1:
                busy = [w for w, n in client.run(lambda dask_worker: len(dask_worker.state.executing)).items() if n > 0]
                if busy:
                    victim = busy[0]
            time.sleep(0.02)
        pid = client.run(os.getpid, workers=[victim])[victim]
        in_flight = client.processing(workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        thread.join(timeout=120)
        assert not thread.is_alive()
    print("killed", victim, "pid", pid, "while processing", in_flight)
    assert in_flight, "the killed worker had a run in flight"
    state = outcome["state"]
    assert (state["planned"], state["done"], state["failed"]) == (8, 8, 0)
    records = read_records(store)
    assert [r["idx"] for r in records] == list(range(8))  # each run once
    reference = tmp_path / "reference.sqlite"
    run_sweep(spec, reference, progress=False)  # the same runs in this process
    assert _values(records) == _values(read_records(reference))


def test_a_run_dask_gives_up_on_is_recorded_failed_and_redone_on_resume(tmp_path, monkeypatch):
    """A local Dask cluster (`--workers 1`); the worker that starts run 2 kills itself; with
    allowed-failures 0 the scheduler gives up on the task at once (KilledWorker)."""
    spec = from_dict(_spec(draws=2, duration=1.0))
    store = tmp_path / "runs.sqlite"
    monkeypatch.setenv(CRASH_INDEX_ENV, "2")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.scheduler.worker-saturation": 1.0}):
        state = run_sweep(spec, store, workers=1, progress=False)
    failed = read_records(store, status="failed")
    print("failed", [(r["idx"], r["error"][:120]) for r in failed])
    assert 2 in [r["idx"] for r in failed]
    assert all(r["error"].startswith("KilledWorker") for r in failed), failed
    assert state["failed"] == len(failed) and state["done"] == 4 - len(failed)
    monkeypatch.delenv(CRASH_INDEX_ENV)
    state = run_sweep(spec, store, workers=0, progress=False)
    assert (state["done"], state["failed"], state["pending"]) == (4, 0, 0)
    assert [r["idx"] for r in read_records(store, status=None)] == [0, 1, 2, 3]


def test_the_local_cluster_listens_on_loopback_and_serves_no_pages(tmp_path):
    """``qfb sweep --workers N`` starts its own cluster with the dashboard off: every socket the
    process tree listens on is on 127.0.0.1, and the scheduler's HTTP server (it still binds
    :8787) serves none of Dask's pages, its /info, /json and /health routes removed."""
    import urllib.error
    import urllib.request

    import psutil

    seen, listening = {}, set()

    def sockets() -> set:
        """What this process and its children listen on."""
        try:
            me = psutil.Process()
            tree = (me, *me.children(recursive=True))
        except psutil.Error:
            return set()
        found = set()
        for p in tree:
            try:
                found.update((c.laddr.ip, c.laddr.port) for c in p.net_connections("tcp")
                             if c.status == psutil.CONN_LISTEN)
            except psutil.Error:
                pass
        return found

    before = sockets()  # e.g. the meshcat servers earlier tests of this process left open

    def probe():
        for _ in range(80):
            listening.update(sockets() - before)
            for ip, port in [a for a in list(listening) if a[1] == 8787]:  # Dask's HTTP port (not its comms)
                for path in ("/info/main/workers.html", "/json/identity.json", "/health"):
                    try:
                        with urllib.request.urlopen(f"http://{ip}:{port}{path}", timeout=0.5) as r:
                            seen[(port, path)] = r.status
                    except urllib.error.HTTPError as e:
                        seen[(port, path)] = e.code
                    except (OSError, ValueError):
                        pass
            time.sleep(0.25)

    thread = threading.Thread(target=probe, daemon=True)
    thread.start()
    state = run_sweep(from_dict(_spec(draws=20, duration=2.0)), tmp_path / "s.sqlite", workers=1, progress=False)
    assert state["done"] == 40
    assert listening and all(ip == "127.0.0.1" for ip, _ in listening), listening
    assert ("127.0.0.1", 8787) not in listening or (seen and 200 not in seen.values()), seen
