"""The default run's cost, before and after: ``simulate(SimulationConfig(duration=D))`` of each
checkout, timed side by side (issue 8: "bench/ shows the default run's cost before and after").

Each ``--checkout DIR`` runs in a worker process of its own with its ``qfb_drake`` imported from
DIR, on that checkout's defaults (section V on the T3-776-like arm, 1 kHz; before the change the
default was ``implementation: modular`` with no health monitor, after it is ``fused`` with the
per-tick health monitor). The workers take turns, A B A B …, for ``--repeats`` rounds; reported:
median and min–max wall time of the whole ``simulate()`` call (build included) and µs per
control tick.

    python bench/default_run.py --checkout /path/to/old --checkout .   # writes bench/results/default_run.json

Benchmarks never assert speed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

WORKER = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
from qfb_drake import SimulationConfig, simulate
simulate(SimulationConfig(duration=0.5))  # warm up imports and caches
for line in sys.stdin:
    duration = float(line)
    start = time.perf_counter()
    result = simulate(SimulationConfig(duration=duration))
    wall = time.perf_counter() - start
    assert result.completed, result.message
    print(wall, flush=True)
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkout", action="append", required=True, help="a qfb_drake source tree")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "default_run.json"))
    args = parser.parse_args(argv)
    workers = {c: subprocess.Popen([sys.executable, "-c", WORKER, str(Path(c).resolve())],
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
               for c in args.checkout}
    walls = {c: [] for c in args.checkout}
    for _ in range(args.repeats):
        for c, worker in workers.items():
            worker.stdin.write(f"{args.duration}\n")
            worker.stdin.flush()
            walls[c].append(float(worker.stdout.readline()))
    for worker in workers.values():
        worker.stdin.close()
        worker.wait()
    ticks = args.duration / 1e-3
    rows = {}
    for c, w in walls.items():
        rows[c] = {"wall_s": w, "median_s": statistics.median(w),
                   "us_per_tick_median": statistics.median(w) / ticks * 1e6,
                   "us_per_tick_min": min(w) / ticks * 1e6, "us_per_tick_max": max(w) / ticks * 1e6}
        print(f"{c}: {rows[c]['median_s']:.2f} s ({min(w):.2f}–{max(w):.2f}); "
              f"{rows[c]['us_per_tick_median']:.0f} µs/tick ({rows[c]['us_per_tick_min']:.0f}–"
              f"{rows[c]['us_per_tick_max']:.0f})")
    Path(args.out).write_text(json.dumps({"duration_s": args.duration, "repeats": args.repeats,
                                          "checkouts": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
