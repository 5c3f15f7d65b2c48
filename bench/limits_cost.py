"""The per-tick cost of the joint limits (issue 17): the same run with ``limits.enabled`` off
and on, where no limit is active and where they act.

One short run per case (``--duration``, 1 ms ticks); meant to be run under callgrind, whose
instruction count is exact and repeatable on a shared machine::

    valgrind --tool=callgrind --callgrind-out-file=/dev/null python bench/limits_cost.py CASE

with CASE one of the names in :data:`CASES`; the difference of two cases' "Collected" counts,
divided by the number of ticks, is the cost per tick of what differs (the diagram's build
differs by a few ports only). Without valgrind it prints the wall time of the run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from qfb_drake.run.config import JointLimitsConfig, SimulationConfig  # noqa: E402
from qfb_drake.run.simulate import simulate  # noqa: E402

TIGHT = dict(velocity=[0.3], position_margin=0.05)
CASES = {
    "t3_rate_off": dict(arm="t3_776", law="rate"),
    "t3_rate_on": dict(arm="t3_776", law="rate", limits=JointLimitsConfig(enabled=True)),
    "t3_rate_tight": dict(arm="t3_776", law="rate", K0=2.0, limits=JointLimitsConfig(enabled=True, **TIGHT)),
    "srs7_accel_off": dict(arm="srs7", law="acceleration"),
    "srs7_accel_on": dict(arm="srs7", law="acceleration", limits=JointLimitsConfig(enabled=True)),
    "srs7_accel_tight": dict(arm="srs7", law="acceleration", K0=4.0,
                             limits=JointLimitsConfig(enabled=True, acceleration=[2.0], **TIGHT)),
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("case", choices=sorted(CASES))
    p.add_argument("--duration", type=float, default=0.3)
    args = p.parse_args(argv)
    config = SimulationConfig(duration=args.duration, **CASES[args.case])
    start = time.perf_counter()
    result = simulate(config)
    print(f"{args.case}: {time.perf_counter() - start:.2f} s, {result.health.summary_line()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
