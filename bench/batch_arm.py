"""The arm batch stepper: cost per run-tick against N, the joints, the diagram and Pinocchio.

Measured side by side in one run of this script (a shared machine drifts; the numbers of one
run are comparable with each other), section V (eq. 20 with ideal rate servos, 1 ms hold;
eq. 34 at N = 1000 too), one core:

1. **cost per run-tick** of :func:`qfb_drake.sweep.stepper.simulate_batch` at N = 1, 10, 100,
   1000 runs of one arm (t3_776, srs7; the initial errors differ): the stepping alone, as the
   difference of a long and a short batch (so the per-batch setup cancels), best of 3;
2. the same run through ``simulate()`` (the fused Drake diagram; its ``wall_time``, the
   diagram built outside it), µs per tick, best of 2; and a plain Python loop of eq. 20 over
   Pinocchio's kinematics with the same formula functions (``bench/sweep.py``'s
   ``rate_loop``; Pinocchio installed privately: ``--pinocchio-site``);
3. **memory per run**: tracemalloc's peak during a batch of 1000 runs (the logs of the metric
   columns included), divided by N; and the growth of a fresh process's peak resident size
   (reset before the batch) from 200 to 1000 runs, per run (it also sees the compiled
   kernels' arrays);
4. **joints**: a 12-joint chain (``bench/control_loop.py``'s) at N = 100 and 1000;
5. **per-run overhead outside the stepping**: :func:`qfb_drake.sweep.batch.run_batch` of a
   spec's runs (configurations made and checked, closed forms, records) minus the stepping;
   and the store writes of :func:`qfb_drake.sweep.run_sweep` in this process;
6. **qfb sweep on a local Dask cluster**, 1 and 2 worker processes: runs per second.

Writes ``bench/results/batch_arm.json``.

    python bench/batch_arm.py --pinocchio-site /tmp/pin     # ~1 min on a quiet machine
    python bench/batch_arm.py --quick
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from bench_output import machine, write_result

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from qfb_drake.run.config import SimulationConfig  # noqa: E402
from qfb_drake.run.diagram import build_diagram  # noqa: E402
from qfb_drake.run.simulate import simulate  # noqa: E402
from qfb_drake.sweep import from_dict, run_sweep  # noqa: E402
from qfb_drake.sweep.batch import METRIC_COLUMNS, run_batch  # noqa: E402
from qfb_drake.sweep.stepper import simulate_batch  # noqa: E402

TICK = 1e-3
#: (long, short) ticks of the two batches whose difference is timed, per N.
TICKS = {1: (1200, 200), 10: (800, 200), 100: (400, 100), 1000: (150, 50)}


def configs(arm: str, law: str, n: int, ticks: int, q0=None) -> list:
    angles = np.linspace(10.0, 170.0, n)
    extra = {"q0": list(q0)} if q0 is not None else {}
    return [SimulationConfig(arm=arm, law=law, duration=ticks * TICK, log_period=min(0.01, ticks * TICK), K0=1.0,
                             offset_angle_deg=float(a), **extra) for a in angles]


def stepping_us(arm: str, law: str, n: int, repeats: int, q0=None) -> float:
    """µs per run-tick of the stepping: (long − short batch) / (N × tick difference)."""
    long, short = TICKS[n]
    simulate_batch(configs(arm, law, 1, 2, q0), keep=METRIC_COLUMNS)  # arm loaded, warm
    best = {}
    for ticks in (long, short):
        batch = configs(arm, law, n, ticks, q0)
        best[ticks] = min(simulate_batch(batch, keep=METRIC_COLUMNS).wall_time for _ in range(repeats))
    return 1e6 * (best[long] - best[short]) / (n * (long - short))


def diagram_us(arm: str, law: str, seconds: float, q0=None) -> float:
    config = configs(arm, law, 1, int(seconds / TICK), q0)[0]
    built = build_diagram(config)
    return min(1e6 * simulate(config, built=built).wall_time / round(seconds / TICK) for _ in range(2))


def pinocchio_us(arm: str, seconds: float, site_dir: str | None):
    import site

    from sweep import PinocchioKinematics, rate_loop

    if site_dir:
        site.addsitedir(site_dir)
    config = configs(arm, "rate", 1, int(seconds / TICK))[0]
    built = build_diagram(config)
    try:
        kinematics = PinocchioKinematics(ROOT / "models" / f"{arm}.urdf", built.arm.ee_frame)
    except ImportError as e:
        return None, f"not measured: {e}"
    ticks = round(seconds / TICK)
    start = time.perf_counter()
    rate_loop(built, kinematics, ticks)
    return 1e6 * (time.perf_counter() - start) / ticks, kinematics.pin.__version__


def memory_per_run(arm: str, n: int, ticks: int) -> float:
    batch = configs(arm, "rate", n, ticks)
    simulate_batch(batch[:2], keep=METRIC_COLUMNS)
    tracemalloc.start()
    simulate_batch(batch, keep=METRIC_COLUMNS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / n


_PEAK_RSS = """
import sys
sys.path[:0] = [{root!r}, {bench!r}]
from batch_arm import configs
from qfb_drake.sweep.stepper import simulate_batch
from qfb_drake.sweep.batch import METRIC_COLUMNS
batch = configs({arm!r}, "rate", {n}, {ticks})
simulate_batch(configs({arm!r}, "rate", 2, 5), keep=METRIC_COLUMNS)  # loaded and compiled
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # the peak resident size starts again from the current one
simulate_batch(batch, keep=METRIC_COLUMNS)
print(next(line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:")))
"""


def rss_per_run(arm: str, ticks: int, sizes=(200, 1000)) -> float:
    """Bytes per run from the peak resident size (Linux's VmHWM, reset before the batch) of a
    fresh process stepping N runs, at two N (the difference over the runs between them): it sees
    everything, also the arrays of the compiled kernels, which tracemalloc does not."""
    import subprocess

    peaks = []
    for n in sizes:
        code = _PEAK_RSS.format(root=str(ROOT), bench=str(ROOT / "bench"), arm=arm, n=n, ticks=ticks)
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        peaks.append(1024 * int(done.stdout.split()[-1]))  # kB
    return (peaks[1] - peaks[0]) / (sizes[1] - sizes[0])


def spec_data(arm: str, draws: int, seconds: float) -> dict:
    return {"name": f"bench_batch_{arm}", "seed": 0, "draws": draws, "chunk": 200,
            "base": {"arm": arm, "duration": seconds, "K0": 1.0, "log_period": 0.01},
            "random": {"initial_error": "uniform_so3"}}


def overhead(arm: str, draws: int, seconds: float) -> dict:
    """Per-run cost of the batch path of a sweep, phase by phase, timed in one pass: the
    configurations made and checked, the batch's setup and health records, the stepping, the
    store records, and the store writes (one transaction each)."""
    from qfb_drake.sweep.batch import configs_of, groups, records_of
    from qfb_drake.sweep.store import open_store

    spec = from_dict(spec_data(arm, draws, seconds))
    run_batch(spec, [0, 1])  # the arm loaded, warm
    (members,) = groups(spec, range(spec.n_runs))
    t0 = time.perf_counter()
    batch = configs_of(members)
    t1 = time.perf_counter()
    result = simulate_batch(batch, keep=METRIC_COLUMNS)
    t2 = time.perf_counter()
    records = records_of(spec, members, result, 0.0)
    t3 = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder, open_store(Path(folder) / "s.sqlite", spec) as store:
        for record in records.values():
            store.write(record)
        t4 = time.perf_counter()
    n = spec.n_runs
    per = lambda seconds_: seconds_ / n  # noqa: E731
    return {"runs": n, "seconds": seconds, "configs_s_per_run": per(t1 - t0),
            "setup_and_health_s_per_run": per(result.wall_time - result.stepping_time),
            "stepping_s_per_run": per(result.stepping_time), "records_s_per_run": per(t3 - t2),
            "store_write_s_per_run": per(t4 - t3),
            "outside_stepping_fraction": 1.0 - result.stepping_time / (t4 - t0)}


def dask_rates(arm: str, draws_per_worker: int, seconds: float) -> list:
    from dask.distributed import Client, LocalCluster

    rows = []
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, processes=True, threads_per_worker=1, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.run(lambda: run_batch(from_dict(spec_data(arm, 1, 0.01)), [0]))  # load the arm
            spec = from_dict(spec_data(arm, draws_per_worker * workers, seconds))
            with tempfile.TemporaryDirectory() as folder:
                start = time.perf_counter()
                state = run_sweep(spec, Path(folder) / "s.sqlite", client=client, progress=False)
                wall = time.perf_counter() - start
            assert state["done"] == spec.n_runs, state
            rows.append({"workers": workers, "runs": spec.n_runs, "wall_s": wall,
                         "runs_per_s": spec.n_runs / wall, "runs_per_s_per_worker": spec.n_runs / wall / workers})
            print(f"dask {arm}: {workers} worker(s): {spec.n_runs} runs of {seconds} s in {wall:.1f} s", flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--pinocchio-site", default=os.environ.get("QFB_PINOCCHIO_SITE"))
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "batch_arm.json"))
    args = parser.parse_args(argv)
    repeats = 2 if args.quick else 3
    sizes = (1, 10, 100) if args.quick else (1, 10, 100, 1000)
    t0, load0 = time.perf_counter(), os.getloadavg()
    out = {"per_run_tick": [], "joints": [], "machine": {}}
    for arm in ("t3_776", "srs7"):
        diagram = diagram_us(arm, "rate", 1.0 if args.quick else 2.0)
        pin_us, pin_version = pinocchio_us(arm, 1.0 if args.quick else 2.0, args.pinocchio_site)
        for n in sizes:
            us = stepping_us(arm, "rate", n, repeats)
            out["per_run_tick"].append({"arm": arm, "law": "rate", "N": n, "us_per_run_tick": us,
                                        "diagram_us_per_tick": diagram, "pinocchio_us_per_tick": pin_us,
                                        "pinocchio": pin_version, "diagram_over_batch": diagram / us})
            print(f"{arm} rate N={n}: {us:.2f} us/run-tick; diagram {diagram:.1f}; pinocchio {pin_us}", flush=True)
        n = sizes[-1]
        us = stepping_us(arm, "acceleration", n, repeats)
        diagram_a = diagram_us(arm, "acceleration", 1.0)
        out["per_run_tick"].append({"arm": arm, "law": "acceleration", "N": n, "us_per_run_tick": us,
                                    "diagram_us_per_tick": diagram_a, "diagram_over_batch": diagram_a / us})
        print(f"{arm} acceleration N={n}: {us:.2f} us/run-tick; diagram {diagram_a:.1f}", flush=True)
        out[f"memory_bytes_per_run_{arm}"] = memory_per_run(arm, 1000, 100)
        out[f"rss_bytes_per_run_{arm}"] = rss_per_run(arm, 100)
        print(f"{arm} memory per run: {out[f'memory_bytes_per_run_{arm}'] / 1e3:.1f} kB (tracemalloc), "
              f"{out[f'rss_bytes_per_run_{arm}'] / 1e3:.1f} kB (peak RSS)", flush=True)
    from control_loop import CHAIN12_Q0, chain12_urdf

    with tempfile.TemporaryDirectory() as folder:
        chain = chain12_urdf(Path(folder))
        for n in sizes[-2:]:
            us = stepping_us(chain, "rate", n, repeats, CHAIN12_Q0)
            out["joints"].append({"arm": "chain12", "N": n, "us_per_run_tick": us})
            print(f"chain12 rate N={n}: {us:.2f} us/run-tick", flush=True)
    out["overhead_t3_776"] = overhead("t3_776", 100 if args.quick else 200, 1.0 if args.quick else 2.0)
    print("overhead:", json.dumps(out["overhead_t3_776"]), flush=True)
    out["dask_t3_776"] = dask_rates("t3_776", 100 if args.quick else 200, 1.0 if args.quick else 2.0)

    out["machine"] = {**machine(), "load_average_start": load0}
    out["bench_wall_s"] = time.perf_counter() - t0
    write_result(args.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
