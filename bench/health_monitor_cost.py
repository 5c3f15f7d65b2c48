"""The per-tick cost of the run-health monitor, with the method of ``control_loop.py``.

For each arm (``t3_776``, ``srs7``), the section-V task with the fused rate law on ideal rate
servos (``implementation: fused``, 1 kHz control, 20 s simulated by default), it times
``Simulator.AdvanceTo(duration)`` only (building, ``initialize`` and ``Simulator.Initialize``
outside the timing), with the diagram as ``build_diagram`` builds it (``monitor``) and with
``add_health_monitor`` replaced by a no-op while it is built (``no_monitor``: the same diagram
without the HealthMonitor system). It can time several checkouts of qfb_drake side by side
(``--checkout DIR``, repeated; default: this one): one worker process per checkout (its
``qfb_drake`` imported from that folder), all cases run interleaved A B C D ... for
``--repeats`` rounds so that drifts of a shared machine hit all alike. Reported: median and
min–max over the rounds of µs per control tick, and the monitor's cost (monitor − no_monitor,
formed within a round), by wall clock (``perf_counter``, as ``control_loop.py``) and by the
worker's CPU time (``process_time``, less hurt by other jobs on a shared machine).

    python bench/health_monitor_cost.py --checkout /work/main --checkout .   # before / after

Benchmarks never assert speed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ARMS = ("t3_776", "srs7")
VARIANTS = ("monitor", "no_monitor")
CLOCKS = ("wall", "cpu")  # perf_counter, and process_time (less hurt by a busy machine)


def serve() -> int:
    """Worker: read ``arm variant duration`` lines from stdin, answer the AdvanceTo wall time."""
    from pydrake.systems.analysis import InitializeParams, Simulator

    import qfb_drake.run.diagram as diagram
    from qfb_drake import SimulationConfig
    from qfb_drake.run.simulate import initialize

    real = diagram.add_health_monitor
    print(json.dumps({"ready": str(Path(diagram.__file__).resolve())}), flush=True)
    for line in sys.stdin:
        arm, variant, duration = line.split()
        config = SimulationConfig(arm=arm, implementation="fused", duration=float(duration))
        diagram.add_health_monitor = real if variant == "monitor" else (lambda *a, **k: None)
        try:
            built = diagram.build_diagram(config)
        finally:
            diagram.add_health_monitor = real
        simulator = Simulator(built.diagram)
        context = simulator.get_mutable_context()
        initialize(built, context)
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        start, cpu = time.perf_counter(), time.process_time()
        simulator.AdvanceTo(float(duration))
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        print(json.dumps({"wall": wall, "cpu": cpu, "t": context.get_time()}), flush=True)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkout", action="append", help="a qfb_drake checkout (repeatable)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve:
        return serve()
    checkouts = [str(Path(c).resolve()) for c in (args.checkout or [Path(__file__).parents[1]])]
    workers = {}
    for c in checkouts:
        env = dict(os.environ, PYTHONPATH=c)
        workers[c] = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--serve"], cwd=c,
                                      env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        print(f"{c}: qfb_drake from {json.loads(workers[c].stdout.readline())['ready']}", flush=True)

    def run(c, arm, variant, duration):
        workers[c].stdin.write(f"{arm} {variant} {duration}\n")
        workers[c].stdin.flush()
        return json.loads(workers[c].stdout.readline())

    ticks = round(args.duration / 1e-3)
    times = {(c, arm, v, k): [] for c in checkouts for arm in ARMS for v in VARIANTS for k in CLOCKS}
    for c in checkouts:  # warm-up, untimed
        for arm in ARMS:
            for v in VARIANTS:
                run(c, arm, v, 0.2)
    for r in range(args.repeats):
        for arm in ARMS:
            for c in checkouts:
                for v in VARIANTS:
                    out = run(c, arm, v, args.duration)
                    for k in CLOCKS:
                        times[c, arm, v, k].append(out[k] / ticks * 1e6)
        print(f"round {r + 1}/{args.repeats} done", flush=True)
    for w in workers.values():
        w.stdin.close()
        w.wait()

    def fmt(xs):
        return f"{statistics.median(xs):.1f} ({min(xs):.1f}–{max(xs):.1f})"

    result = {"duration": args.duration, "repeats": args.repeats, "load": os.getloadavg(), "cases": {}}
    print(f"µs per 1 ms tick, median (min–max) of {args.repeats} rounds, {args.duration:g} s simulated")
    for k in CLOCKS:
        for arm in ARMS:
            for c in checkouts:
                mon, bare = times[c, arm, "monitor", k], times[c, arm, "no_monitor", k]
                cost = [a - b for a, b in zip(mon, bare)]
                print(f"{k:4s} {arm:7s} {c}: monitor {fmt(mon)}  no_monitor {fmt(bare)}  "
                      f"monitor cost {fmt(cost)}")
                result["cases"][f"{k} {arm} {c}"] = {"monitor": mon, "no_monitor": bare, "cost": cost}
    out = Path(__file__).parent / "results" / "health_monitor_cost.json"
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
