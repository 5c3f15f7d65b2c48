"""A run's results are never half-written or mixed (issue 19, point 5): ``--out`` is checked
before the run; a full disk, a kill or a second run at once leaves the folder as it was or
refused; the record (``run.yaml``) lists every other file with its SHA-256, which the tests
check against the files; an earlier run's files the new run does not write are removed."""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from qfb_drake.apps.cli import main
from qfb_drake.output.publish import LOCK_NAME, STAGE_PREFIX, OutputError, OutputFolder
from qfb_drake.output.run_folder import run_to_folder
from qfb_drake.run.config import SimulationConfig

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["--duration", "0.2", "--log-period", "0.02", "--quiet"]


def _qfb(*args, **kwargs) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "qfb_drake.apps.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def _checked(folder: Path) -> dict:
    """The record's files block, after checking every listed file's size and SHA-256 and that
    the folder holds nothing else but the lock."""
    record = yaml.safe_load((folder / "run.yaml").read_text())
    listed = record["files"]
    for name, entry in listed.items():
        data = (folder / name).read_bytes()
        assert len(data) == entry["bytes"] and hashlib.sha256(data).hexdigest() == entry["sha256"], name
    assert {p.name for p in folder.iterdir()} == set(listed) | {"run.yaml", LOCK_NAME}
    return record


def test_out_on_a_file_or_under_a_file_is_refused_before_the_run(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    for out in (afile, afile / "run"):
        assert main(["--out", str(out), *QUICK]) == 2
        captured = capsys.readouterr()
        assert str(out) in captured.err and "internal error" not in captured.err
        assert "simulated" not in captured.out  # nothing ran
    assert afile.read_text() == "not a folder"


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder this process cannot write: a read-only tmpfs for root (who ignores permissions;
    skipped where mounting is not allowed), else a folder without write permission."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)],
                             capture_output=True).returncode == 0
    if not mounted:
        pytest.skip("root, and mounting a read-only tmpfs is not allowed here")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_read_only_out_is_refused_before_the_run(read_only_folder, capsys):
    assert main(["--out", str(read_only_folder / "run"), *QUICK]) == 2
    captured = capsys.readouterr()
    assert str(read_only_folder) in captured.err and "cannot be written" in captured.err
    assert "simulated" not in captured.out
    with pytest.raises(OutputError, match="cannot be written"):
        OutputFolder(read_only_folder)


def test_a_full_disk_leaves_the_previous_result_whole(tmp_path):
    """RLIMIT_FSIZE makes every write past 400 kB fail (EFBIG, as a full disk fails with
    ENOSPC): the replay (~2 MB) cannot be written. The run ends as a user error naming the
    folder, and the folder keeps the previous run's files, each matching its record."""
    out = tmp_path / "run"
    assert main(["--out", str(out), *QUICK]) == 0
    before = _checked(out)
    assert "run_replay.html" in before["files"]

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails instead of the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    process = _qfb("--out", str(out), *QUICK, "--offset-angle-deg", "30", preexec_fn=small_files)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 2, stderr
    assert f"could not write the results into {out}" in stderr and "left as it was" in stderr
    assert "internal error" not in stderr and "Traceback" not in stderr
    assert _checked(out) == before
    assert not list(out.glob(STAGE_PREFIX + "*"))


def test_two_runs_into_one_folder_at_once_the_second_is_refused(tmp_path):
    out = tmp_path / "run"
    first = _qfb("--out", str(out), "--duration", "3", "--realtime-rate", "1", "--quiet")
    deadline = time.time() + 120
    while not list(out.glob(STAGE_PREFIX + "*")):  # the first holds the folder
        assert time.time() < deadline and first.poll() is None, first.communicate()
        time.sleep(0.05)
    second = _qfb("--out", str(out), *QUICK)
    _, err = second.communicate(timeout=300)
    assert second.returncode == 2 and "in use by another run" in err and str(out) in err
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    record = _checked(out)
    assert record["config"]["duration"] == 3.0  # the first run's files, all of them


def test_a_killed_run_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "run"
    assert main(["--out", str(out), *QUICK]) == 0
    before = _checked(out)
    process = _qfb("--out", str(out), "--duration", "30", "--realtime-rate", "1", "--quiet")
    deadline = time.time() + 120
    while not list(out.glob(STAGE_PREFIX + "*")):
        assert time.time() < deadline and process.poll() is None, process.communicate()
        time.sleep(0.05)
    time.sleep(1.0)  # simulating, some files possibly staged
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=60)
    assert list(out.glob(STAGE_PREFIX + "*"))  # its staging folder, never published
    before_names = {p.name for p in out.iterdir() if not p.name.startswith(STAGE_PREFIX)}
    assert before_names == set(before["files"]) | {"run.yaml", LOCK_NAME}
    assert _record_files(out) == before["files"]
    assert main(["--out", str(out), *QUICK, "--offset-angle-deg", "20"]) == 0  # the lock died with it
    assert _checked(out)["config"]["offset_angle_deg"] == 20.0  # and the stale staging folder is gone


def _record_files(folder: Path) -> dict:
    return yaml.safe_load((folder / "run.yaml").read_text())["files"]


def test_a_later_run_removes_the_files_it_does_not_write(tmp_path):
    folder = tmp_path / "run"
    first = run_to_folder(SimulationConfig(duration=0.1), folder, "run", "with replay", progress=False)
    assert "html" in first.extras["files"] and (folder / "run_replay.html").is_file()
    (folder / "notes.txt").write_text("mine")  # not the run's: kept
    later = run_to_folder(SimulationConfig(duration=0.1), folder, "run", "no replay", replay=False,
                          progress=False)
    assert "html" not in later.extras["files"] and not (folder / "run_replay.html").exists()
    assert "run_replay.html" not in (folder / "index.html").read_text()
    assert (folder / "notes.txt").read_text() == "mine"
    shutil.move(folder / "notes.txt", tmp_path / "notes.txt")
    _checked(folder)
