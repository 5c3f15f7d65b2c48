"""What run health costs per control tick: the health log (C++ VectorLogSink of the law's signals)
and the fold of its chunks, on the default run.

For each arm (``t3_776``, ``srs7``), ``simulate()`` of the section-V task (fused rate law, ideal
rate servos, 1 kHz) with the diagram as ``build_diagram`` builds it (``health``) and with the
health log replaced by a stand-in that adds no system and reads no ticks (``no_health``: no
health signals are logged or folded). Two measures:

* time: both variants of both arms interleaved for ``--repeats`` rounds, median (min–max) of
  µs per tick by wall clock and by CPU time (``process_time``, less hurt by other jobs);
* instructions (``--instructions``): each variant run under ``valgrind --tool=callgrind`` for
  two durations, (I(long) − I(short)) / ticks — exact and repeatable whatever the load.

    python bench/health_cost.py                    # ~1 min
    python bench/health_cost.py --instructions     # + ~10 min under valgrind

Benchmarks never assert speed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench_output import machine, write_result

ARMS = ("t3_776", "srs7")
VARIANTS = ("health", "no_health")
HERE = Path(__file__).resolve().parent


def _use_variant(variant: str) -> None:
    """Make the next build_diagram use the real health log or the stand-in."""
    import qfb_drake.run.diagram as diagram
    from qfb_drake.run.health_log import HealthLog
    from qfb_drake.run.health_signals import TickSignals
    import numpy as np

    class NoHealthLog:
        def __init__(self, *args, **kwargs):
            pass

        def read(self, context):
            return TickSignals(np.zeros(0), np.zeros((0, 1, 3)), np.zeros((0, 1)))

    diagram.HealthLog = HealthLog if variant == "health" else NoHealthLog


def run(arm: str, variant: str, duration: float) -> tuple[float, float]:
    """(wall, cpu) seconds of ``simulate`` on a built diagram (the build not counted)."""
    from qfb_drake import SimulationConfig, simulate
    from qfb_drake.run.diagram import build_diagram

    _use_variant(variant)
    config = SimulationConfig(arm=arm, duration=duration)
    built = build_diagram(config)
    start, cpu = time.perf_counter(), time.process_time()
    simulate(config, built=built)
    return time.perf_counter() - start, time.process_time() - cpu


def timings(duration: float, repeats: int) -> dict:
    ticks = duration / 1e-3
    samples = {(a, v): {"wall": [], "cpu": []} for a in ARMS for v in VARIANTS}
    for arm in ARMS:
        run(arm, "health", 0.2)  # warm up: imports, model parsing caches
    for _ in range(repeats):
        for arm in ARMS:
            for variant in VARIANTS:
                wall, cpu = run(arm, variant, duration)
                samples[(arm, variant)]["wall"].append(1e6 * wall / ticks)
                samples[(arm, variant)]["cpu"].append(1e6 * cpu / ticks)
    out = {}
    for arm in ARMS:
        row = {}
        for clock in ("wall", "cpu"):
            with_h, without = samples[(arm, "health")][clock], samples[(arm, "no_health")][clock]
            cost = [a - b for a, b in zip(with_h, without)]
            row[clock] = {name: (statistics.median(x), min(x), max(x))
                          for name, x in (("health", with_h), ("no_health", without), ("cost", cost))}
        out[arm] = row
    return out


def instructions(arm: str, variant: str, short: float = 0.5, long: float = 1.5) -> float:
    """Instructions per control tick under callgrind: (I(long) − I(short)) / ticks."""
    def count(duration: float) -> int:
        done = subprocess.run(
            ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable,
             __file__, "--serve", arm, variant, str(duration)], capture_output=True, text=True)
        line = next(x for x in done.stderr.splitlines() if "Collected" in x)
        return int(line.split()[-1])
    return (count(long) - count(short)) / ((long - short) / 1e-3)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--instructions", action="store_true")
    parser.add_argument("--serve", nargs=3, metavar=("ARM", "VARIANT", "DURATION"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve:
        arm, variant, duration = args.serve
        run(arm, variant, float(duration))
        return 0
    result = {"timings": timings(args.duration, args.repeats), "duration_s": args.duration,
              "repeats": args.repeats, "machine": machine()}
    for arm, row in result["timings"].items():
        for clock, values in row.items():
            text = ", ".join(f"{k} {m:.1f} ({lo:.1f}–{hi:.1f})" for k, (m, lo, hi) in values.items())
            print(f"{arm} µs/tick by {clock}: {text}")
    if args.instructions:
        counts = {arm: {v: instructions(arm, v) for v in VARIANTS} for arm in ARMS}
        for arm, c in counts.items():
            print(f"{arm} instructions/tick: health {c['health']:.0f}, no_health {c['no_health']:.0f}, "
                  f"cost {c['health'] - c['no_health']:.0f}")
        result["instructions"] = counts
    write_result(HERE / "results" / "health_cost.json", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
