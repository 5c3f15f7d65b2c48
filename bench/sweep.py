"""Sweep throughput: runs per second per core, batch stepper and diagram, 1 and 2 workers.

Measured side by side in one run of this script (a shared machine drifts; the numbers of one
run are comparable with each other):

1. **free hand**, the Monte Carlo's run (30 s at a 10 ms control period, 3000 ticks, rate and
   acceleration laws): today's cost, ``simulate()`` per run (the Drake diagram, built per run),
   against the batch stepper (:mod:`qfb_drake.sweep.batch`, 200 runs of one case per task);
   in this process, then through :func:`qfb_drake.sweep.run_sweep` (store writes included) on a
   local Dask cluster of 1 and 2 worker processes (started and warmed up outside the timing);
2. **T3 section V** (the ``t3_776`` arm, eq. 20 with ideal rate servos, 1 ms control, the
   default fused diagram), ``duration`` s per run: ``simulate()`` per run (so the per-run
   overhead, building the diagram, is included and also timed alone), 1 and 2 workers; and two
   plain Python loops doing the same task with the same formula functions
   (:mod:`qfb_drake.core.formulas`, :mod:`qfb_drake.core.laws`): one over Drake's MultibodyPlant
   kinematics, one over Pinocchio's (the issue's peer), if ``pinocchio`` can be imported (or
   found in ``--pinocchio-site``). Their final joint positions are compared with the diagram's.

Runs per second per core = runs / wall time / workers. Writes ``bench/results/sweep.json``.

    python bench/sweep.py                 # ~3 min on 2 cores
    python bench/sweep.py --quick         # fewer runs (~1 min)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import site
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_output import machine, write_result

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qfb_drake.core import formulas as f  # noqa: E402
from qfb_drake.core import laws  # noqa: E402
from qfb_drake.run.config import SimulationConfig  # noqa: E402
from qfb_drake.run.controller import inverse_settings, law_gains  # noqa: E402
from qfb_drake.run.diagram import build_diagram  # noqa: E402
from qfb_drake.core.inverse import ResolvedInverse  # noqa: E402
from qfb_drake.core.quaternion import from_rotation_matrix_floats  # noqa: E402
from qfb_drake.run.simulate import simulate  # noqa: E402
from qfb_drake.sweep import from_dict, run_sweep  # noqa: E402
from qfb_drake.sweep.batch import run_batch  # noqa: E402

FREE_HAND = {"arm": "free_hand", "duration": 30.0, "control_period": 0.01, "log_period": 0.02, "K0": 1.0}


def free_hand_spec(law: str, draws: int, executor: str) -> dict:
    return {"name": f"bench_free_hand_{law}", "seed": 0, "draws": draws, "executor": executor,
            "base": {**FREE_HAND, "law": law},
            "grid": {"feedback": ["quaternion", "euler"], "sign_policy": ["continuous", "shortest", "hybrid"]},
            "random": {"initial_error": "uniform_so3"}}


def t3_spec(duration: float, draws: int) -> dict:
    return {"name": "bench_t3", "seed": 0, "draws": draws, "executor": "diagram",
            "base": {"arm": "t3_776", "duration": duration},
            "random": {"K0": {"log_uniform": [0.1, 0.4]}}}


def _timed(fn):
    start = time.perf_counter()
    value = fn()
    return time.perf_counter() - start, value


def bench_free_hand_in_process(runs_diagram: int, runs_batch: int) -> list[dict]:
    rows = []
    for law in ("rate", "acceleration"):
        spec = from_dict(free_hand_spec(law, runs_batch, "batch"))
        diagram = [simulate(spec.config(i)).wall_time for i in range(runs_diagram)]  # warm + timed
        wall, _ = _timed(lambda: [simulate(spec.config(i)) for i in range(runs_diagram)])
        indices = [i for i in range(spec.n_runs) if spec.locate(i)[0] == 1][:runs_batch]  # one case
        run_batch(spec, indices[:10])  # warm up
        batch_wall, _ = _timed(lambda: run_batch(spec, indices))
        per_run_diagram = wall / runs_diagram
        per_run_batch = batch_wall / len(indices)
        rows.append({"law": law, "diagram_s_per_run": per_run_diagram,
                     "diagram_advance_s_per_run": float(np.median(diagram)),
                     "batch_runs": len(indices), "batch_s_per_run": per_run_batch,
                     "speedup": per_run_diagram / per_run_batch,
                     "diagram_us_per_tick": 1e6 * per_run_diagram / 3000,
                     "batch_us_per_run_tick": 1e6 * per_run_batch / 3000})
        print(f"free hand, {law}: simulate() {per_run_diagram:.3f} s/run, batch {1e3 * per_run_batch:.2f} ms/run "
              f"({len(indices)} runs), {per_run_diagram / per_run_batch:.0f}x", flush=True)
    return rows


def bench_sweeps(args) -> list[dict]:
    """run_sweep on local Dask clusters of 1 and 2 processes, store writes included."""
    from dask.distributed import Client, LocalCluster

    rows = []
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, processes=True, threads_per_worker=1, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.run(lambda: __import__("qfb_drake.sweep.batch") and __import__("qfb_drake.run.simulate"))
            cases = (
                ("free hand, batch", free_hand_spec("rate", args.free_hand_draws * workers, "batch")),
                ("free hand, simulate()", free_hand_spec("rate", args.free_hand_diagram_draws * workers, "diagram")),
                ("T3 section V, simulate()", t3_spec(args.t3_duration, args.t3_runs * workers)),
            )
            for name, data in cases:
                spec = from_dict(data)
                with tempfile.TemporaryDirectory() as folder:
                    wall, state = _timed(lambda: run_sweep(spec, Path(folder) / "s.sqlite", client=client,
                                                           progress=False))
                assert state["done"] == spec.n_runs, state
                rate = spec.n_runs / wall / workers
                rows.append({"case": name, "workers": workers, "runs": spec.n_runs, "wall_s": wall,
                             "runs_per_s_per_core": rate})
                print(f"{name}: {workers} worker(s), {spec.n_runs} runs in {wall:.1f} s: "
                      f"{rate:.3g} runs/s per core", flush=True)
    return rows


# ------------------------------------------------------------------------------- T3 loops


class DrakeKinematics:
    """X_WE and J (Drake order [ω; v]) from Drake's MultibodyPlant."""

    def __init__(self, built):
        from pydrake.multibody.tree import JacobianWrtVariable

        self.plant = built.plant
        self.frame = self.plant.GetFrameByName(built.config.ee_frame or built.arm.ee_frame)
        self.context = self.plant.CreateDefaultContext()
        self.wrt = JacobianWrtVariable.kV
        self.zero = np.zeros(3)

    def __call__(self, q):
        plant, context, frame, W = self.plant, self.context, self.frame, self.plant.world_frame()
        plant.SetPositions(context, q)
        X = plant.CalcRelativeTransform(context, W, frame)
        J = plant.CalcJacobianSpatialVelocity(context, self.wrt, frame, self.zero, W, W)
        return X.GetAsMatrix34().tolist(), J


