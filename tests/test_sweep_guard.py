"""The sweep store cannot be corrupted or mixed, and sweeps are bounded (issue 19 points 3-7):
a damaged or foreign file is refused by ``run`` as by ``status`` and left untouched; one writer
at a time; a resume after a model file or the code changed is refused naming what changed; a
run that raises anything (SystemExit from a failed Drake assertion included) is a failed
record, in process and on Dask, without killing workers; 10⁷ runs start at once in bounded
memory; specs that would hang the hash or plan nothing are refused; a report per store."""

from __future__ import annotations

import hashlib
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import psutil
import pytest
import yaml

from qfb_drake.apps import sweep as sweep_cli
from qfb_drake.robot.arms import models_dir
from qfb_drake.run import config as cfg
from qfb_drake.sweep import from_dict, read_records, run_sweep, status
from qfb_drake.sweep.identity import identity
from qfb_drake.sweep.spec import load
from qfb_drake.sweep.store import COMMIT_SLEEP_ENV, open_store

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
FREE = {"arm": "free_hand", "duration": 0.5, "control_period": 0.02, "log_period": 0.02}


def _spec(**changes) -> dict:
    return {"name": "guard", "seed": 1, "draws": 2, "executor": "diagram", "base": dict(FREE),
            "grid": {"law": ["rate", "acceleration"]}, **changes}


def _sweep(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "qfb_drake.apps.sweep", *map(str, args)], env=kwargs.pop("env", ENV),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def _cli(*args) -> int:
    return sweep_cli.main([str(a) for a in args])


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ----------------------------------------------------------------------------- refused files


def test_a_damaged_or_foreign_store_is_refused_by_run_as_by_status_and_left_untouched(tmp_path, capsys):
    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(yaml.safe_dump(_spec()))
    store = tmp_path / "s.sqlite"
    assert _cli("run", spec_file, "--store", store, "--workers", "0", "--quiet") == 0
    with open(store, "r+b") as f:  # truncated: the file ends inside its first pages
        f.truncate(700)
    foreign = tmp_path / "other.sqlite"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE notes (x)")
    db.commit()
    db.close()
    capsys.readouterr()
    for path in (store, foreign, spec_file):  # a spec given as the store by mistake, too
        before = _sha(path)
        for action in (["run", spec_file, "--store", path, "--workers", "0", "--quiet"], ["status", path]):
            assert _cli(*action) == 2
            err = capsys.readouterr().err
            assert f"{path} is not a sweep store" in err and "internal error" not in err
        assert _sha(path) == before


def test_more_workers_than_the_cores_can_take_is_refused_before_any_starts(tmp_path, capsys):
    """--workers 100000 would start 100 000 processes (a hostile-input audit: --workers had no
    bound): refused, naming the limit, with no store written."""
    from qfb_drake.sweep.execute import max_workers

    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(yaml.safe_dump(_spec()))
    store = tmp_path / "s.sqlite"
    assert _cli("run", spec_file, "--store", store, "--workers", str(max_workers() + 1), "--quiet") == 2
    err = capsys.readouterr().err
    assert f"--workers {max_workers() + 1} is more than {max_workers()}" in err and "internal error" not in err
    assert not store.exists()


# ----------------------------------------------------------------------------- one writer


def test_a_second_writer_is_refused_while_the_first_runs(tmp_path):
    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(yaml.safe_dump(_spec(draws=3)))
    store = tmp_path / "s.sqlite"
    first = _sweep("run", spec_file, "--store", store, "--workers", "0", "--quiet",
                   env=dict(ENV, **{COMMIT_SLEEP_ENV: "0.3"}))
    lines = [first.stdout.readline() for _ in range(3)]  # one run committed, the next begun
    assert [x.split()[0] for x in lines] == ["commit-begin", "commit-end", "commit-begin"], (
        lines, first.communicate())
    os.kill(first.pid, signal.SIGSTOP)  # paused in its second transaction, holding the store
    try:
        second = _sweep("run", spec_file, "--store", store, "--workers", "0", "--quiet")
        _, err = second.communicate(timeout=300)
    finally:
        os.kill(first.pid, signal.SIGCONT)
    assert second.returncode == 2 and "is in use by another `qfb sweep run` (pid" in err, err
    assert str(first.pid) in err
    first.communicate(timeout=300)
    assert first.returncode == 0
    state = status(store)
    assert (state["done"], state["failed"], state["pending"], state["writer"]) == (6, 0, 0, None)


# ----------------------------------------------------------------------------- identity


