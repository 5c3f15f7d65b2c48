"""q(0) of an arm's controlled joints from what a configuration gives: a list in plant order,
``{joint: angle}``, or the arm's registered start."""

from __future__ import annotations

import numpy as np


def configured_q0(plant, q0, arm, loaded) -> np.ndarray | None:
    """q(0) of the controlled joints (plant order = ``loaded.joint_names``) from ``q0`` (a list,
    or {joint: angle} with the other joints at 0), else the arm's registered start
    (``arm.q0``); None when there is neither. ValueError names a joint that is not there or a
    list of the wrong length."""
    names = loaded.joint_names
    if q0 is None and not arm.q0:
        return None
    q0 = q0 if q0 is not None else list(arm.q0)
    if isinstance(q0, dict):
        q = plant.GetPositions(plant.CreateDefaultContext()).copy()
        for name, value in q0.items():
            if name in loaded.locked:
                continue  # its lock value (qfb_drake.robot.loading)
            if name not in names:
                raise ValueError(
                    f"config field 'q0': no joint named '{name}' in {arm.url}; controlled joints: "
                    f"{list(names)}" + (f", locked: {list(loaded.locked)}" if loaded.locked else ""))
            q[plant.GetJointByName(name, loaded.model).position_start()] = float(value)
        return q
    if len(q0) != len(names):
        raise ValueError(
            f"config field 'q0' has {len(q0)} entries but the arm {arm.url} has {len(names)} "
            f"controlled joints, in this order: {', '.join(names)} (a list, or {{joint: angle}})")
    return np.asarray(q0, dtype=float)
