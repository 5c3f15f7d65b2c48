"""The measurements of one run, from its logs (the same for the diagram and the batch stepper).

* ``converged``: the run completed and the physical error angle φ = 2 acos|δη| is below the
  tolerance at T;
* ``t_converge``: the sample after the last one with φ at or above the tolerance
  (:func:`qfb_drake.output.analysis.settled_time`), NaN
  when not converged;
* ``total_rotation_deg``: the rotation the hand travelled (:func:`qfb_drake.output.analysis.total_rotation`);
* ``final_angle_deg``: φ(T); ``switches``: sign switches of the policy; ``deta0``: δη(0) before
  the policy's sign.
"""

from __future__ import annotations

import math

import numpy as np

from qfb_drake.output.analysis import settled_time, total_rotation

#: Metric columns of every record, in order.
METRICS = ("converged", "t_converge", "total_rotation_deg", "final_angle_deg", "switches", "deta0")


def measure(t, deta, h, switch_count, q_WE, completed: bool, tolerance_deg: float) -> dict:
    """The metrics (module docstring) of one run from its logged samples: times ``t``, the
    policy's δη, the sign h, the switch count and q_WE as an (N, 4) array."""
    t, deta = np.asarray(t, float), np.asarray(deta, float)
    phi = 2.0 * np.arccos(np.clip(np.abs(deta), 0.0, 1.0))
    tolerance = math.radians(tolerance_deg)
    converged = bool(completed and phi[-1] < tolerance)
    t_converge = settled_time(t, phi < tolerance) if converged else math.nan
    return {
        "converged": converged, "t_converge": t_converge,
        "total_rotation_deg": math.degrees(total_rotation(q_WE)),
        "final_angle_deg": math.degrees(float(phi[-1])), "switches": int(switch_count[-1]),
        "deta0": float(deta[0] * h[0]),
    }