def test_a_resume_after_the_model_file_or_the_version_changed_is_refused(tmp_path, monkeypatch):
    urdf = tmp_path / "arm.urdf"
    shutil_copy(models_dir() / "t3_776.urdf", urdf)
    spec = from_dict(_spec(base={**FREE, "arm": str(urdf)}))
    store = tmp_path / "s.sqlite"
    open_store(store, spec).close()
    open_store(store, spec).close()  # the same: resumes
    urdf.write_text(urdf.read_text() + "<!-- edited -->\n")
    with pytest.raises(ValueError, match=f"model file {urdf}"):
        open_store(store, spec)
    urdf.write_text(urdf.read_text().replace("<!-- edited -->\n", ""))
    open_store(store, spec).close()  # restored: resumes
    real = cfg.distribution_version
    monkeypatch.setattr(cfg, "distribution_version",
                        lambda name: "99.0" if name == "qfb_drake" else real(name))
    with pytest.raises(ValueError, match=r"qfb_drake .* → 99.0"):
        open_store(store, spec)


def test_identity_hashes_the_shipped_models_for_registered_arms_and_the_code():
    registered = identity(from_dict(_spec(base={**FREE, "arm": "t3_776"})))
    free = identity(from_dict(_spec()))
    assert list(registered["models"]) == ["qfb_drake models folder"] and free["models"] == {}
    assert registered["source"] == free["source"] and len(free["source"]) == 64
    assert free["qfb_drake"] == cfg.distribution_version("qfb_drake")


def shutil_copy(source: Path, target: Path) -> None:
    target.write_bytes(source.read_bytes())


# ----------------------------------------------------------------------------- failing runs


def _bad_limits_urdf(tmp_path: Path) -> Path:
    """t3_776 with joint 1's lower and upper limits swapped: Drake's Joint() constructor fails
    its assertion, which pydrake raises as SystemExit."""
    text = (models_dir() / "t3_776.urdf").read_text()
    good = 'lower="-2.6179938779915" upper="2.6179938779915"'
    assert good in text
    path = tmp_path / "bad_limits.urdf"
    path.write_text(text.replace(good, 'lower="2.6179938779915" upper="-2.6179938779915"', 1))
    return path


def _mixed_spec(tmp_path: Path) -> dict:
    return _spec(grid={"arm": [str(_bad_limits_urdf(tmp_path)), "free_hand"]})


def _check_failed_and_done(store: Path) -> None:
    state = status(store)
    assert (state["done"], state["failed"], state["pending"]) == (2, 2, 2)
    for record in read_records(store, status="failed"):
        assert record["case_index"] == 0 and "limit" in record["error"], record["error"]
    assert all(r["case_index"] == 1 for r in read_records(store))


def test_a_run_raising_systemexit_is_a_failed_record_in_process(tmp_path):
    store = tmp_path / "s.sqlite"
    run_sweep(from_dict(_mixed_spec(tmp_path)), store, progress=False)
    _check_failed_and_done(store)


@pytest.mark.slow
def test_a_run_raising_systemexit_on_dask_is_a_failed_record_and_kills_no_worker(tmp_path):
    from dask.distributed import Client, LocalCluster

    store = tmp_path / "s.sqlite"
    spec = from_dict(_mixed_spec(tmp_path))
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.wait_for_workers(2, timeout=120)
        workers = set(client.scheduler_info()["workers"])
        thread = threading.Thread(target=run_sweep, args=(spec, store), kwargs={"client": client, "progress": False})
        thread.start()
        thread.join(timeout=240)
        assert not thread.is_alive(), "the sweep hung"
        assert set(client.scheduler_info()["workers"]) == workers  # the same workers, none restarted
    _check_failed_and_done(store)


# ----------------------------------------------------------------------------- bounded sweeps


def _first_run_and_memory(tmp_path: Path, workers: int, limit_s: float) -> tuple[float, float]:
    """Start a sweep of 10⁷ runs; seconds to its first stored run and the process tree's peak
    resident memory (MB) until 5 s after it; the sweep is then killed."""
    spec_file = tmp_path / "huge.yaml"
    spec_file.write_text(yaml.safe_dump({
        "name": "huge", "draws": 5_000_000, "base": {"arm": "free_hand", "duration": 0.5, "control_period": 0.01},
        "grid": {"law": ["rate", "acceleration"]}, "random": {"initial_error": "uniform_so3"}}))
    store = tmp_path / "huge.sqlite"
    process = _sweep("run", spec_file, "--store", store, "--workers", workers, "--quiet", start_new_session=True)
    start, first, peak = time.time(), None, 0
    try:
        while first is None or time.time() < first + 5.0:
            assert time.time() - start < limit_s and process.poll() is None, process.communicate()
            try:
                tree = [psutil.Process(process.pid), *psutil.Process(process.pid).children(recursive=True)]
                peak = max(peak, sum(p.memory_info().rss for p in tree))
            except psutil.Error:
                pass
            if first is None and store.exists():
                try:
                    db = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
                    if db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]:
                        first = time.time()
                    db.close()
                except sqlite3.Error:
                    pass
            time.sleep(0.2)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
    return first - start, peak / 1e6


