"""Sweeps: a base configuration and the fields that vary, run anywhere, stored safely.

* :mod:`~qfb_drake.sweep.spec` — the YAML spec (grids, cases, random draws) and its hash;
* :mod:`~qfb_drake.sweep.store` — SQLite store (WAL, one transaction per run), CSV, arrays;
* :mod:`~qfb_drake.sweep.execute` — in process, local Dask cluster or a running one;
* :mod:`~qfb_drake.sweep.batch` — runs through the batch stepper (:mod:`~qfb_drake.sweep.stepper`:
  N runs of the free hand or of one arm at the kinematic level per tick, numpy arrays over runs;
  what it can take: :mod:`~qfb_drake.sweep.batch_scope`);
* :mod:`~qfb_drake.sweep.metrics`, :mod:`~qfb_drake.sweep.report` — per-run measurements,
  per-case tables and figures;
* :mod:`~qfb_drake.apps.sweep` — ``qfb sweep run | status | export | report``.
"""

from qfb_drake.sweep.execute import run_sweep
from qfb_drake.sweep.spec import SweepSpec, from_dict, load
from qfb_drake.sweep.store import export_csv, read_columns, read_records, status

__all__ = ["SweepSpec", "load", "from_dict", "run_sweep", "status", "read_columns", "read_records",
           "export_csv"]
