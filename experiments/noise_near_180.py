"""Measurement noise at 180°: the `shortest` sign chatters, the `hybrid` sign does not.

At 180° the two signs of the error quaternion are equally short (δη = 0). The ``shortest``
policy (δη ≥ 0, section II-C) chooses by the sign of the *measured* δη, so orientation noise
makes it switch back and forth while the true error is within the noise of 180°: the δq
feedback (eq. 28) then pushes the hand one way and the other, and it leaves the 180° region
late. The ``hybrid`` policy (Mayhew, Sanfelice & Teel 2011; QuaternionError docstring) keeps
its sign h until ``h δη < −δ``: noise that moves δη by less than δ cannot switch it.

Choice of δ. A rotation noise of angle σ changes the unit quaternion by ‖n − 1‖ = 2 sin(σ/4),
hence δη by at most ≈ sin(σ/2) (0.0087 for σ = 1°, 0.026 for 3°; measured below as
``max_deta_noise``). δ = 0.2, the default, is ~20× that for 1° and ~8× for 3°, so no
Gaussian draw seen here comes near it; a hybrid row with δ = 0.005, *below* the noise's effect,
shows what happens when the rule is broken (it chatters too).

Runs: ``srs7`` (a non-vertical axis, (1,−1,1)/√3; see experiments/near_180.py for why not
t3_776), hand position held, resolved rate, δq feedback, K0 = 0.5, start error exactly 180°,
1 ms control period with the noise redrawn every 1 ms (``orientation_noise_deg`` rms angle,
seeds 0…n−1), log every 2 ms. Per run: ``switch_count`` at the end (SHORTEST: changes of the
applied sign at the 1 ms updates; HYBRID: jumps of h), the time of the last switch, and the
time after which the *true* error (recomputed from the logged joint angles, without noise) stays
below 170°, beside the noiseless closed form (2/k) ln(tan 45° / tan 42.5°) = 0.350 s.

Also per run the rotation the (true) hand travelled, Σ of the angles between successive logged
orientations (:func:`qfb_drake.output.analysis.total_rotation`): chattering shows as travel beyond the
180° − φ(T) that closing the error needs.

Writes into ``--out``: ``runs.csv/.md`` (one row per run), ``table.csv/.md`` (per noise level
and policy, over the seeds), ``runs.npz``, ``noise_near_180.png`` (seed 0 of the first noise
level: per policy δη used and measured, the hysteresis band ±δ or the switching line δη = 0,
every sign switch marked), ``rotation_travelled.png`` (bars per policy and noise level over the
seeds) and ``index.html`` (the report page); prints the summary table.

    python experiments/noise_near_180.py --out results/noise_near_180
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from qfb_drake.output.figures_180 import plot_rotation_travelled, plot_sign_switches, switch_times
from qfb_drake.output.report import write_experiment_report
from qfb_drake import SimulationConfig, simulate
from qfb_drake.output import analysis as an
from qfb_drake.core import closed_form
from qfb_drake.core.choices import FeedbackForm

AXIS = (1.0, -1.0, 1.0)
LEVEL_DEG = 170.0
# (label, sign policy, hysteresis δ)
POLICIES = (("shortest", "shortest", 0.2), ("hybrid δ=0.2", "hybrid", 0.2),
            ("hybrid δ=0.005", "hybrid", 0.005), ("continuous", "continuous", 0.2))


def make_config(policy: str, hysteresis: float, sigma_deg: float, seed: int, k0: float,
                duration: float, angle: float = 180.0) -> SimulationConfig:
    config = SimulationConfig(
        arm="srs7", law="rate", feedback=FeedbackForm.QUATERNION, sign_policy=policy,
        hysteresis=hysteresis, orientation_noise_deg=sigma_deg, noise_seed=seed,
        offset_axis=list(AXIS), offset_angle_deg=angle, K0=k0, duration=duration,
        control_period=1e-3, log_period=2e-3,
    )
    config.circle.speed = 0.0
    return config


def measure(result, label: str, sigma_deg: float, seed: int) -> dict:
    t = result.t
    q_true = an.true_hand_quaternions(result)
    q_meas = an.quaternion_columns(result, "q_WE")
    q_WD = an.quaternion_columns(result, "q_WD")
    phi_true = an.shortest_angle(q_WD, q_true)
    noise = an.shortest_angle(q_true, q_meas)  # angle of the measurement noise rotation
    deta_noise = np.abs(np.abs(result["deta"]) - np.cos(0.5 * phi_true))
    switches = result["switch_count"]
    changed = np.flatnonzero(np.diff(switches) != 0)
    return {
        "sigma_deg": sigma_deg, "policy": label, "seed": seed,
        "switches": int(switches[-1]),
        "last_switch_s": float(t[changed[-1] + 1]) if changed.size else 0.0,
        "t_leave_s": an.time_to_leave(t, np.degrees(phi_true), LEVEL_DEG),
        "noise_rms_deg": float(np.degrees(np.sqrt(np.mean(noise**2)))),
        "max_deta_noise": float(np.max(deta_noise)),
        "phiT_true_deg": float(np.degrees(phi_true[-1])),
        "rotation_deg": float(np.degrees(an.total_rotation(q_true))),
        "completed": result.completed,
    }


def summarize(rows: list[dict], k0: float) -> list[dict]:
    """Per (σ, policy): switch counts and leave times over the seeds."""
    expected = closed_form.travel_time(np.pi, np.radians(LEVEL_DEG), k0, FeedbackForm.QUATERNION)
    out = []
    for sigma in sorted({r["sigma_deg"] for r in rows}):
        for label in [p[0] for p in POLICIES]:
            group = [r for r in rows if r["sigma_deg"] == sigma and r["policy"] == label]
            if not group:
                continue
            switches = np.array([r["switches"] for r in group])
            leave = np.array([r["t_leave_s"] for r in group])
            out.append({
                "sigma_deg": sigma, "policy": label, "seeds": len(group),
                "switches_min": int(switches.min()), "switches_mean": float(switches.mean()),
                "switches_max": int(switches.max()),
                "last_switch_max_s": max(r["last_switch_s"] for r in group),
                "t_leave_min_s": float(leave.min()), "t_leave_mean_s": float(leave.mean()),
                "t_leave_max_s": float(leave.max()), "t_leave_noiseless_s": expected,
                "max_deta_noise": max(r["max_deta_noise"] for r in group),
                "rotation_mean_deg": float(np.mean([r["rotation_deg"] for r in group])),
                "sin_sigma_half": float(np.sin(np.radians(sigma) / 2.0)),
            })
    return out


def run(out, short: bool = False, seeds: int = 8, sigmas=(1.0, 3.0), k0: float = 0.5,
        duration: float = 2.0, progress: bool = True) -> dict:
    """Every (σ, policy, seed); return ``{"rows", "table", "runs", "text"}``."""
    out = Path(out)
    policies = POLICIES
    if short:
        seeds, sigmas, duration, policies = 3, (1.0,), 1.0, (POLICIES[0], POLICIES[1], POLICIES[3])
    rows, runs = [], {}
    for sigma in sigmas:
        for label, policy, delta in policies:
            for seed in range(seeds):
                name = f"{sigma:g}|{label}|{seed}"
                if progress:
                    print(name, file=sys.stderr)
                result = simulate(make_config(policy, delta, sigma, seed, k0, duration))
                if not result.completed:
                    print(f"{name}: {result.message}", file=sys.stderr)
                runs[name] = result
                rows.append(measure(result, label, sigma, seed))
    table = summarize(rows, k0)
    an.write_table(rows, out, "runs", {"max_deta_noise": ".3g"})
    text = an.write_table(table, out, "table", {"max_deta_noise": ".3g", "sin_sigma_half": ".3g",
                                                 "switches_mean": ".1f"})
    an.save_runs(runs, out / "runs.npz")
    figures = plot(runs, rows, out)
    write_experiment_report(out, "Orientation noise at 180°: shortest, hybrid and continuous signs",
                            {"per noise level and policy": table, "every run": rows}, figures,
                            text=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1])
    return {"rows": rows, "table": table, "runs": runs, "text": text}


def plot(runs: dict, rows: list[dict], out: Path) -> list[Path]:
    """``noise_near_180.png``: seed 0 of the first noise level, δη with the band and the switches
    per policy; ``rotation_travelled.png``: the travel per policy and noise level (all seeds)."""
    sigma = next(iter(runs)).split("|")[0]
    seed0 = {label: runs[f"{sigma}|{label}|0"] for label, _, _ in POLICIES
             if f"{sigma}|{label}|0" in runs}
    last = max((float(switch_times(r)[-1]) for r in seed0.values() if len(switch_times(r))),
               default=0.0)
    t_end = min(r.t[-1] for r in seed0.values())
    sign_figure = plot_sign_switches(
        seed0, out / "noise_near_180.png",
        f"start at 180°, {sigma}° rms orientation noise redrawn every 1 ms (seed 0): "
        "the sign the law applies", t_max=min(t_end, max(0.6, 1.2 * last)))
    sigmas = sorted({r["sigma_deg"] for r in rows})
    travel, needed = {}, {}
    for s in sigmas:
        for label, _, _ in POLICIES:
            group = [r for r in rows if r["sigma_deg"] == s and r["policy"] == label]
            if group:
                name = f"{label}\nσ = {s:g}°" if len(sigmas) > 1 else label
                travel[name] = [r["rotation_deg"] for r in group]
                needed[name] = 180.0 - float(np.mean([r["phiT_true_deg"] for r in group]))
    travel_figure = plot_rotation_travelled(
        travel, out / "rotation_travelled.png",
        "rotation travelled by the true hand from 180° (all seeds)", needed,
        "error closed, 180° − φ(T)")
    return [sign_figure, travel_figure]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/noise_near_180", help="output folder")
    parser.add_argument("--short", action="store_true",
                        help="σ = 1°, 3 seeds, shortest, hybrid δ = 0.2 and continuous, 1 s runs (tests)")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--sigma", type=float, nargs="+", default=[1.0, 3.0], help="rms, deg")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    outcome = run(args.out, args.short, args.seeds, tuple(args.sigma), progress=not args.quiet)
    print(outcome["text"], end="")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(r.completed for r in outcome["runs"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
