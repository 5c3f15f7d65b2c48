"""Lyapunov functions along simulated runs: V̇ of the log against eqs. 29, 32, 38 and 41.

Yuan's stability proofs rest on V̇ along the closed loop:

* resolved rate, V = (η − η_d)² + ‖q − q_d‖² = 2 (1 − δη) (eq. 25):
  ``V̇ = −δqᵀ K0 δq`` for e0 = δq (eq. 29) and ``V̇ = −2 δη δqᵀ K0 δq`` for e0 = 2 δη δq (eq. 32);
* resolved acceleration, V of eq. 37 (eq. 25 + ½‖ω − ω_d‖²):
  ``V̇ = −Δωᵀ Kω Δω + Δωᵀ (δq − K0 e0)`` (eq. 38) and, when K0 e0 = δq (eq. 40, or eq. 44
  outside the bound |δη| ≥ δη_min), ``V̇ = −Δωᵀ Kω Δω`` (eq. 41).

Each run logs V (``V``, ``V_eq37``) and the quantities in the formulas; V̇ is taken from the
log by central differences and compared with the formula at every interior sample. With
continuous-time control (control_period = 0) the only differences are numerical, bounded by
:func:`qfb_drake.output.analysis.derivative_tolerance`: the central difference's truncation
h²/6·max|V'''|, rounding 2 eps max|V|/h, and the integration error, measured by re-running at
a 100× tighter integrator accuracy (:func:`qfb_drake.output.analysis.integration_contribution`). The
column ``ratio_2h`` is the discrepancy with every other sample (spacing 2h) over that with h:
≈ 4 shows the O(h²) truncation is all that is left, i.e. the formulas hold.

With the paper's digital 1 ms zero-order hold the hand does not follow eq. 22/36 exactly: the
joint command is that of the last update (a delay of h_c/2 on average) and the hand velocity
J(θ) θ̇_held drifts within the hold as J changes. Both are first order in h_c, so the
discrepancy is O(h_c), not O(h²): the ``zoh_1ms`` and ``zoh_0.5ms`` columns (hold periods 1 and
0.5 ms, same log) and their ratio ≈ 2 show it. It is the hold, not the formulas.

The last case starts at 179.95° (δη = 4.4e-4 < δη_min = 1e-3) with eq. 44: while the bound is
active K0 e0 = (|δη|/δη_min) δq ≠ δq, so eq. 41 fails there while eq. 38 still holds. Where
|δη| crosses δη_min the bounded gain has a kink, so V'' jumps and the central difference is only
first order at that instant; the third-difference estimate of V''' sees the jump (≈ jump/h) and
the bound still covers it, with less margin (measured 1.1e-4 against 1.3e-4): an estimate there,
not a proof.

Runs: ``srs7``, 150° about (1,−1,1)/√3 (a non-coordinate axis; see experiments/near_180.py for
the choice of arm), hand position held, rate K0 = 0.5, acceleration k0 = 1 and Kω = 2, log every
2 ms, integrator accuracy 1e-8 (refined: 1e-10).

Writes into ``--out``: ``table.csv/.md``, ``runs.npz`` and ``lyapunov.png``; prints the table.

    python experiments/lyapunov.py --out results/lyapunov
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from qfb_drake.output.plots import save_figure
from pydrake.systems.analysis import SimulatorConfig

from qfb_drake import SimulationConfig, simulate
from qfb_drake.output import analysis as an
from qfb_drake.core.choices import FeedbackForm

AXIS = (1.0, -1.0, 1.0)
# (name, law, feedback, start angle, formulas compared)
CASES = (
    ("rate δq", "rate", FeedbackForm.QUATERNION, 150.0, ("eq29",)),
    ("rate 2δηδq", "rate", FeedbackForm.EULER_ROTATION, 150.0, ("eq32",)),
    ("accel δq (eq. 40)", "acceleration", FeedbackForm.QUATERNION, 150.0, ("eq41", "eq38")),
    ("accel 2δηδq (eq. 44)", "acceleration", FeedbackForm.EULER_ROTATION, 150.0, ("eq41", "eq38")),
    ("accel eq. 44 from 179.95°", "acceleration", FeedbackForm.EULER_ROTATION, 179.95, ("eq41", "eq38")),
)


def make_config(law: str, form: FeedbackForm, angle: float, duration: float,
                control_period: float = 0.0, log_period: float = 2e-3,
                accuracy: float = 1e-8) -> SimulationConfig:
    config = SimulationConfig(
        arm="srs7", law=law, feedback=form, offset_axis=list(AXIS), offset_angle_deg=angle,
        K0=0.5 if law == "rate" else 1.0, Kw=2.0, duration=duration,
        control_period=control_period, log_period=log_period,
        simulator=SimulatorConfig(accuracy=accuracy),
    )
    config.circle.speed = 0.0
    return config


def eq25_check(result) -> float:
    """max |logged V − eq. 25 from the logged quaternions| (rate law; the sign used is h·sign)."""
    q_WE = an.quaternion_columns(result, "q_WE")
    q_WD = an.quaternion_columns(result, "q_WD")
    sign = np.sign(result["deta"] * np.sum(q_WE * q_WD, axis=1))  # the policy's sign
    sign[sign == 0] = 1.0
    V25 = np.sum((sign[:, None] * q_WE - q_WD) ** 2, axis=1)
    V = result["V"]
    return float(np.max(np.abs(V - V25)))


def run(out, short: bool = False, progress: bool = True) -> dict:
    """Every case continuous, refined and held; return ``{"table", "runs", "text"}``."""
    out = Path(out)
    duration = 0.6 if short else 10.0
    rows, runs = [], {}

    def sim(name, config):
        if progress:
            print(name, file=sys.stderr)
        result = simulate(config)
        if not result.completed:
            print(f"{name}: {result.message}", file=sys.stderr)
        runs[name] = result
        return result

    for label, law, form, angle, formulas in CASES:
        config = make_config(law, form, angle, duration)
        result = sim(f"{label}|continuous", config)
        refined = sim(f"{label}|refined", replace(config, simulator=SimulatorConfig(accuracy=1e-10),
                                                  circle=replace(config.circle)))
        held = {}
        if angle < 179.0:
            for period in (1e-3,) if short else (1e-3, 5e-4):
                held[period] = sim(f"{label}|zoh {period * 1e3:g} ms",
                                   replace(config, control_period=period, circle=replace(config.circle)))
        for formula in formulas:
            integration = an.integration_contribution(result, refined, formula)
            d = an.lyapunov_discrepancy(result, formula, integration=integration)
            d2 = an.lyapunov_discrepancy(result, formula, stride=2)
            row = {
                "case": label, "formula": formula, "h_s": d["bound"]["h"],
                "max_abs_Vdot": d["max_abs_rate"], "max_discrepancy": d["max"],
                "t_of_max_s": d["t_max"], "bound": d["bound"]["total"],
                "truncation": d["bound"]["truncation"], "integration": d["bound"]["integration"],
                "rounding": d["bound"]["rounding"], "ratio_2h": d2["max"] / d["max"],
                "V_eq25_check": eq25_check(result) if law == "rate" else float("nan"),
                "within_bound": d["max"] <= d["bound"]["total"],
            }
            for period, key in ((1e-3, "zoh_1ms"), (5e-4, "zoh_0.5ms")):
                row[key] = (an.lyapunov_discrepancy(held[period], formula)["max"]
                            if period in held else float("nan"))
            row["zoh_ratio"] = row["zoh_1ms"] / row["zoh_0.5ms"]
            rows.append(row)
    text = an.write_table(rows, out, "table", {k: ".3g" for k in rows[0] if k not in ("case", "formula")})
    an.save_runs({k: v for k, v in runs.items() if not k.endswith("refined")}, out / "runs.npz",
                 columns=("t", "V", "V_eq37", "deta", "phi", "K0_used"))
    plot(runs, out / "lyapunov.png")
    return {"table": rows, "runs": runs, "text": text}


def plot(runs: dict, path: Path) -> Path:
    """Per continuous case: V(t); dV/dt of the log beside the formulas; their difference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(CASES), 3, figsize=(14, 2.6 * len(CASES)), squeeze=False)
    for row, (label, law, form, angle, formulas) in zip(axes, CASES):
        result = runs[f"{label}|continuous"]
        rates = an.lyapunov_rates(result)
        t = result.t
        measured = an.central_difference(t, rates["V"])
        row[0].plot(t, rates["V"], label="V " + ("(eq. 25)" if law == "rate" else "(eq. 37)"))
        row[0].set_ylabel("V")
        row[1].plot(t[1:-1], measured, "k", lw=2.5, alpha=0.4, label="dV/dt of the log")
        for i, formula in enumerate(formulas):
            row[1].plot(t, rates[formula], "--", color=f"C{i}", lw=1, label=f"eq. {formula[2:]}")
            row[2].semilogy(t[1:-1], np.maximum(np.abs(measured - rates[formula][1:-1]), 1e-18),
                            color=f"C{i}", lw=1, label=f"|dV/dt − eq. {formula[2:]}|")
        row[1].set_ylabel("dV/dt")
        row[2].set_ylabel("discrepancy")
        for ax in row:
            ax.set_title(label, fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return save_figure(fig, path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/lyapunov", help="output folder")
    parser.add_argument("--short", action="store_true", help="0.6 s runs, 1 ms hold only (for the tests)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    outcome = run(args.out, args.short, progress=not args.quiet)
    print(outcome["text"], end="")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(r.completed for r in outcome["runs"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
