"""Where the fused control tick goes: floors, the tick's own cost, and a sampling profile.

For the section-V task on ``t3_776`` (1 kHz, 5 s simulated) it times, interleaved like
``control_loop.py``:

* ``kin_fused`` / ``ct_fused``: the fused resolved-rate loop, kinematic and computed torque;
* ``kin_floor`` / ``ct_floor``: the same diagrams with the fused law's tick replaced by a
  stand-in that only returns zero commands: what the simulator, the plant (under computed
  torque), InverseDynamics, the held command, the sign-memory event, the cache entry and the
  logger cost with no control computation; the difference is the tick's own cost;
* ``diffik`` / ``diffik_fixed_target`` and ``idc``: the Drake anchors of ``control_loop.py``;
* the per-tick pieces alone: the orientation error chain (qfb_drake.core.formulas on floats, as
  both implementations run it), and J⁺ applied to two right-hand sides
  by ``np.linalg.pinv`` and ``ResolvedInverse`` (exact, damped, exact + null-space term).

Then, when pyinstrument is installed (``pip install pyinstrument``; not a dependency), a
sampling profile of one run of each fused loop, printed as a call tree.

    python bench/profile_tick.py            # ~1 min; writes bench/results/profile_tick.json
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import control_loop as cl  # noqa: E402
from qfb_drake.systems import fused_resolved_motion  # noqa: E402


class _NoInverse:
    det_sign = 0.0

    @staticmethod
    def telemetry():
        return (1.0, 1.0, 0.0)


def _zero_tick(self, context, abstract_value):
    """Stand-in for FusedResolvedMotion._calc_tick: read the state input, command zero."""
    from pydrake.math import RigidTransform

    from qfb_drake.robot.hand_models import KinematicsSample

    tick = abstract_value.get_mutable_value()
    tick.x = self._input.Eval(context)
    zero, zero6 = np.zeros(self._nv), np.zeros(6)
    tick.sample = KinematicsSample(RigidTransform(), np.zeros((6, self._nv)), zero6, zero6)
    tick.q_WE, tick.deta, tick.h, tick.switches, tick.sign = (1.0, 0.0, 0.0, 0.0), 1.0, 1.0, 0.0, 1.0
    tick.dq_D = tick.dq_W = tick.e0 = tick.e_p = (0.0, 0.0, 0.0)
    tick.inverse = _NoInverse()
    tick.commands.update(velocity_command=zero, acceleration_feedforward=zero,
                         desired_acceleration=zero)


def floor_case(name, config):
    """``cl.qfb_case`` built while the fused tick is the zero stand-in (the ValueProducer keeps
    the method it was given, so restoring the class afterwards leaves this diagram as built)."""
    real = fused_resolved_motion.FusedResolvedMotion._calc_tick
    fused_resolved_motion.FusedResolvedMotion._calc_tick = _zero_tick
    try:
        case = cl.qfb_case(name, config)
    finally:
        fused_resolved_motion.FusedResolvedMotion._calc_tick = real
    case.check = "(zero commands)"
    return case


def pieces(rounds: int = 15, calls: int = 2000) -> dict:
    """µs per call of the per-tick pieces, variants timed A B A B: the orientation error chain
    (:mod:`qfb_drake.core.formulas` on floats, as both implementations run it), and J⁺ for two
    right-hand sides: ``np.linalg.pinv``, the exact and the damped ResolvedInverse (one SVD),
    and the exact one plus the null-space term (n = 7)."""
    from pydrake.math import RigidTransform, RotationMatrix

    from qfb_drake.core import formulas as fm
    from qfb_drake.core import quaternion as quat
    from qfb_drake.core.inverse import InverseSettings, JointRanges, ResolvedInverse, joint_centring_gradient

    rng = np.random.default_rng(0)
    X = RigidTransform(RotationMatrix(quat.to_rotation_matrix(quat.from_axis_angle([1, 2, 3], 1.0))),
                       [1.0, 2.0, 3.0])
    qf_WD = tuple(quat.from_axis_angle([0, 0, 1], 0.3).tolist())
    qf_prev = tuple(quat.from_axis_angle([1, 2, 3], 1.0).tolist())

    def error_floats():
        q = fm.nearest_sign(quat.from_rotation_matrix_floats(X.GetAsMatrix34().tolist()), qf_prev)
        deta, _, dq_W, _ = fm.signed_error(fm.SHORTEST, qf_WD, q, 1.0)
        fm.feedback(fm.QUATERNION, deta, dq_W)

    pairs = {"orientation error (formulas on floats)": (error_floats,)}
    exact, damped = InverseSettings(), InverseSettings(damped=True)
    for n in (6, 7):
        J, V, A = rng.normal(size=(6, n)), rng.normal(size=6), rng.normal(size=6)
        ranges = JointRanges(-np.ones(n) * 2.0, np.ones(n) * 2.0)
        q = rng.uniform(-1.0, 1.0, size=n)
        variants = [
            lambda J=J, V=V, A=A: (np.linalg.pinv(J) @ V, np.linalg.pinv(J) @ A),
            lambda J=J, V=V, A=A: (lambda inv: (inv.solve(V), inv.solve(A)))(ResolvedInverse(J, exact)),
            lambda J=J, V=V, A=A: (lambda inv: (inv.solve(V), inv.solve(A)))(ResolvedInverse(J, damped)),
        ]
        label = f"J+ V and J+ A, n = {n}: pinv / exact / damped"
        if n > 6:
            variants.append(lambda J=J, V=V, A=A, q=q, ranges=ranges: (lambda inv: (
                inv.solve(V) + inv.project(0.5 * joint_centring_gradient(q, ranges)), inv.solve(A)))(
                    ResolvedInverse(J, exact)))
            label += " / exact + null space"
        pairs[label] = tuple(variants)
    out = {}
    for name, functions in pairs.items():
        times = [[] for _ in functions]
        for _ in range(rounds):
            for k, f in enumerate(functions):
                start = time.perf_counter()
                for _ in range(calls):
                    f()
                times[k].append((time.perf_counter() - start) / calls * 1e6)
        out[name] = [cl.stats(t) for t in times]
        print(f"  {name:<66} " + "  /  ".join(cl.fmt(t, digits=2) for t in out[name]))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(HERE / "results" / "profile_tick.json"))
    args = parser.parse_args(argv)
    logging.getLogger("drake").setLevel(logging.ERROR)
    d, arm = args.duration, "t3_776"
    kin = cl.section_v_config(arm, "fused", duration=d)
    ct = cl.section_v_config(arm, "fused", joint_level="computed_torque", duration=d)
    reference = cl.joint_trajectory(cl.section_v_config(
        arm, "fused", joint_level="computed_torque", duration=d, log_period=cl.TICK))
    cases = [
        cl.qfb_case("kin_fused", kin), floor_case("kin_floor", kin),
        cl.diffik_case("diffik", arm, None, kin.log_period),
        cl.diffik_case("diffik_fixed_target", arm, None, kin.log_period, fixed_target=True),
        cl.qfb_case("ct_fused", ct), floor_case("ct_floor", ct),
        cl.idc_case("idc", arm, reference, ct),
    ]
    load = os.getloadavg()
    cl.interleaved(cases, d, args.repeats, arm)
    rows = {c.name: cl.summary(c, d)["us_per_tick"] for c in cases}
    print(f"\nµs per tick, median (min–max) of {args.repeats} interleaved rounds, load {load}:")
    for name, s in rows.items():
        print(f"  {name:<22} {cl.fmt(s):>24}")
    diff = {
        "kin_tick_own": [a - b for a, b in zip(cases[0].times, cases[1].times)],
        "ct_tick_own": [a - b for a, b in zip(cases[4].times, cases[5].times)],
    }
    for name, values in diff.items():
        rows[name] = cl.stats([v / (d / cl.TICK) * 1e6 for v in values])
        print(f"  {name:<22} {cl.fmt(rows[name]):>24}   (fused − floor, per round)")
    print("\nper-tick pieces, µs per call, median (min–max), variants in order:")
    piece_rows = pieces()
    profiles = {}
    try:
        from pyinstrument import Profiler
    except ImportError:
        print("\n(pyinstrument not installed: no sampling profile)")
    else:
        for case in (cases[0], cases[4]):
            simulator = case.prepare()
            profiler = Profiler(interval=0.0002)
            profiler.start()
            simulator.AdvanceTo(d)
            profiler.stop()
            text = profiler.output_text(unicode=True, color=False)
            profiles[case.name] = text
            print(f"\nsampling profile of {case.name} ({d:g} s simulated; times in s, inflated by "
                  f"the sampler; '[self] profile_tick.py' is time inside Drake's C++):\n{text}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M"), "load_average": load,
                               "duration_s": d, "us_per_tick": rows, "pieces_us": piece_rows,
                               "profiles": profiles},
                              indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
