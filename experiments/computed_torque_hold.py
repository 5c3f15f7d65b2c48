"""Computed torque at a fixed control rate: hold the torque, or hold the commanded acceleration.

The 7-DOF ``srs7`` arm, resolved-acceleration law (eq. 34 with eq. 40, k0 = 0.4, Kω = 2),
computed torque (Drake's InverseDynamics) under gravity, the section-V task (90° about the
vertical, circle). With a constant desired orientation the orientation error of the ideal loop
obeys the fixed-axis equation ``φ̈ = −Kω φ̇ − k0 sin(φ/2)`` (:mod:`qfb_drake.output.analysis`,
:func:`~qfb_drake.output.analysis.acceleration_law_angle`, RK4 to ~1e-12); the table gives how far the
simulated φ(t) strays from it, at the end and at worst, for each control period and both
``computed_torque_hold`` placements, and how far from the same law on ideal acceleration servos
(``joint_level: kinematic``, θ̈ = θ̈_C held over the same period):

* ``torque``: the inverse dynamics' torque is sampled and held over the period (a digital torque
  loop): under gravity the held torque is wrong by M(q(t)) θ̈ + h(q(t), θ̇(t)) − its value at the
  tick, so the error is first order in the period;
* ``acceleration``: θ̈_C is held and the inverse dynamics runs on the current state, so the arm
  accelerates exactly as commanded between ticks (the paper's idealised dynamic control).

Writes ``table.csv``/``table.md`` and ``phi_gap.png`` into ``--out``; ``--short`` runs 5 s and
the 1 ms and continuous cases only.

    python experiments/computed_torque_hold.py --out results/computed_torque_hold
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from qfb_drake.output.analysis import acceleration_law_angle, write_table
from qfb_drake.core.choices import HeldSignal
from qfb_drake.run.config import SimulationConfig
from qfb_drake.core.quaternion import physical_angle
from qfb_drake.output.plots import save_figure
from qfb_drake.run.simulate import simulate

PERIODS = (2e-3, 1e-3, 5e-4, 0.0)


def config_for(period: float, hold: HeldSignal, duration: float,
               joint_level: str = "computed_torque") -> SimulationConfig:
    return SimulationConfig(arm="srs7", law="acceleration", joint_level=joint_level, K0=0.4,
                            control_period=period, computed_torque_hold=hold,
                            implementation="fused", duration=duration)


def physical_phi(result) -> np.ndarray:
    return np.array([physical_angle(p) for p in result["phi"]])


def run(out, duration: float = 40.0, periods=PERIODS, progress: bool = True) -> list[dict]:
    out = Path(out)
    rows, curves = [], {}
    # The same law on ideal acceleration servos (θ̈ = θ̈_C held over each period, no dynamics):
    # what a computed-torque loop would do if its inverse dynamics were exact between ticks.
    kinematic = {period: physical_phi(simulate(config_for(period, HeldSignal.TORQUE, duration, "kinematic")))
                 for period in periods}
    for hold in HeldSignal:
        for period in periods:
            if period == 0.0 and hold is not HeldSignal.TORQUE:
                continue  # continuous control holds nothing: one run serves both
            config = config_for(period, hold, duration)
            result = simulate(config, progress=progress)
            phi = physical_phi(result)
            reference = acceleration_law_angle(result.t, np.radians(config.offset_angle_deg), 0.4,
                                               float(config.Kw), config.feedback, config.deta_min)
            gap = np.abs(phi - reference)
            label = "continuous" if period == 0.0 else hold.value
            curves[(label, period)] = (result.t, gap)
            rows.append({
                "hold": label, "control_period_ms": 1e3 * period,
                "final_phi_rad": phi[-1], "reference_phi_rad": reference[-1],
                "final_gap_rad": gap[-1], "max_gap_rad": gap.max(),
                "max_gap_to_ideal_servo_rad": np.abs(phi - kinematic[period]).max(),
                "peak_e_p_m": result.health.peak_position_error,
                "status": result.health.status, "wall_s": result.wall_time,
            })
            if progress:
                print(f"{label:12s} {1e3 * period:4g} ms: |φ − φ_ref|(T) = {gap[-1]:.3g} rad, "
                      f"max {gap.max():.3g}; {result.health.summary_line()}", file=sys.stderr)
    text = write_table(rows, out, "table", formats={"control_period_ms": "g", "wall_s": ".1f"})
    _plot(curves, out / "phi_gap.png")
    print(text)
    return rows


def _plot(curves: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for (label, period), (t, gap) in curves.items():
        name = "continuous" if period == 0.0 else f"hold {label}, {1e3 * period:g} ms"
        ax.semilogy(t[1:], np.maximum(gap[1:], 1e-16), label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|φ − φ_ref| (rad)")
    ax.set_title("srs7, acceleration law, computed torque under gravity (k0 = 0.4)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/computed_torque_hold")
    p.add_argument("--duration", type=float, default=40.0)
    p.add_argument("--short", action="store_true", help="5 s, 1 ms and continuous only")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    duration, periods = (5.0, (1e-3, 0.0)) if args.short else (args.duration, PERIODS)
    run(args.out, duration, periods, progress=not args.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
