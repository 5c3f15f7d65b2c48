"""Arm sweeps reuse one built diagram per structure and process (gains, initial error and
position offset through the Context): each run equals a fresh build of its configuration, and
a run's numbers do not depend on which runs the diagram served before."""

from __future__ import annotations

import numpy as np

from qfb_drake import simulate
from qfb_drake.sweep import execute
from qfb_drake.sweep.spec import from_dict

SPEC = {"name": "arm", "seed": 2, "draws": 3, "executor": "diagram",
        "base": {"arm": "t3_776", "duration": 1.0, "log_period": 0.05},
        "grid": {"feedback": ["quaternion", "euler"]},
        "random": {"initial_error": "uniform_so3", "K0": {"log_uniform": [0.1, 1.0]}}}
METRICS = ("completed", "converged", "total_rotation_deg", "final_angle_deg", "switches")


def _records(indices):
    execute._DIAGRAMS.clear()
    spec = from_dict(SPEC)
    return {i: execute.run_diagram(spec, i) for i in indices}


def test_one_diagram_serves_every_run_of_a_structure_and_order_does_not_matter():
    spec = from_dict(SPEC)
    forward = _records(range(spec.n_runs))
    assert len(execute._DIAGRAMS) == 1  # one structure: built once
    backward = _records(reversed(range(spec.n_runs)))
    for i in range(spec.n_runs):
        assert forward[i]["status"] == "done", forward[i]
        for name in METRICS + ("health_status", "health"):
            assert forward[i].get(name) == backward[i].get(name), (i, name)


def test_a_reused_diagram_gives_a_fresh_build_s_logs():
    spec = from_dict(SPEC)
    execute._DIAGRAMS.clear()
    for i in (0, 3, 5):
        config = spec.config(i)
        reused = simulate(config, built=execute.built_diagram_for(config))
        fresh = simulate(config)
        for name in ("dq_norm", "phi", "e_p_x", "q_joint5"):
            np.testing.assert_allclose(reused[name], fresh[name], rtol=0, atol=1e-12, err_msg=name)
        # The health monitor's closed form is the run's (K0, initial error), not the structure's.
        assert reused.health.closed_form and fresh.health.closed_form
        assert reused.health.status == fresh.health.status
        assert abs(reused.health.orientation_gap - fresh.health.orientation_gap) <= 1e-9
