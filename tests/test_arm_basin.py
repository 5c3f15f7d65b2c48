"""experiments/arm_basin.py (issue 16, point 5) in its ``--short`` mode: the start poses it draws,
its two sweeps through the batch stepper, and its table against the stores."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from qfb_drake.run.config import SimulationConfig
from qfb_drake.sweep import read_columns
from qfb_drake.sweep.batch_arm import arm_model

REPO = Path(__file__).resolve().parents[1]


def load():
    spec = importlib.util.spec_from_file_location("arm_basin", REPO / "experiments" / "arm_basin.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("arm", ["t3_776", "srs7"])
def test_start_poses_are_within_the_limits_and_well_conditioned(arm):
    """Checked with the plant's own Jacobian (not the batch kinematics the sampler uses)."""
    poses = load().start_poses(arm, 12, seed=3)
    model = arm_model(SimulationConfig(arm=arm))
    plant, frame, W = model.plant, model.frame_E, model.plant.world_frame()
    context = plant.CreateDefaultContext()
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert len(poses) == 12 and len({tuple(p) for p in poses}) == 12
    for q in poses:
        assert np.all(np.asarray(q) >= np.maximum(lower, -np.pi)) and np.all(np.asarray(q) <= np.minimum(upper, np.pi))
        plant.SetPositions(context, q)
        s = np.linalg.svd(plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3), W, W),
                          compute_uv=False)
        assert s[-1] / s[0] >= 0.05 - 1e-12


def test_short_study_writes_its_table_and_figures_from_the_stores(tmp_path):
    basin = load()
    assert basin.main(["--short", "--out", str(tmp_path), "--quiet"]) == 0
    for name in ("summary.md", "summary.csv", "basin.png", "times.png", "joint_rates.png", "wall_time.txt"):
        assert (tmp_path / name).is_file(), name
    rows = basin.summary_rows(basin.runs_of(tmp_path))
    assert len(rows) == 36 and all(r["runs"] == 2 for r in rows)  # 2 arms × 2 laws × 3 forms × 3 policies
    for arm in basin.ARMS:
        store = read_columns(tmp_path / f"{arm}.sqlite")
        assert set(store["executor"]) == {"batch"} and len(store["idx"]) == 36
        stopped = 100.0 * np.mean(~store["completed"].astype(bool))
        mine = [r for r in rows if r["arm"] == arm]
        assert np.mean([r["stopped_pct"] for r in mine]) == pytest.approx(stopped)
    assert "72 runs" in (tmp_path / "wall_time.txt").read_text()
