"""A sweep SIGKILLed again and again — at random instants and inside commits — and resumed ends
with exactly the planned runs, no duplicates, no corrupt record, and the numbers of an
uninterrupted sweep to the bit (wall time aside)."""

from __future__ import annotations

import os
import queue
import random
import signal
import sqlite3
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from qfb_drake.sweep import from_dict, read_records, run_sweep, status
from qfb_drake.sweep.store import COMMIT_SLEEP_ENV

ROOT = Path(__file__).resolve().parents[1]
SPEC = {
    "name": "kill", "seed": 2, "draws": 6, "executor": "diagram",
    "base": {"arm": "free_hand", "duration": 2.0, "control_period": 0.02, "log_period": 0.02, "K0": 1.0},
    "grid": {"law": ["rate", "acceleration"], "sign_policy": ["continuous", "hybrid"]},
    "random": {"initial_error": "uniform_so3", "Kw": {"log_uniform": [1.0, 4.0]}},
}  # 24 runs of ~40 ms, each committed in its own transaction


def _bits(value):
    return struct.pack("<d", value) if isinstance(value, float) else value


def _comparable(records):
    return [{k: _bits(v) for k, v in r.items() if k != "wall_s"} for r in records]


def _reader(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line.strip())


def _check_intact(store: Path, planned: int) -> int:
    db = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    try:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = db.execute("SELECT idx, status, total_rotation_deg, executor FROM runs").fetchall()
    finally:
        db.close()
    indices = [r[0] for r in rows]
    assert len(indices) == len(set(indices)) and all(0 <= i < planned for i in indices)
    assert all(r[1] == "done" and r[2] is not None and r[3] == "diagram" for r in rows)  # whole records
    return len(rows)


@pytest.mark.slow
def test_sigkill_at_any_instant_then_resume_is_bit_identical(tmp_path):
    spec_file = tmp_path / "kill.yaml"
    spec_file.write_text(yaml.safe_dump(SPEC, sort_keys=False))
    store = tmp_path / "killed.sqlite"
    env = dict(os.environ, PYTHONPATH=str(ROOT), **{COMMIT_SLEEP_ENV: "0.04"})
    command = [sys.executable, "-m", "qfb_drake.apps.sweep", "run", str(spec_file), "--store", str(store),
               "--workers", "0", "--quiet"]
    rng = random.Random(7)
    kills, mid_commit, counts = 0, 0, []
    for attempt in range(12):
        process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        lines: queue.Queue = queue.Queue()
        reader = threading.Thread(target=_reader, args=(process.stdout, lines), daemon=True)
        reader.start()
        if attempt >= 6:  # let it finish
            assert process.wait(timeout=120) == 0
            break
        # Wait for the first commit of this attempt (so the kill lands while runs are going on),
        # then kill inside a commit (attempts 0, 2, 4) or after a random delay (1, 3, 5).
        while True:
            line = lines.get(timeout=60)
            if line.startswith("commit-begin"):
                break
        if attempt % 2:
            time.sleep(rng.uniform(0.0, 0.3))
        else:
            while True:  # the next commit-begin: the process is now sleeping inside BEGIN…COMMIT
                line = lines.get(timeout=60)
                if line.startswith("commit-begin"):
                    break
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
        kills += 1
        reader.join(timeout=10)  # the pipe is closed: everything printed is in the queue
        rest = []
        while not lines.empty():
            rest.append(lines.get())
        last = ([line] + rest)[-1]
        mid_commit += last.startswith("commit-begin")  # killed between BEGIN and COMMIT
        counts.append(_check_intact(store, 24))
    print("kills", kills, "mid-commit", mid_commit, "done after each kill", counts)
    assert kills == 6 and mid_commit >= 3, (kills, mid_commit)
    assert counts == sorted(counts) and counts[-1] < 24  # progress kept, never all done early
    assert _check_intact(store, 24) == 24
    state = status(store)
    assert (state["planned"], state["done"], state["failed"], state["pending"]) == (24, 24, 0, 0)
    reference = tmp_path / "uninterrupted.sqlite"
    run_sweep(from_dict(SPEC), reference, progress=False)
    assert _comparable(read_records(store)) == _comparable(read_records(reference))
