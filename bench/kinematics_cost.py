"""Per-call cost of the two kinematics backends: MultibodyPlant vs zero-reference (numpy).

For each arm in qfb_drake.robot.arms.ARMS, on the same fixed random states (q, v), three pairs:

* ``pose+J``: the plant's SetPositions + CalcRelativeTransform + CalcJacobianSpatialVelocity
  vs ``zero_reference.evaluate(desc, q)`` (R_WE, p_WE, J);
* ``pose+J+bias``: the same plus SetVelocities, J v and CalcBiasSpatialAcceleration vs
  ``evaluate(desc, q, v)`` (adds V_WE = J v and J̇ v);
* ``system``: what the closed loop pays per input change: FixValue the ``estimated_state``
  input of HandKinematics / ZeroReferenceKinematics, then Eval every output port.

Each timing is a loop over the states, divided by their number (µs per call). The pair's two
sides are timed interleaved (A B A B ...) for ``--rounds`` rounds and the median is reported,
so slow drifts of the machine hit both alike. Benchmarks never assert speed.

    python bench/kinematics_cost.py            # prints a table, writes bench/results/kinematics_cost.json
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench_output import machine, write_result
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from qfb_drake.robot import zero_reference as zr  # noqa: E402
from qfb_drake.robot.arms import ARMS, load_arm  # noqa: E402
from qfb_drake.systems import HandKinematics, ZeroReferenceKinematics  # noqa: E402

HERE = Path(__file__).resolve().parent


def cases(arm: str, states: int, seed: int = 1988):
    """``{pair: (plant_call, zero_reference_call)}``; each call runs over all states once."""
    plant = MultibodyPlant(0.0)
    model = load_arm(plant, arm).model
    plant.Finalize()
    frame = plant.GetFrameByName(ARMS[arm].ee_frame, model)
    world = plant.world_frame()
    context = plant.CreateDefaultContext()
    desc = zr.from_plant(plant, frame, arm)
    n = desc.num_joints
    rng = np.random.default_rng(seed)
    qs = rng.uniform(-np.pi, np.pi, (states, n))
    vs = rng.uniform(-1.0, 1.0, (states, n))
    kV, origin = JacobianWrtVariable.kV, np.zeros(3)

    def plant_pose_J():
        for q in qs:
            plant.SetPositions(context, q)
            plant.CalcRelativeTransform(context, world, frame)
            plant.CalcJacobianSpatialVelocity(context, kV, frame, origin, world, world)

    def zrp_pose_J():
        for q in qs:
            zr.evaluate(desc, q)

    def plant_full():
        for q, v in zip(qs, vs):
            plant.SetPositions(context, q)
            plant.SetVelocities(context, v)
            plant.CalcRelativeTransform(context, world, frame)
            J = plant.CalcJacobianSpatialVelocity(context, kV, frame, origin, world, world)
            J @ v
            plant.CalcBiasSpatialAcceleration(context, kV, frame, origin, world, world)

    def zrp_full():
        for q, v in zip(qs, vs):
            zr.evaluate(desc, q, v)

    def system_call(system):
        sc = system.CreateDefaultContext()
        port = system.get_input_port()
        outputs = [system.get_output_port(i) for i in range(system.num_output_ports())]
        xs = np.hstack((qs, vs))

        def call():
            for x in xs:
                port.FixValue(sc, x)
                for out in outputs:
                    out.Eval(sc)
        return call

    return {
        "pose+J": (plant_pose_J, zrp_pose_J),
        "pose+J+bias": (plant_full, zrp_full),
        "system": (system_call(HandKinematics(plant, frame, with_velocity=True)),
                   system_call(ZeroReferenceKinematics(desc, with_velocity=True))),
    }


def measure(pair, states: int, rounds: int) -> tuple[float, float]:
    """Median µs per call of (plant, zero-reference), timed A B A B ... for ``rounds`` rounds."""
    for f in pair:  # warm up
        f()
    times = ([], [])
    for _ in range(rounds):
        for side, f in enumerate(pair):
            start = time.perf_counter()
            f()
            times[side].append((time.perf_counter() - start) / states * 1e6)
    return statistics.median(times[0]), statistics.median(times[1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=200, help="random states per timing loop")
    parser.add_argument("--rounds", type=int, default=31, help="interleaved repeats (median)")
    parser.add_argument("--out", default=str(HERE / "results" / "kinematics_cost.json"))
    args = parser.parse_args(argv)
    rows = []
    print(f"{'arm':<14} {'what':<12} {'plant µs':>9} {'zero-ref µs':>11} {'zero-ref/plant':>14}")
    for arm in ARMS:
        for what, pair in cases(arm, args.states).items():
            plant_us, zrp_us = measure(pair, args.states, args.rounds)
            rows.append({"arm": arm, "what": what, "plant_us": plant_us,
                         "zero_reference_us": zrp_us, "ratio": zrp_us / plant_us})
            print(f"{arm:<14} {what:<12} {plant_us:9.2f} {zrp_us:11.2f} {zrp_us / plant_us:14.2f}")
    result = {
        "what": "median microseconds per call, interleaved A B timing (bench/kinematics_cost.py)",
        "states": args.states, "rounds": args.rounds,
        **machine(), "processor": platform.processor() or platform.machine(), "rows": rows,
    }
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
