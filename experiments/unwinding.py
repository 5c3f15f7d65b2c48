"""Unwinding: a 30° error with the quaternions in opposite hemispheres, under each sign policy.

The unit quaternion double-covers the rotations (q ≡ −q, section II-C), so the same physical
error of 30° is ``δη = +cos 15° = 0.966`` or ``δη = −0.966`` depending on the signs of q_WD and
q_WE. Here the desired quaternion is started in the other hemisphere
(``flip_desired_quaternion``), so δη(0) = −0.966 as measured:

* ``continuous`` keeps the sign continuous in time: the law sees φ = 330° and δq feedback
  (eq. 28/40), which drives δq → 0 with δη → +1 along its own sign, turns the hand the long
  way round, through ≈ 330° (unwinding; "global" convergence of eq. 29 is on the quaternion
  sphere, where ±q are two points);
* ``shortest`` (δη ≥ 0 always, section II-C) and ``hybrid`` (h(0) = sign δη(0) = −1) see
  φ = 30° and turn the hand 30°.

Runs: the 6-DOF ``t3_776`` arm, the hand's position held (circle speed 0), error about the
world vertical (the wrist roll: no singularity on the way, even for 330°), δq feedback, both
laws (rate K0 = 0.5; acceleration k0 = 1, Kω = 2), 1 ms zero-order hold, log every 10 ms.
The total rotation travelled by the hand is Σ 2 acos(|q_k · q_{k+1}|) over the logged measured
hand quaternions (:func:`qfb_drake.output.analysis.total_rotation`). The axis is fixed, so the
travel must be φ(0) − φ(T) of the fixed-axis references: the closed form for the rate law
(:func:`qfb_drake.core.closed_form.error_angle`, valid up to φ0 < 360°), the RK4 solution of
φ̈ = −Kω φ̇ − sin(φ/2) for the acceleration law (:func:`~qfb_drake.output.analysis.acceleration_law_angle`).

Writes into ``--out``: ``table.csv/.md``, ``runs.npz``, ``unwinding.png``, ``rotation_travelled.png``
(bars of the rotation travelled per law and policy, marked with the 30° − φ(T) closed) and
``index.html`` (the report page); prints the table.

    python experiments/unwinding.py --out results/unwinding
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from qfb_drake.output.figures_180 import plot_rotation_travelled
from qfb_drake.output.plots import save_figure
from qfb_drake.output.report import write_experiment_report
from qfb_drake import SimulationConfig, simulate
from qfb_drake.output import analysis as an
from qfb_drake.core import closed_form
from qfb_drake.core.choices import FeedbackForm

POLICIES = ("continuous", "shortest", "hybrid")


def make_config(law: str, policy: str, k0: float, duration: float, angle: float = 30.0,
                control_period: float = 1e-3, arm: str = "t3_776") -> SimulationConfig:
    config = SimulationConfig(
        arm=arm, law=law, feedback=FeedbackForm.QUATERNION, sign_policy=policy,
        flip_desired_quaternion=True, offset_axis=[0.0, 0.0, 1.0], offset_angle_deg=angle,
        K0=k0, Kw=2.0, duration=duration, control_period=control_period, log_period=0.01,
    )
    config.circle.speed = 0.0
    return config


def measure(result, law: str, policy: str, k0: float) -> dict:
    q_WE = an.quaternion_columns(result, "q_WE")
    q_WD = an.quaternion_columns(result, "q_WD")
    phi = result["phi"]
    phi0 = float(phi[0])
    T = result.t[-1]
    if law == "rate":
        phi_ref = float(closed_form.error_angle(T, phi0, k0, FeedbackForm.QUATERNION))
    else:
        phi_ref = float(an.acceleration_law_angle([T], phi0, k0, 2.0, FeedbackForm.QUATERNION)[0])
    return {
        "law": law, "policy": policy,
        "deta_raw_0": float(q_WD[0] @ q_WE[0]),  # δη of q_WD* ⊗ q_WE as measured, no policy
        "deta_used_0": float(result["deta"][0]), "h_0": float(result["h"][0]),
        "phi0_used_deg": float(np.degrees(phi0)),
        "rotation_deg": float(np.degrees(an.total_rotation(q_WE))),
        "rotation_ref_deg": float(np.degrees(phi0 - phi_ref)),
        "phiT_deg": float(np.degrees(phi[-1])), "phiT_ref_deg": float(np.degrees(phi_ref)),
        "physical_error_T_deg": float(np.degrees(an.shortest_angle(q_WD[-1], q_WE[-1])[0])),
        "switches": int(result["switch_count"][-1]), "completed": result.completed,
    }


def run(out, short: bool = False, control_period: float = 1e-3, progress: bool = True) -> dict:
    """All policies for each law; return ``{"table": rows, "runs": {...}, "text": markdown}``."""
    out = Path(out)
    plan = {"rate": (3.0, 5.0)} if short else {"rate": (0.5, 30.0), "acceleration": (1.0, 30.0)}
    rows, runs = [], {}
    for law, (k0, duration) in plan.items():
        for policy in POLICIES:
            name = f"{law}|{policy}"
            if progress:
                print(name, file=sys.stderr)
            result = simulate(make_config(law, policy, k0, duration, control_period=control_period))
            if not result.completed:
                print(f"{name}: {result.message}", file=sys.stderr)
            runs[name] = result
            rows.append(measure(result, law, policy, k0))
    text = an.write_table(rows, out, "table", {"deta_raw_0": ".4f", "deta_used_0": ".4f",
                                                "rotation_deg": ".2f", "rotation_ref_deg": ".2f",
                                                "phiT_deg": ".3g", "phiT_ref_deg": ".3g"})
    an.save_runs(runs, out / "runs.npz")
    figures = [plot(runs, out / "unwinding.png"), plot_travel(rows, out / "rotation_travelled.png")]
    write_experiment_report(out, "Unwinding: a 30° error with δη(0) < 0 under each sign policy",
                            {"per law and policy": rows}, figures,
                            text=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1])
    return {"table": rows, "runs": runs, "text": text}


def plot_travel(rows: list[dict], path: Path) -> Path:
    """Bars: the rotation travelled per law and policy, marked with the 30° − φ(T) closed."""
    several = len({r["law"] for r in rows}) > 1
    name = lambda r: f"{r['law']}\n{r['policy']}" if several else r["policy"]  # noqa: E731
    return plot_rotation_travelled(
        {name(r): [r["rotation_deg"]] for r in rows}, path,
        "rotation travelled by the hand for a 30° error (δη(0) = −0.966)",
        {name(r): 30.0 - r["physical_error_T_deg"] for r in rows}, "error closed, 30° − φ(T)")


def plot(runs: dict, path: Path) -> Path:
    """φ seen by the law and the cumulative rotation of the hand, per law and policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laws = sorted({name.split("|")[0] for name in runs}, key=["rate", "acceleration"].index)
    fig, axes = plt.subplots(len(laws), 2, figsize=(11, 4 * len(laws)), squeeze=False)
    for row, law in zip(axes, laws):
        for i, policy in enumerate(POLICIES):
            result = runs[f"{law}|{policy}"]
            travelled = np.concatenate(([0.0], np.cumsum(an.rotation_steps(an.quaternion_columns(result)))))
            style = dict(color=f"C{i}", ls=["-", "--", ":"][i], lw=1.6)
            row[0].plot(result.t, np.degrees(result["phi"]), label=policy, **style)
            row[1].plot(result.t, np.degrees(travelled), label=policy, **style)
        row[0].set_ylabel("φ seen by the law (deg)")
        row[1].set_ylabel("rotation travelled by the hand (deg)")
        for ax in row:
            ax.set_xlabel("time (s)")
            ax.grid(True, alpha=0.3)
            ax.legend()
            ax.set_title(f"resolved {law}, e0 = δq, 30° error with δη(0) = −0.966")
    return save_figure(fig, path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/unwinding", help="output folder")
    parser.add_argument("--short", action="store_true", help="rate law only, K0 = 3, 5 s (tests)")
    parser.add_argument("--control-period", type=float, default=1e-3, help="s; 0 = continuous")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    outcome = run(args.out, args.short, args.control_period, progress=not args.quiet)
    print(outcome["text"], end="")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(r.completed for r in outcome["runs"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
