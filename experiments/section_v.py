"""Section V of Yuan (1988): the T3-776 experiment, Figs. 4 and 5, against eq. 22's closed form.

The hand follows a circle of radius 200 mm in a vertical plane at 100 mm/s; its initial
orientation is 90° about the vertical (yaw) axis away from the desired one (constant, tool
down); K_p = I, K0 = 0.2 I; kinematic control (ideal rate servos, 1 ms control period) with
eq. 20. Fig. 4 uses e0 = δq, Fig. 5 e0 = 2 δη δq.

Writes into ``--out``: ``fig4_quaternion.*`` and ``fig5_euler.*`` (npz, csv, yaml, png, and
``*_replay.html``, a meshcat replay that opens offline, and ``*.html``, each run's report
page), ``comparison.png``, ``table.csv``/``table.md`` and ``index.html`` (the experiment's
report page: the table, the figures, both replays); prints the table of ‖δq‖ at 10, 20, 30 s beside the closed form
(:mod:`qfb_drake.core.closed_form`, derivation in its docstring).

    python experiments/section_v.py --out results/section_v
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from qfb_drake.core.choices import FeedbackForm
from qfb_drake.run.config import SimulationConfig
from qfb_drake.output.plots import plot_comparison
from qfb_drake.output.report import write_experiment_report
from qfb_drake.run.reference import fixed_axis_closed_form
from qfb_drake.output.run_folder import run_to_folder

FIGURES = {
    FeedbackForm.QUATERNION: ("fig4_quaternion", "Fig. 4: e0 = δq (eq. 28)"),
    FeedbackForm.EULER_ROTATION: ("fig5_euler", "Fig. 5: e0 = 2 δη δq (eq. 30)"),
}
TABLE_TIMES = (10.0, 20.0, 30.0)


def run(out, duration: float = 40.0, arm: str = "t3_776", replay: bool = True,
        progress: bool = True, control_period: float = 1e-3) -> dict:
    """Run both feedback forms; return ``{"results": ..., "table": rows}``."""
    out = Path(out)
    results, rows = {}, []
    for form, (stem, title) in FIGURES.items():
        config = SimulationConfig(arm=arm, feedback=form, duration=duration,
                                  control_period=control_period)
        if progress:
            print(f"{stem}: {form.value} feedback, {duration:g} s simulated", file=sys.stderr)
        result = run_to_folder(config, out, stem, f"T3-776-like arm, section V — {title}",
                               replay=replay, progress=progress, report_page=f"{stem}.html")
        if not result.completed:
            print(f"{stem}: {result.message}", file=sys.stderr)
        results[form] = result
        times = [t for t in TABLE_TIMES if t <= result.t[-1] + 1e-9]
        _, closed = fixed_axis_closed_form(config, np.array(times))
        simulated = np.interp(times, result.t, result["dq_norm"])
        for t, sim, ref in zip(times, simulated, closed):
            rows.append({"feedback": form.value, "t_s": t, "dq_norm_sim": sim,
                         "dq_norm_closed_form": ref, "relative_difference": sim / ref - 1.0})
    plot_comparison({f"e0 = {'δq' if f is FeedbackForm.QUATERNION else '2δη δq'}": r
                     for f, r in results.items()}, out / "comparison.png",
                    "Section V: convergence of ‖δq‖ (eqs. 29 and 32)")
    write_table(rows, out)
    files = [r.extras["files"] for r in results.values()]
    write_experiment_report(
        out, "Section V of Yuan (1988): Figs. 4 and 5 against eq. 22", {"‖δq‖ simulated and in "
        "closed form (eq. 22)": rows}, [f["png"] for f in files] + [out / "comparison.png"],
        [f["html"] for f in files if "html" in f], __doc__.split("\n\n")[0] + "\n\n"
        + __doc__.split("\n\n")[1], links=[f["report"] for f in files],
        formats={"relative_difference": "+.2e", "dq_norm_sim": ".6f", "dq_norm_closed_form": ".6f"})
    return {"results": results, "table": rows}


def write_table(rows: list[dict], out: Path) -> str:
    """Write table.csv and table.md; return the markdown text."""
    with open(out / "table.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["feedback"])
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| feedback | t (s) | ‖δq‖ simulated | ‖δq‖ closed form (eq. 22) | relative difference |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['feedback']} | {r['t_s']:g} | {r['dq_norm_sim']:.6f} | "
              f"{r['dq_norm_closed_form']:.6f} | {r['relative_difference']:+.2e} |" for r in rows]
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/section_v", help="output folder")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds")
    parser.add_argument("--short", action="store_true", help="12 s runs, for a quick check")
    parser.add_argument("--arm", default="t3_776")
    parser.add_argument("--control-period", type=float, default=1e-3, help="s; 0 = continuous")
    parser.add_argument("--no-replay", action="store_true", help="skip the meshcat replay")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    duration = 12.0 if args.short else args.duration
    outcome = run(args.out, duration, args.arm, replay=not args.no_replay,
                  progress=not args.quiet, control_period=args.control_period)
    print(write_table(outcome["table"], Path(args.out)), end="")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(r.completed for r in outcome["results"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
