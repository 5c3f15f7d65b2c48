"""Writing a run's results: logs as .npz and .csv, the configuration as YAML."""

import csv
import hashlib
from pathlib import Path

import numpy as np
import yaml

from qfb_drake.run.config import RunStatus, save_run_yaml, to_yaml
from qfb_drake.run.simulate import SimulationResult


def save_logs(result: SimulationResult, folder, stem: str) -> dict:
    """Write ``stem.npz``, ``stem.csv`` and ``stem.yaml`` into ``folder``.

    ``stem.yaml`` is a run record (:func:`qfb_drake.run.config.save_run_yaml`): ``config:`` loads
    back with ``qfb --config stem.yaml`` and reruns the same numbers, ``run:`` says how the run
    ended, ``versions:`` what it ran on.

    The CSV has one row per logged sample; its columns start with
    ``t, dq_norm, deta, dq_W_x, dq_W_y, dq_W_z, phi, V, e_p_x, e_p_y, e_p_z, roll_err,
    pitch_err, yaw_err, K0_used`` and the joint positions ``q_<joint>``; angles in rad, lengths
    in m. The npz holds the same columns as arrays plus ``completed``, ``message`` and
    ``config_yaml``. A run that stopped before its first sample (e.g. singular at t = 0) has
    only the raw columns, with no rows.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = [n for n in result.ordered_names() if n in result.columns]  # none derived if empty
    files = {
        "npz": folder / f"{stem}.npz",
        "csv": folder / f"{stem}.csv",
        "yaml": folder / f"{stem}.yaml",
    }
    np.savez_compressed(
        files["npz"], **{n: result.columns[n] for n in names},
        completed=result.completed, message=result.message,
        config_yaml=to_yaml(result.config),
    )
    table = np.stack([result.columns[n] for n in names], axis=1) if len(result.t) else np.zeros((0, len(names)))
    with open(files["csv"], "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerow(names)
        np.savetxt(f, table, fmt="%.10g", delimiter=",")  # the same text as "{:.10g}", 3× faster
    save_run_yaml(files["yaml"], result.config,
                  RunStatus(result.completed, result.message, result.wall_time, result.simulated_time))
    if result.health is not None:  # the run's health record (qfb_drake.run.health), flat
        with open(files["yaml"], "a") as f:
            f.write(yaml.safe_dump({"health": result.health.to_dict()}, sort_keys=False,
                                   allow_unicode=True))
    return files


def file_sha256(path) -> str:
    """The SHA-256 of a file's bytes, as hex (read in blocks of 1 MiB)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def record_files(record, files) -> None:
    """Append to the run record ``record`` a ``files:`` block: the name, size and SHA-256 of
    each of ``files`` (paths beside it), so that the record says exactly what it describes."""
    listed = {path.name: {"bytes": path.stat().st_size, "sha256": file_sha256(path)}
              for path in map(Path, files)}
    with open(record, "a") as f:
        f.write(yaml.safe_dump({"files": listed}, sort_keys=False))


def load_csv(path) -> dict[str, np.ndarray]:
    """Read a log written by :func:`save_logs` back into columns (rejects NaN entries)."""
    path = Path(path)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty log file")
    header, body = rows[0], np.array(rows[1:], dtype=float) if len(rows) > 1 else np.zeros((0, len(rows[0])))
    if body.size and not np.all(np.isfinite(body)):
        bad = np.argwhere(~np.isfinite(body))[0]
        raise ValueError(f"{path}: non-finite value in column '{header[bad[1]]}' at data row {bad[0] + 1}")
    return {name: body[:, i] for i, name in enumerate(header)}
