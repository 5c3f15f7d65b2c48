"""The basin of convergence of eqs. 20 and 34 on real arms, over SO(3) and the workspace.

What no single run shows: on t3_776 and srs7, for both laws, the three feedback forms (e0 = δq,
eq. 28; e0 = 2 δη δq, eq. 30; the logarithm e0 = φ r, docs/error_forms.md) and the three sign policies (continuous, shortest, hybrid), from
initial orientation errors drawn uniformly over SO(3) (uniform on S³, so half of them with the
desired quaternion in the opposite hemisphere and with draws up to 180°) and start poses drawn
across the workspace (uniform within the joint limits, kept where σ_min/σ_max of J ≥ 0.05), how
many runs converge, how fast, how far the hand turns, how fast the joints move, how many stop
(a singular J under the paper's exact inverse, det J changing sign between two ticks) or end
with warnings (their health record: joint-rate limits, joint limits, the hand off its path, …).

The study is two sweeps (one per arm: 18 cases × ``--draws`` runs, the same draws for every
case: common random numbers), run by :func:`qfb_drake.sweep.run_sweep` with the batch stepper
(:mod:`qfb_drake.sweep.stepper`); ``--out`` gets ``<arm>.sqlite`` (a rerun resumes),
``summary.md``/``summary.csv`` (one row per case), ``basin.png`` (fraction converged against
the initial error angle), ``times.png`` (convergence time against the initial angle),
``joint_rates.png`` (peak joint rate per case) and ``wall_time.txt``.

    python experiments/arm_basin.py --draws 280 --out results/arm_basin   # 10 080 runs
    python experiments/arm_basin.py --short                               # 2 draws, 0.3 s
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from qfb_drake.output.analysis import write_table
from qfb_drake.run.config import SimulationConfig
from qfb_drake.sweep import from_dict, read_columns, run_sweep
from qfb_drake.sweep.batch_arm import arm_model

ARMS = ("t3_776", "srs7")
#: Eq. 20: K0 = 4 /s (from 179° to 1° in 2.7 s with e0 = δq, 2.4 s with 2 δη δq, eq. 22).
#: Eq. 34: k0 = 32, Kω = 8: K0 e0 = k0 δq under eqs. 40 and 44 alike, so for small errors
#: φ̈ = −(k0/2) φ − Kω φ̇, critically damped at 4 rad/s (90° to 1° in ~1.7 s); Kp, Kv the defaults.
#: The log form (K0 e0 = k0 φ r) has φ̈ = −k0 φ − Kω φ̇ with these gains: 5.7 rad/s, damping 0.71.
GAINS = {"rate": {"K0": 4.0}, "acceleration": {"K0": 32.0, "Kw": 8.0}}
FORMS = ("quaternion", "euler", "log")
POLICIES = ("continuous", "shortest", "hybrid")
TOLERANCE_DEG = 1.0


def start_poses(arm: str, count: int, seed: int, min_ratio: float = 0.05) -> list[list[float]]:
    """``count`` start poses uniform within the joint limits (±π for a continuous joint) with
    σ_min/σ_max of J ≥ ``min_ratio`` (rejection sampling, deterministic in ``seed``)."""
    model = arm_model(SimulationConfig(arm=arm))
    lower = np.nan_to_num(np.asarray(model.plant.GetPositionLowerLimits()), neginf=-np.pi)
    upper = np.nan_to_num(np.asarray(model.plant.GetPositionUpperLimits()), posinf=np.pi)
    rng = np.random.default_rng(seed)
    poses: list[list[float]] = []
    while len(poses) < count:
        q = rng.uniform(lower, upper, size=(256, len(lower)))
        s = np.linalg.svd(model.kinematics.evaluate(q).J, compute_uv=False)
        poses += [row.tolist() for row in q[s[:, -1] >= min_ratio * s[:, 0]]]
    return poses[:count]


def spec_data(arm: str, draws: int, duration: float, poses: int) -> dict:
    """One arm's sweep: 18 cases (law × feedback × policy) × ``draws`` runs."""
    return {"name": f"arm_basin_{arm}", "seed": 16, "draws": draws, "chunk": draws,
            "executor": "batch", "tolerance_deg": TOLERANCE_DEG,
            "base": {"arm": arm, "duration": duration, "log_period": 0.01},
            "cases": [{"law": law, **GAINS[law]} for law in GAINS],
            "grid": {"feedback": list(FORMS), "sign_policy": list(POLICIES)},
            "random": {"initial_error": "uniform_so3",
                       "q0": {"choice": start_poses(arm, poses, seed=16)}}}


def run(draws: int, duration: float, poses: int, out: Path, workers: int, progress: bool) -> float:
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    for arm in ARMS:
        run_sweep(from_dict(spec_data(arm, draws, duration, poses)), out / f"{arm}.sqlite",
                  workers=workers, progress=progress)
    return time.perf_counter() - start


def runs_of(out: Path) -> dict:
    """Every run's columns of both stores, with the arm and the health record's peak joint
    rate, peak rate over its limit, warnings and stops."""
    columns: dict = {}
    for arm in ARMS:
        c = read_columns(out / f"{arm}.sqlite")
        health = [json.loads(h) for h in c["health"]]
        c["arm"] = np.array([arm] * len(health), dtype=object)
        c["peak_rate"] = np.array([max(json.loads(h["peak_speeds"]), default=np.nan) for h in health])
        c["peak_rate_ratio"] = np.array([h["peak_speed_ratio"] for h in health], dtype=float)
        c["stopped"] = ~c["completed"].astype(bool)
        c["warned"] = np.array([s.startswith("completed with warnings") for s in c["health_status"]])
        for name, values in c.items():
            columns.setdefault(name, []).append(values)
    return {name: np.concatenate(v) for name, v in columns.items() if len(v) == len(ARMS)}