class PinocchioKinematics:
    """The same from Pinocchio (its Jacobian is [v; ω]: reordered to Drake's)."""

    def __init__(self, urdf: Path, frame: str):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.frame = self.model.getFrameId(frame)
        self.rows = [3, 4, 5, 0, 1, 2]
        # URDF continuous joints are (cos θ, sin θ) in Pinocchio's configuration
        self.circular = [model_joint.nq == 2 for model_joint in list(self.model.joints)[1:]]

    def configuration(self, q):
        out = []
        for theta, circular in zip(q.tolist(), self.circular):
            out.extend((math.cos(theta), math.sin(theta)) if circular else (theta,))
        return np.array(out)

    def __call__(self, q):
        pin, model, data = self.pin, self.model, self.data
        q = self.configuration(q)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, self.frame)
        M = data.oMf[self.frame]
        J = pin.computeFrameJacobian(model, data, q, self.frame, pin.LOCAL_WORLD_ALIGNED)[self.rows]
        R, p = M.rotation.tolist(), M.translation.tolist()
        return [R[0] + [p[0]], R[1] + [p[1]], R[2] + [p[2]]], J


def rate_loop(built, kinematics, ticks: int) -> np.ndarray:
    """Eq. 20 with ideal rate servos, one control tick per iteration, the same formula
    functions as the diagram's laws (qfb_drake.core.formulas, qfb_drake.core.laws). Returns q(T)."""
    config = built.config
    gains = law_gains(config, built.plant.num_velocities())
    settings = inverse_settings(config)
    path = built.trajectory._path  # the section-V circle the diagram follows
    q_WD = tuple(built.q_WD0.tolist())
    policy, form, h_ctrl = config.sign_policy, config.feedback, config.control_period
    q = built.q0.copy()
    rows, _ = kinematics(q)
    memory = from_rotation_matrix_floats(rows)
    h = f.initial_sign(policy, f.quaternion_error(q_WD, memory)[0])
    switches = 0.0
    zero = (0.0, 0.0, 0.0)
    for k in range(ticks):
        rows, J = kinematics(q)
        q_WE = f.nearest_sign(from_rotation_matrix_floats(rows), memory)
        deta, dq_D, dq_W, sign = f.signed_error(policy, q_WD, q_WE, h)
        e0 = f.feedback(form, deta, dq_W)
        p_d, v_d, _ = path(k * h_ctrl)
        e_p = f.position_error((rows[0][3], rows[1][3], rows[2][3]), p_d.tolist())
        qdot = laws.rate_command(ResolvedInverse(J, settings), (*zero, *v_d.tolist()), e0, e_p, gains)
        h, switches = f.sign_memory_update(policy, config.hysteresis, sign * deta, h, switches)
        memory = q_WE
        q = q + qdot * h_ctrl
    return q


