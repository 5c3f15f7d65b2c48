"""Monte Carlo over SO(3): law × feedback form × sign policy from uniformly random initial errors.

For each of the 12 cases (rate / acceleration × e0 = δq / 2δη·δq × continuous / shortest /
hybrid), N initial errors drawn uniformly on S³ (so uniform on SO(3), half of them with the
desired quaternion in the opposite hemisphere), on the free hand (J = I: eqs. 21–24 and 35–36
exactly). Writes into ``--out``: ``runs.csv`` (one row per run, appended as runs finish; a
rerun resumes), ``summary.csv``/``summary.md`` (fraction converged by T, convergence-time
percentiles, rotation travelled), ``convergence_times.png`` and ``rotation.png``.

    python experiments/monte_carlo.py --n 1000 --workers 2 --out results/monte_carlo
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qfb_drake.plots import save_figure  # noqa: E402
from qfb_drake.monte_carlo import Study, run_study, summarize  # noqa: E402


def _label(key) -> str:
    law, feedback, policy = key
    return f"{law}, {'δq' if feedback == 'quaternion' else '2δη·δq'}, {policy}"


def plot_histograms(rows: list[dict], out: Path, study: Study) -> None:
    keys = sorted({(r["law"], r["feedback"], r["sign_policy"]) for r in rows})
    for column, name, xlabel in (("t_converge", "convergence_times.png", f"time to φ < {study.tolerance_deg:g}° (s)"),
                                 ("total_rotation_deg", "rotation.png", "rotation travelled by the hand (deg)")):
        fig, axes = plt.subplots(4, 3, figsize=(12, 11), sharex=True)
        for ax, key in zip(axes.ravel(), keys):
            values = np.array([float(r[column]) for r in rows
                               if (r["law"], r["feedback"], r["sign_policy"]) == key])
            values = values[np.isfinite(values)]
            ax.hist(values, bins=30, color="tab:blue")
            ax.set_title(_label(key), fontsize=9)
        for ax in axes[-1]:
            ax.set_xlabel(xlabel)
        fig.suptitle(f"{len(rows)} runs, N = {study.n} per case, seed {study.seed}, T = {study.duration:g} s")
        save_figure(fig, out / name, dpi=100)


def write_summary(summary: list[dict], out: Path) -> str:
    with open(out / "summary.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(summary[0]))
        writer.writeheader()
        writer.writerows(summary)
    lines = ["| law | e0 | policy | runs | converged | t50 (s) | t90 (s) | mean rotation (deg) | "
             "max excess rotation (deg) | runs > 200° | switches |", "|" + "---|" * 11]
    for s in summary:
        lines.append(
            f"| {s['law']} | {s['feedback']} | {s['sign_policy']} | {s['runs']} | "
            f"{100 * s['fraction_converged']:.1f}% | {s['t_converge_median']:.2f} | {s['t_converge_p90']:.2f} | "
            f"{s['rotation_mean_deg']:.1f} | {s['excess_rotation_max_deg']:.1f} | "
            f"{s['runs_rotating_over_200_deg']} | {s['switches_total']} |")
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=1000, help="draws per case")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=30.0, help="T, s")
    parser.add_argument("--control-period", type=float, default=0.01, help="s")
    parser.add_argument("--tolerance", type=float, default=1.0, help="convergence tolerance, deg")
    parser.add_argument("--workers", type=int, default=2, help="processes")
    parser.add_argument("--short", action="store_true", help="3 draws per case, T = 20 s")
    parser.add_argument("--out", default="results/monte_carlo")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    study = Study(n=3 if args.short else args.n, seed=args.seed,
                  duration=20.0 if args.short else args.duration,
                  control_period=args.control_period, tolerance_deg=args.tolerance)
    out = Path(args.out)
    rows = run_study(study, out, workers=args.workers, progress=not args.quiet)
    plot_histograms(rows, out, study)
    print(write_summary(summarize(rows), out), end="")
    print(f"results in {out.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