def _cases(runs: dict):
    for arm in ARMS:
        for law in GAINS:
            for form in FORMS:
                for policy in POLICIES:
                    mask = ((runs["arm"] == arm) & (runs["law"] == law) & (runs["feedback"] == form)
                            & (runs["sign_policy"] == policy))
                    yield (arm, law, form, policy), mask


def summary_rows(runs: dict) -> list[dict]:
    rows = []
    for (arm, law, form, policy), m in _cases(runs):
        converged = runs["converged"][m].astype(bool)
        times = runs["t_converge"][m][converged]
        excess = runs["total_rotation_deg"][m] - runs["angle_deg"][m]
        rates = runs["peak_rate"][m]
        pct = lambda x: 100.0 * float(np.mean(x)) if len(x) else float("nan")  # noqa: E731
        q = lambda x, p: float(np.nanpercentile(x, p)) if len(x) else float("nan")  # noqa: E731
        rows.append({"arm": arm, "law": law, "feedback": form, "sign_policy": policy, "runs": int(m.sum()),
                     "converged_pct": pct(converged), "stopped_pct": pct(runs["stopped"][m]),
                     "warnings_pct": pct(runs["warned"][m]), "t_converge_median_s": q(times, 50),
                     "t_converge_p90_s": q(times, 90), "rotation_excess_median_deg": q(excess, 50),
                     "rotation_excess_max_deg": float(np.nanmax(excess)) if m.any() else float("nan"),
                     "peak_rate_median_rad_s": q(rates, 50), "peak_rate_p99_rad_s": q(rates, 99),
                     "over_rate_limit_pct": pct(runs["peak_rate_ratio"][m] > 1.0)})
    return rows


def plot(runs: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from qfb_drake.output.plots import save_figure

    colours = {"continuous": "tab:red", "shortest": "tab:blue", "hybrid": "tab:green"}
    edges = np.array([0, 30, 60, 90, 120, 150, 170, 175, 180.0])
    centres = 0.5 * (edges[1:] + edges[:-1])
    panels = [(arm, law) for arm in ARMS for law in GAINS]
    figures = {"basin": plt.subplots(2, 2, figsize=(11, 8), sharex=True, sharey=True),
               "times": plt.subplots(2, 2, figsize=(11, 8), sharex=True)}
    for (arm, law, form, policy), m in _cases(runs):
        ax_b = figures["basin"][1].ravel()[panels.index((arm, law))]
        ax_t = figures["times"][1].ravel()[panels.index((arm, law))]
        angle, converged = runs["angle_deg"][m], runs["converged"][m].astype(bool)
        which = np.digitize(angle, edges[1:-1])
        fraction = [converged[which == b].mean() if np.any(which == b) else np.nan for b in range(len(centres))]
        style = {"quaternion": "-", "euler": "--", "log": ":"}[form]
        ax_b.plot(centres, fraction, style, color=colours[policy], marker="o", ms=3, label=f"{policy}, {form}")
        ax_t.plot(angle[converged], runs["t_converge"][m][converged], {"quaternion": ".", "euler": "x", "log": "+"}[form],
                  color=colours[policy], ms=2, alpha=0.5, label=f"{policy}, {form}")
    for name, (fig, axes) in figures.items():
        for ax, (arm, law) in zip(axes.ravel(), panels):
            ax.set_title(f"{arm}, {'eq. 20 (rate)' if law == 'rate' else 'eq. 34 (acceleration)'}")
            ax.set_xlabel("initial error angle (deg)")
            ax.set_ylabel("fraction converged by T" if name == "basin" else "time to converge (s)")
            ax.grid(alpha=0.3)
        axes.ravel()[0].legend(fontsize=7)
        save_figure(fig, out / f"{name}.png")
    fig, ax = plt.subplots(figsize=(11, 4))
    labels, data = [], []
    for (arm, law, form, policy), m in _cases(runs):
        labels.append(f"{arm[:3]} {law[:3]} {form[:3]} {policy[:4]}")
        data.append(runs["peak_rate"][m][np.isfinite(runs["peak_rate"][m])])
    ax.boxplot(data, whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=90, fontsize=7)
    ax.set_ylabel("peak joint rate (rad/s), 1–99 %")
    ax.set_yscale("log")
    save_figure(fig, out / "joint_rates.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draws", type=int, default=280, help="runs per case (36 cases: 2 arms × 18)")
    parser.add_argument("--duration", type=float, default=3.0, help="s per run (1 ms hold)")
    parser.add_argument("--poses", type=int, default=200, help="start poses per arm to draw from")
    parser.add_argument("--workers", type=int, default=0, help="local Dask worker processes (0: this process)")
    parser.add_argument("--short", action="store_true", help="2 draws per case, 0.3 s, 4 poses")
    parser.add_argument("--out", default="results/arm_basin")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if args.short:
        args.draws, args.duration, args.poses = 2, 0.3, 4
    out = Path(args.out)
    try:
        wall = run(args.draws, args.duration, args.poses, out, args.workers, not args.quiet)
    except ValueError as e:
        print(f"arm_basin: {e}", file=sys.stderr)
        return 2
    runs = runs_of(out)
    rows = summary_rows(runs)
    table = write_table(rows, out, "summary")
    plot(runs, out)
    total = len(runs["idx"])
    text = f"{total} runs of {args.duration:g} s at a 1 ms hold in {wall:.1f} s wall ({args.workers or 1} process(es))\n"
    (out / "wall_time.txt").write_text(text)
    print(table + text + f"results in {out.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
