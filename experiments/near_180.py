"""At and near 180°: δq feedback converges, Euler-rotation feedback meets its singularity.

Yuan (1988) sections III and IV: with e0 = δq (eq. 28/40) the error converges from any start
(Proposition 1, eqs. 29 and 41); with the Euler-rotation form e0 = 2 δη δq = sin φ r (eq. 30)

* resolved rate (eq. 32, V̇ = −2 δη δqᵀ K0 δq): δη = 0, i.e. φ = 180°, is an equilibrium with a
  nonzero error. Near it the error obeys φ̇ = −k sin φ, so from φ1 it takes
  t = (1/k) ln(tan(φ1/2)/tan(φ2/2)) to reach φ2: it escapes, slowly;
* resolved acceleration with eq. 44, K0 = (2 δη)⁻¹: the gain grows without bound as δη → 0.
  qfb_drake bounds |δη| below by ``deta_min`` (1e-3, i.e. within 0.115° of 180°; see
  :func:`qfb_drake.core.gains.euler_gain_scale`): the gain stops at k0/(2 δη_min) = 500 k0
  and K0 e0 = (|δη|/δη_min) δq there, a *reduced* feedback that vanishes at exactly 180°.
  So the bound turns exact 180° into an equilibrium of the acceleration law too (the unbounded
  law is 0·∞ there), and from inside the band it starts slower than δq feedback; outside the
  band K0 e0 = δq exactly (eq. 43) and the motion is that of eq. 40.

Exact 180° under the bounded eq. 44 is an equilibrium, but a strongly unstable one. With
ψ = π − φ, inside the band K0 |e0| ≈ k0 ψ / (2 δη_min), so ψ̈ = −Kω ψ̇ + k0 ψ / (2 δη_min): it
grows at λ = −Kω/2 + √(Kω²/4 + k0/(2 δη_min)) = 21.4 s⁻¹ (k0 = 1, Kω = 2), against k = 0.5 s⁻¹
for the Euler rate law (φ̇ = −k sin φ). A run started there stays only while the rounding-level
δη(0) ≈ 1e-17 fails to move the joint state at all; in the default grid the (1,1,0)/√2 run
leaves (170° after ≈ 2.3 s) while z and (1,−1,1)/√3 stay for 15 s. The reference, RK4 from
exactly π, stays.

Runs: the 7-DOF ``srs7`` arm, the hand's position held (circle speed 0, so only the
orientation moves), the desired orientation constant; start errors of 180°, 179° and 170°
about z, (1,1,0)/√2 and (1,−1,1)/√3 (world axes); both laws, both feedback forms; 1 ms
zero-order hold. srs7 is used because half-turns about non-vertical axes take the 6-DOF t3_776
through or near its wrist singularities (slow, inaccurate convergence), while srs7's redundancy
keeps J well conditioned over all these rotations; with J of full rank the closed loop is exactly
eq. 22/36, whatever the arm, so every axis must give the same φ(t).

References: the rate law against its closed form (:func:`qfb_drake.core.closed_form.error_angle`,
:func:`~qfb_drake.core.closed_form.travel_time`), the acceleration law against the
fixed-axis ODE φ̈ = −Kω φ̇ − |K0 e0|(φ) integrated by RK4
(:func:`qfb_drake.output.analysis.acceleration_law_angle`), both with the same bounded eq. 44.

Writes into ``--out``: ``rate.csv/.md``, ``acceleration.csv/.md``, ``gain.csv/.md`` (the
eq. 44 sweep 179°, 179.9°, 179.99°, 180°), ``runs.npz`` (t, φ, δη, V, K0_used, … of every
run), ``near_180.png`` and ``index.html`` (the report page); prints the three tables.

    python experiments/near_180.py --out results/near_180
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from qfb_drake.output.plots import save_figure
from qfb_drake.output.report import write_experiment_report
from qfb_drake import SimulationConfig, simulate
from qfb_drake.output import analysis as an
from qfb_drake.core import closed_form
from qfb_drake.core.choices import FeedbackForm

AXES = {"z": (0.0, 0.0, 1.0), "(1,1,0)/√2": (1.0, 1.0, 0.0), "(1,−1,1)/√3": (1.0, -1.0, 1.0)}
ANGLES = (180.0, 179.0, 170.0)
GAIN_SWEEP = (179.0, 179.9, 179.99, 180.0)
FORMS = (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION)
LEVELS = (170.0, 90.0)  # report the times to get below these


def make_config(law: str, form: FeedbackForm, axis, angle: float, k0: float, duration: float,
                control_period: float, arm: str = "srs7") -> SimulationConfig:
    config = SimulationConfig(
        arm=arm, law=law, feedback=form, offset_axis=list(axis), offset_angle_deg=angle, K0=k0,
        Kw=2.0, duration=duration, control_period=control_period, log_period=0.01,
    )
    config.circle.speed = 0.0  # hold the position: only the orientation moves
    return config


def reference_angle(law: str, form: FeedbackForm, t, phi0: float, k0: float, kw: float,
                    deta_min: float):
    """φ(t) of the fixed-axis reference for this law (module docstring)."""
    if law == "rate":
        return closed_form.error_angle(t, phi0, k0, form)
    return an.acceleration_law_angle(t, phi0, k0, kw, form, deta_min)


def measure(result, law: str, form: FeedbackForm, axis_name: str, angle: float, k0: float) -> dict:
    """One table row: start, end and crossing times, simulated beside the reference."""
    config = result.config
    t, phi = result.t, result["phi"]
    phi0 = np.radians(angle)  # the commanded start (the logged φ(0) agrees to ~1e-15)
    fine = np.linspace(0.0, t[-1], 20001)
    ref = reference_angle(law, form, fine, phi0, k0, 2.0, config.deta_min)
    row = {"law": law, "feedback": form.value, "axis": axis_name, "phi0_deg": angle,
           "deta0": float(result["deta"][0]), "completed": result.completed,
           "phiT_deg": float(np.degrees(phi[-1])), "phiT_ref_deg": float(np.degrees(ref[-1]))}
    for level in LEVELS:
        if level >= angle:
            continue
        sim = an.first_time_below(t, np.degrees(phi), level)
        if law == "rate":
            expected = closed_form.travel_time(phi0, np.radians(level), k0, form)
        else:
            expected = an.first_time_below(fine, np.degrees(ref), level)
        row[f"t_{level:.0f}_s"] = sim
        row[f"t_{level:.0f}_ref_s"] = expected
    for level in LEVELS:  # same columns in every row
        row.setdefault(f"t_{level:.0f}_s", float("nan"))
        row.setdefault(f"t_{level:.0f}_ref_s", float("nan"))
    row["K0_used_max"] = float(np.max(result["K0_used"]))
    e0 = result.vectors("e0_W")
    row["K0e0_0"] = float(result["K0_used"][0] * np.linalg.norm(e0[0]))
    return row


def _order(row: dict) -> dict:
    keys = ["law", "feedback", "axis", "phi0_deg", "deta0", "phiT_deg", "phiT_ref_deg",
            "t_170_s", "t_170_ref_s", "t_90_s", "t_90_ref_s", "K0_used_max", "K0e0_0", "completed"]
    return {k: row[k] for k in keys}


def run(out, short: bool = False, control_period: float = 1e-3, progress: bool = True) -> dict:
    """Run the grid (run names ``law|feedback|axis|angle``); return ``{"rate": rows, "acceleration": rows, "gain": rows, "runs": ...}``."""
    out = Path(out)
    if short:  # one non-coordinate axis, the two starts that matter, faster gain
        axes = {"(1,−1,1)/√3": AXES["(1,−1,1)/√3"]}
        plan = {"rate": (2.0, 3.0, [(f, a) for f in FORMS for a in (180.0, 179.0)]),
                "acceleration": (1.0, 3.0, [(FeedbackForm.QUATERNION, 180.0),
                                            (FeedbackForm.EULER_ROTATION, 180.0),
                                            (FeedbackForm.EULER_ROTATION, 179.9)])}
        sweep, sweep_axis = (179.9, 180.0), "(1,−1,1)/√3"
    else:
        axes = AXES
        plan = {"rate": (0.5, 20.0, [(f, a) for f in FORMS for a in ANGLES]),
                "acceleration": (1.0, 15.0, [(f, a) for f in FORMS for a in ANGLES])}
        sweep, sweep_axis = GAIN_SWEEP, "(1,−1,1)/√3"
    tables, runs = {"rate": [], "acceleration": [], "gain": []}, {}
    for law, (k0, duration, cases) in plan.items():
        for axis_name, axis in axes.items():
            for form, angle in cases:
                name = f"{law}|{form.value}|{axis_name}|{angle:g}"
                if progress:
                    print(f"{name}", file=sys.stderr)
                config = make_config(law, form, axis, angle, k0, duration, control_period)
                result = simulate(config)
                if not result.completed:
                    print(f"{name}: {result.message}", file=sys.stderr)
                runs[name] = result
                tables[law].append(_order(measure(result, law, form, axis_name, angle, k0)))
    # Eq. 44's gain near 180° (acceleration law, Euler form): reuse the grid's runs.
    k0, duration, _ = plan["acceleration"]
    for angle in sweep:
        name = f"acceleration|euler|{sweep_axis}|{angle:g}"
        if name not in runs:
            if progress:
                print(f"{name}", file=sys.stderr)
            runs[name] = simulate(make_config("acceleration", FeedbackForm.EULER_ROTATION,
                                              AXES[sweep_axis], angle, k0, duration, control_period))
        result = runs[name]
        deta = np.abs(result["deta"])
        K0e0 = result["K0_used"] * np.linalg.norm(result.vectors("e0_W"), axis=1)
        dq = result["dq_norm"]
        bound_active = deta < result.config.deta_min
        tables["gain"].append({
            "phi0_deg": angle, "deta0": float(deta[0]),
            "eq44_gain_0": float(k0 / (2.0 * deta[0])) if deta[0] > 0 else float("inf"),
            "K0_used_0": float(result["K0_used"][0]), "K0_used_max": float(result["K0_used"].max()),
            "K0e0_over_dq_0": float(K0e0[0] / dq[0]),
            "bound_active_s": float(np.sum(bound_active) * result.config.log_period),
            "t_90_s": an.first_time_below(result.t, np.degrees(result["phi"]), 90.0),
            "phiT_deg": float(np.degrees(result["phi"][-1])),
        })
    formats = {"phi0_deg": ".6g", "deta0": ".3e", "phiT_deg": ".6g", "phiT_ref_deg": ".6g",
               "eq44_gain_0": ".4g"}
    texts = {name: an.write_table(rows, out, name, formats) for name, rows in tables.items()}
    an.save_runs(runs, out / "runs.npz")
    figure = plot(runs, out / "near_180.png", sweep, sweep_axis)
    write_experiment_report(out, "At and near 180°: δq and Euler-rotation feedback",
                            {f"resolved {name}" if name != "gain" else "eq. 44 gain near 180°": rows
                             for name, rows in tables.items()}, [figure], formats=formats,
                            text=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1])
    return {**tables, "runs": runs, "texts": texts}


def plot(runs: dict, path: Path, sweep, sweep_axis: str) -> Path:
    """φ(t) of every run by law; eq. 44's gain against |δη| and the applied |K0 e0| (sweep)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    styles = {"z": "-", "(1,1,0)/√2": "--", "(1,−1,1)/√3": ":"}
    first_axis = next(n.split("|")[2] for n in runs)
    for ax, law in zip(axes[0], ("rate", "acceleration")):
        for name, result in runs.items():
            l, form, axis_name, angle = name.split("|")
            if l != law or angle == "179.99":
                continue
            phi = np.degrees(result["phi"])
            # label one axis per (form, angle); other axes overlap it unless they differ
            differs = axis_name != first_axis and abs(phi[-1] - np.degrees(
                runs[f"{l}|{form}|{first_axis}|{angle}"]["phi"][-1])) > 1.0 \
                if f"{l}|{form}|{first_axis}|{angle}" in runs else False
            label = None
            if axis_name == first_axis or differs:
                label = f"{'δq' if form == 'quaternion' else '2δη δq'} from {angle}°"
                label += f" ({axis_name} only)" if differs else ""
            color = {"quaternion": "C0", "euler": "C3"}[form]
            ax.plot(result.t, phi, styles.get(axis_name, "-"), color=color,
                    alpha=1.0 if float(angle) >= 179.0 else 0.5, lw=1.2, label=label)
        ax.set_title(f"resolved {law}: error angle φ " + ("(eq. 22)" if law == "rate" else "(eq. 36)")
                     + "\nline style = axis: z solid, (1,1,0) dashed, (1,−1,1) dotted", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("φ (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[1, 0]
    deta_grid = np.logspace(-6, 0, 200)
    ax.loglog(deta_grid, 1.0 / (2.0 * deta_grid), "k--", lw=1, label="eq. 44, k0 (2 δη)⁻¹ (k0 = 1)")
    for angle in sweep:
        result = runs[f"acceleration|euler|{sweep_axis}|{angle:g}"]
        deta = np.maximum(np.abs(result["deta"]), 1e-6)  # exactly 180°: drawn at 1e-6
        ax.loglog(deta, result["K0_used"], ".", ms=3, label=f"K0 used, from {angle}°")
    ax.axvline(runs[next(iter(runs))].config.deta_min, color="grey", lw=0.8)
    ax.set_xlabel("|δη| (values below 1e-6 drawn at 1e-6)")
    ax.set_ylabel("K0 applied")
    ax.set_title("eq. 44 gain and its bound |δη| ≥ δη_min = 1e-3")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    for angle in sweep:
        result = runs[f"acceleration|euler|{sweep_axis}|{angle:g}"]
        K0e0 = result["K0_used"] * np.linalg.norm(result.vectors("e0_W"), axis=1)
        ax.plot(result.t, K0e0, label=f"|K0 e0|, from {angle}°")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|K0 e0| (rad/s²)")
    ax.set_title("feedback actually applied (= ‖δq‖ where the bound is inactive)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/near_180", help="output folder")
    parser.add_argument("--short", action="store_true",
                        help="one axis, 180°/179°(/179.9°), 3 s runs, rate k0 = 2 (for the tests)")
    parser.add_argument("--control-period", type=float, default=1e-3, help="s; 0 = continuous")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    outcome = run(args.out, args.short, args.control_period, progress=not args.quiet)
    for name in ("rate", "acceleration", "gain"):
        print(f"\n{name}:\n{outcome['texts'][name]}", end="")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(r.completed for r in outcome["runs"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