def bench_t3_loops(duration: float, pinocchio_site: str | None) -> dict:
    config = SimulationConfig(arm="t3_776", duration=duration, log_period=duration)
    built = build_diagram(config)
    ticks = int(round(duration / config.control_period))
    build_times = [_timed(lambda: build_diagram(config))[0] for _ in range(3)]
    result = simulate(config)
    q_diagram = result.joint_positions()[-1]
    out = {"duration_s": duration, "ticks": ticks, "build_diagram_s": float(np.median(build_times)),
           "diagram_s_per_run": result.wall_time, "diagram_us_per_tick": 1e6 * result.wall_time / ticks}
    wall, q = _timed(lambda: rate_loop(built, DrakeKinematics(built), ticks))
    out.update(drake_loop_us_per_tick=1e6 * wall / ticks,
               drake_loop_max_joint_difference=float(np.max(np.abs(q - q_diagram))))
    if pinocchio_site:
        site.addsitedir(pinocchio_site)
    try:
        kinematics = PinocchioKinematics(ROOT / "models" / "t3_776.urdf", built.arm.ee_frame)
    except ImportError as e:
        out["pinocchio"] = f"not measured: {e}"
    else:
        wall, q = _timed(lambda: rate_loop(built, kinematics, ticks))
        out.update(pinocchio=kinematics.pin.__version__, pinocchio_loop_us_per_tick=1e6 * wall / ticks,
                   pinocchio_loop_max_joint_difference=float(np.max(np.abs(q - q_diagram))))
    print("T3 section V:", json.dumps(out), flush=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--pinocchio-site", default=os.environ.get("QFB_PINOCCHIO_SITE"),
                        help="a folder with pinocchio installed (pip install --target …)")
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "sweep.json"))
    args = parser.parse_args(argv)
    args.free_hand_draws = 20 if args.quick else 100  # × 6 cases per worker
    args.free_hand_diagram_draws = 1 if args.quick else 2
    args.t3_duration = 5.0 if args.quick else 10.0
    args.t3_runs = 2 if args.quick else 3
    t0 = time.perf_counter()
    free_hand = bench_free_hand_in_process(2 if args.quick else 4, 200 if args.quick else 600)
    t3 = bench_t3_loops(args.t3_duration, args.pinocchio_site)
    sweeps = bench_sweeps(args)
    import dask

    results = {"free_hand_in_process": free_hand, "t3_section_v": t3, "sweeps": sweeps,
               "machine": {**machine(), "dask": dask.__version__},
               "bench_wall_s": time.perf_counter() - t0}
    write_result(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