@pytest.mark.slow
def test_ten_million_runs_start_at_once_in_bounded_memory_in_process(tmp_path):
    seconds, megabytes = _first_run_and_memory(tmp_path, workers=0, limit_s=60)
    print(f"10^7 runs in process: first stored after {seconds:.1f} s, peak RSS {megabytes:.0f} MB")
    assert megabytes < 400  # measured ~130 MB (Drake imported); planning all up front took 660 MB


@pytest.mark.slow
def test_ten_million_runs_start_at_once_in_bounded_memory_on_dask(tmp_path):
    seconds, megabytes = _first_run_and_memory(tmp_path, workers=2, limit_s=150)
    print(f"10^7 runs on 2 local workers: first stored after {seconds:.1f} s, peak RSS {megabytes:.0f} MB")
    assert megabytes < 1000  # client and 2 workers, measured ~500 MB; up front it was 1.9 GB


# ----------------------------------------------------------------------------- specs


def test_an_alias_chain_is_refused_quickly_not_expanded_forever(tmp_path):
    """Nine aliases, each a list of ten of the one before: a dozen lines of YAML, 10⁹ values
    (before: the spec's hash, labels and messages expanded it, for ever)."""
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 10)}]" for k in range(1, 9)]
    text = ("name: bomb\nbase:\n  arm: free_hand\n  junk:\n" + textwrap.indent("\n".join(lines), "    ")
            + "\ngrid:\n  Kp: *a8\n")
    spec_file = tmp_path / "bomb.yaml"
    spec_file.write_text(text)
    code = f"from qfb_drake.sweep.spec import load; s = load({str(spec_file)!r}); print(s.digest())"
    done = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=60)
    # refused by the YAML reader's node count before anything expands it (qfb_drake.run.yaml_input)
    assert done.returncode == 1 and "nodes once its aliases are expanded" in done.stderr, done.stderr[-500:]


def test_a_spec_that_contains_itself_or_lists_no_cases_is_refused(tmp_path):
    looped = tmp_path / "loop.yaml"
    looped.write_text("name: loop\nbase: &b {arm: free_hand, x: *b}\n")
    with pytest.raises(ValueError, match="alias refers to its own anchor"):
        load(looped)  # the YAML reader refuses it
    base = {"arm": "free_hand"}
    base["x"] = base  # the same from Python, where no YAML reader stands in between
    with pytest.raises(ValueError, match="contains itself"):
        from_dict(_spec(base=base))
    with pytest.raises(ValueError, match="'cases' is empty"):
        from_dict(_spec(cases=[]))
    assert from_dict(_spec(cases=None)).n_cases == 2  # left out: one case × the grid


# ----------------------------------------------------------------------------- reports


def test_two_stores_in_one_folder_keep_their_own_reports_and_no_stale_plot(tmp_path, capsys):
    drawn = from_dict({**_spec(executor="auto"), "random": {"initial_error": "uniform_so3"}})
    fixed = from_dict(_spec(executor="auto", draws=1))
    for name, spec in (("a", drawn), ("b", fixed)):
        run_sweep(spec, tmp_path / f"{name}.sqlite", progress=False)
        assert _cli("report", tmp_path / f"{name}.sqlite") == 0
    a, b = tmp_path / "a_report", tmp_path / "b_report"
    assert (a / "basin.png").is_file() and not (b / "basin.png").exists()  # b has no drawn error
    assert "| 2 |" in (a / "summary.md").read_text() and "| 1 |" in (b / "summary.md").read_text()
    assert not (tmp_path / "summary.md").exists()
    assert _cli("report", tmp_path / "b.sqlite", "--out", a) == 0  # b's report over a's
    assert not (a / "basin.png").exists() and (a / "summary.md").read_text() == (b / "summary.md").read_text()


def test_a_local_dask_sweep_ends_without_killing_its_workers(tmp_path):
    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(yaml.safe_dump(_spec()))
    process = _sweep("run", spec_file, "--store", tmp_path / "s.sqlite", "--workers", "2", "--quiet")
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert "still alive" not in err and "killing" not in err, err


def test_status_says_when_the_runs_load_xacro(tmp_path, capsys):
    """Expanding xacro runs code: a sweep whose runs load a xacro file says so in its status."""
    model = tmp_path / "arm.urdf.xacro"
    model.write_text('<robot name="a" xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="base"/></robot>\n')
    xacro_store, plain_store = tmp_path / "x.sqlite", tmp_path / "p.sqlite"
    open_store(xacro_store, from_dict(_spec(base={**FREE, "arm": str(model)}))).close()
    open_store(plain_store, from_dict(_spec())).close()
    assert _cli("status", xacro_store) == 0
    said = capsys.readouterr().out
    assert f"note: runs load xacro file {model}" in said and "runs the Python" in said
    assert _cli("status", plain_store) == 0
    assert "xacro" not in capsys.readouterr().out
