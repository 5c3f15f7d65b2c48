"""What the store keeps of a run: its identity (index, case, draw, varied values), a failed
run's reason, and its health record's columns; the same for every executor."""

from __future__ import annotations

import json

from qfb_drake.sweep.spec import SweepSpec


def base_record(spec: SweepSpec, index: int) -> dict:
    """What identifies run ``index``: its index, case, draw and varied values."""
    case, draw = spec.locate(index)
    return {"idx": index, "case_index": case, "draw": draw, **spec.varied_values(index)}


def failed_record(spec: SweepSpec, index: int, reason: str) -> dict:
    return {**base_record(spec, index), "status": "failed", "error": reason}


def health_columns(health) -> dict:
    """The store's health columns from a run's RunHealth (qfb_drake.run.health), or None's."""
    if health is None:
        return {"health_status": None, "health": None}
    return {"health_status": health.status,
            "health": json.dumps(health.to_dict(), sort_keys=True, default=str)}
