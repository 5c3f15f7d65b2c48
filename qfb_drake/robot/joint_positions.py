"""q(0) of an arm's controlled joints from what a configuration gives: a list in plant order,
``{joint: angle}`` (the joints it does not name at the arm's registered start), or nothing (the
registered start)."""

from __future__ import annotations

import numpy as np


def _by_name(plant, q0: dict, arm, loaded) -> np.ndarray:
    """The plant's positions with the named joints set and the others at ``arm.q0``."""
    names = loaded.joint_names
    for name in q0:
        if name not in names and name not in loaded.locked:
            raise ValueError(
                f"config field 'q0': no joint named '{name}' in {arm.url}; controlled joints: "
                f"{list(names)}" + (f", locked: {list(loaded.locked)}" if loaded.locked else ""))
    missing = [name for name in names if name not in q0]
    if missing and len(arm.q0) != len(names):
        reason = "has no registered start pose" if not arm.q0 else (
            f"has a registered start of {len(arm.q0)} joints, not {len(names)}")
        raise ValueError(f"config field 'q0' does not name {', '.join(missing)}, and the arm {arm.url} "
                         f"{reason} to take them from; give every controlled joint")
    start = dict(zip(names, arm.q0, strict=True)) if missing else {}
    q = plant.GetPositions(plant.CreateDefaultContext()).copy()
    for name in names:
        q[plant.GetJointByName(name, loaded.model).position_start()] = float(q0.get(name, start.get(name)))
    return q


def configured_q0(plant, q0, arm, loaded) -> np.ndarray | None:
    """q(0) of the controlled joints (plant order = ``loaded.joint_names``) from ``q0``: a list
    in that order, or {joint: angle} (entries for locked joints are their lock values, used by
    the loader; joints not named start at the arm's registered ``arm.q0``, refused where there
    is none); empty: ``arm.q0``, or None when there is none. ValueError names a joint that is
    not there or a list of the wrong length."""
    names = loaded.joint_names
    if not len(q0) and not arm.q0:
        return None
    if isinstance(q0, dict):
        return _by_name(plant, q0, arm, loaded)
    q0 = q0 if len(q0) else list(arm.q0)
    if len(q0) != len(names):
        raise ValueError(
            f"config field 'q0' has {len(q0)} entries but the arm {arm.url} has {len(names)} "
            f"controlled joints, in this order: {', '.join(names)} (a list, or {{joint: angle}})")
    return np.asarray(q0, dtype=float)
