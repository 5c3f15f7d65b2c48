r"""Sweep runs through the batch stepper: grouped into batches, stepped together, recorded.

:func:`run_batch` takes runs of a spec (a task of :mod:`qfb_drake.sweep.execute`), groups them
by everything but the per-run fields (:data:`~qfb_drake.sweep.batch_setup.PER_RUN`: the
initial error, the gains, the hysteresis, eq. 44's bound, the position offset, the start pose),
steps each group together (:func:`qfb_drake.sweep.stepper.simulate_batch`: the free hand, or an
arm at the kinematic joint level) and gives each run the record the diagram's executor gives
it, ``executor = batch``. ``wall_s`` is a run's whole cost: its group's configurations made and
checked, the arm loaded (once per process), the closed-form references, the stepping and the
records, divided among the group's runs.

The configurations of a group are made cheaply: the first read in full
(:func:`qfb_drake.run.config.from_dict`), the others that one with their per-run fields
replaced (and each validated, :func:`qfb_drake.sweep.batch_setup.check_shared`).
"""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np

from qfb_drake.run import config as cfg
from qfb_drake.sweep.batch_scope import case_unsupported, config_unsupported
from qfb_drake.sweep.batch_setup import PER_RUN
from qfb_drake.sweep.metrics import measure
from qfb_drake.sweep.records import base_record, failed_record, health_columns
from qfb_drake.sweep.stepper import BatchResult, simulate_batch

#: Columns the free-hand batch logs, as the diagram names them (any column the diagram logs
#: can be asked for: :func:`~qfb_drake.sweep.stepper.simulate_batch`'s ``keep``).
LOG_COLUMNS = ("deta", "h", "switch_count", "q_WE_w", "q_WE_x", "q_WE_y", "q_WE_z",
               "dq_W_x", "dq_W_y", "dq_W_z", "e0_W_x", "e0_W_y", "e0_W_z", "phi",
               "p_WE_x", "p_WE_y", "p_WE_z", "e_p_x", "e_p_y", "e_p_z",
               "w_WE_W_x", "w_WE_W_y", "w_WE_W_z", "v_WE_W_x", "v_WE_W_y", "v_WE_W_z", "K0_used")
#: What :func:`run_batch` keeps to measure the runs.
METRIC_COLUMNS = ("deta", "h", "switch_count", "q_WE_w", "q_WE_x", "q_WE_y", "q_WE_z")


def configs_of(members: list) -> list:
    """SimulationConfigs of ``members`` ((index, config mapping) sharing all but PER_RUN): the
    first read in full, the others the first with their per-run fields."""
    first = cfg.from_dict(members[0][1])
    out = [first]
    for _, data in members[1:]:
        changes = {k: data[k] for k in PER_RUN if k in data}
        for k in ("offset_angle_deg", "hysteresis", "deta_min"):
            if k in changes:
                changes[k] = float(changes[k])
        out.append(dataclasses.replace(first, **changes))
    return out


def groups(spec, indices) -> list[list]:
    """The runs ``indices`` as groups of ``(index, config mapping)`` that share every field but
    :data:`PER_RUN`."""
    out: dict[str, list] = {}
    for i in indices:
        data = spec.config_data(i)
        shared = json.dumps({k: v for k, v in data.items() if k not in PER_RUN}, sort_keys=True)
        out.setdefault(shared, []).append((i, data))
    return list(out.values())


def records_of(spec, members, result: BatchResult, wall: float) -> dict:
    """The records of ``members`` from their batch's ``result`` (``wall_s`` = ``wall``)."""
    records = {}
    for j, (i, _) in enumerate(members):
        if j in result.refused:  # bad input: the diagram path's failed record, its error
            records[i] = failed_record(spec, i, result.refused[j])
            continue
        m = result.samples[j]
        logs = {name: result.columns[name][:m, j] for name in METRIC_COLUMNS}
        q_WE = np.stack([logs[f"q_WE_{c}"] for c in "wxyz"], axis=1)
        completed = bool(result.completed[j])
        record = base_record(spec, i)
        if m == 0:  # stopped at t = 0: nothing logged to measure
            record.update(status="done", completed=False, message=result.messages[j], wall_s=wall,
                          executor="batch", **health_columns(result.health[j]))
        else:
            record.update(status="done", completed=completed, message=result.messages[j], wall_s=wall,
                          executor="batch", **health_columns(result.health[j]),
                          **measure(result.t[:m], logs["deta"], logs["h"], logs["switch_count"], q_WE,
                                    completed, spec.tolerance_deg))
        records[i] = record
    return records


def run_batch(spec, indices: list[int]) -> list[dict]:
    """The records of runs ``indices`` of ``spec`` (as :func:`qfb_drake.sweep.execute.run_diagram`
    gives them, ``executor = batch``; ``wall_s`` the whole cost, module docstring)."""
    records = {}
    for members in groups(spec, indices):
        start = time.perf_counter()
        try:
            result = simulate_batch(configs_of(members), keep=METRIC_COLUMNS)
        except Exception as e:  # the whole batch cannot run: each of its runs failed, with why
            for i, _ in members:
                records[i] = failed_record(spec, i, f"{type(e).__name__}: {e}")
            continue
        group = records_of(spec, members, result, 0.0)
        wall = (time.perf_counter() - start) / len(members)
        for record in group.values():
            record["wall_s"] = wall
        records.update(group)
    return [records[i] for i in indices]


__all__ = ["simulate_batch", "run_batch", "case_unsupported", "config_unsupported",
           "groups", "configs_of", "records_of", "BatchResult", "PER_RUN", "LOG_COLUMNS", "METRIC_COLUMNS"]
