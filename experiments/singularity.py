"""A T3-776 rotation through its wrist singularity: exact and damped inverses side by side.

The shipped T3-776-like arm (three-roll 61/61° wrist) starts as in section V but rotated 140°
about the horizontal world axis −y from the desired orientation (``offset_axis: [0, -1, 0]``,
``offset_angle_deg: 140``), resolved-rate law, e0 = δq, K0 = 0.2, ideal rate servos. On its way
back the wrist's joint 5 runs into π, where axes 4, 5 and 6 lie in one plane (the 122° end of
the wrist's range, /work/shared/reference/T3-776.md): J is singular there and det J changes
sign through it. (Rotations that take joint 5 toward its other singular value, 0, turned back at
≥ 0.21 rad on this arm for the horizontal axes we tried, every 30° of azimuth at 120° and 160°,
in continuous time; π is the one a run passes.)

Runs (``inverse`` × control period):

* exact, continuous time: the law's check stops the run at the singularity (σ_min/σ_max < 1e-6);
* exact, 1 ms: the ticks step over it; the exact law's between-ticks check (sign of det J,
  :func:`qfb_drake.core.inverse.crossed_singularity`) stops the run at the tick after the crossing,
  where before it reported ``completed`` with the hand off its path;
* damped (``inverse: damped``, damped least squares), continuous and 1 ms: the run survives,
  joint rates stay within the URDF limits, but the wrist stalls at the singular configuration
  instead of passing it, so the hand gives up orientation and position accuracy there; the run
  health (:mod:`qfb_drake.run.health`, peaks per tick) says so (``completed with warnings``).

For each: status, peak ‖e_p‖, peak joint rate and its ratio to the velocity limit, worst
σ_min/σ_max (per tick), det J sign changes between ticks, and ‖δq‖ against the closed form
(:func:`qfb_drake.run.reference.fixed_axis_closed_form`). Writes per run ``<run>.npz/.csv/.yaml``
(:func:`qfb_drake.output.files.save_logs`), ``singularity.png`` and ``table.csv``/``table.md`` into
``--out``; prints the table. ``--short`` simulates 8 s (the singularity is at ~6.3 s).

    python experiments/singularity.py --out results/singularity
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from qfb_drake.output.analysis import write_table
from qfb_drake.core.choices import InverseKind
from qfb_drake.run.config import SimulationConfig
from qfb_drake.output.files import save_logs
from qfb_drake.output.plots import save_figure
from qfb_drake.run.reference import fixed_axis_closed_form
from qfb_drake.run.simulate import simulate

OFFSET_AXIS = [0.0, -1.0, 0.0]
OFFSET_ANGLE_DEG = 140.0


def config_for(inverse: InverseKind, period: float, duration: float) -> SimulationConfig:
    return SimulationConfig(arm="t3_776", offset_axis=OFFSET_AXIS, offset_angle_deg=OFFSET_ANGLE_DEG,
                            inverse=inverse, control_period=period, duration=duration,
                            log_period=1e-3, implementation="fused")


def sigma_ratio_along(result) -> np.ndarray:
    """σ_min/σ_max of J at every logged q (the plant's Jacobian, independent of the run)."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import JacobianWrtVariable

    from qfb_drake.robot.arms import load_arm, resolve_arm

    arm = resolve_arm(result.config.arm)
    plant = MultibodyPlant(0.0)
    load_arm(plant, arm.url)
    plant.Finalize()
    frame = plant.GetFrameByName(result.config.ee_frame or arm.ee_frame)
    context = plant.CreateDefaultContext()
    out = np.empty(len(result.t))
    for k, q in enumerate(result.joint_positions()):
        plant.SetPositions(context, q)
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3),
                                              plant.world_frame(), plant.world_frame())
        s = np.linalg.svd(J, compute_uv=False)
        out[k] = s[-1] / s[0]
    return out


def run(out, duration: float = 12.0, progress: bool = True) -> dict:
    out = Path(out)
    cases = [(inverse, period) for inverse in InverseKind for period in (0.0, 1e-3)]
    results, rows = {}, []
    for inverse, period in cases:
        name = f"{inverse.value}_{'continuous' if period == 0.0 else f'{1e3 * period:g}ms'}"
        config = config_for(inverse, period, duration)
        result = simulate(config, progress=progress)
        save_logs(result, out, name)
        health = result.health
        t = result.t
        _, closed = fixed_axis_closed_form(config, t)
        result.extras["closed_form"] = closed
        result.extras["sigma_ratio"] = sigma_ratio_along(result)
        joint5 = result[f"q_{result.joint_names[4]}"]
        rows.append({
            "run": name, "status": health.status if result.completed else result.message,
            "t_end_s": result.simulated_time,
            "peak_e_p_m": health.peak_position_error,
            "peak_joint_rate_rad_s": max(health.peak_speeds),
            "peak_rate_over_limit": health.peak_speed_ratio,
            "worst_sigma_ratio": health.worst_sigma_ratio,
            "det_sign_changes": health.det_sign_changes,
            "max_dq_gap_to_closed_form": float(np.max(np.abs(result["dq_norm"] - closed))),
            "final_dq_norm": float(result["dq_norm"][-1]), "closed_form_final": float(closed[-1]),
            "q5_range_rad": f"[{joint5.min():.3f}, {joint5.max():.3f}]",
            "exit_code_strict": health.exit_code(strict=True),
        })
        results[name] = result
        if progress:
            print(f"{name}: {health.summary_line()}", file=sys.stderr)
    text = write_table(rows, out, "table", formats={"t_end_s": ".4g", "det_sign_changes": "g",
                                                     "exit_code_strict": "g"})
    plot(results, out / "singularity.png")
    print(text)
    return {"results": results, "table": rows}


def plot(results: dict, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    for name, result in results.items():
        t = result.t
        rates = np.max(np.abs(np.stack([result[f"v_{n}"] for n in result.joint_names], axis=1)), axis=1)
        axes[0].semilogy(t, np.maximum(result.extras["sigma_ratio"], 1e-12), label=name)
        axes[1].semilogy(t, np.maximum(np.linalg.norm(result.vectors("e_p"), axis=1), 1e-12), label=name)
        axes[2].semilogy(t, np.maximum(rates, 1e-12), label=name)
        axes[3].plot(t, result["dq_norm"], label=name)
    longest = max(results.values(), key=lambda r: r.t[-1])
    axes[3].plot(longest.t, longest.extras["closed_form"], "k--", lw=1, label="closed form (eq. 22)")
    axes[0].set_ylabel("σ_min/σ_max of J")
    axes[1].set_ylabel("‖e_p‖ (m)")
    axes[2].set_ylabel("max |θ̇_i| (rad/s)")
    axes[3].set_ylabel("‖δq‖")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[3].legend(fontsize=8)
    fig.suptitle(f"T3-776: {OFFSET_ANGLE_DEG:g}° about {OFFSET_AXIS}, joint 5 through π")
    return save_figure(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/singularity")
    p.add_argument("--duration", type=float, default=12.0)
    p.add_argument("--short", action="store_true", help="8 s (through the singularity only)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    run(args.out, 8.0 if args.short else args.duration, progress=not args.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
