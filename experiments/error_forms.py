"""Three orientation-error forms side by side, δq, 2δη δq and φ r, with Drake's DiffIK as reference.

The forms (``feedback``): e0 = δq = sin(φ/2) r (eq. 28), e0 = 2 δη δq = sin φ r (eq. 30, also
the rotation-matrix residual ½ vee(R_dᵀR − RᵀR_d) of geometric control on SO(3)) and the
logarithm e0 = φ r (Drake's DiffIK, pink, mink), in the same loop: resolved rate (eq. 20,
K0 = 0.5) and resolved acceleration (eq. 34, k0 = 1, Kω = 2; K0 = k0 for δq and φ r, eq. 44's
k0 (2 δη)⁻¹ for 2δη δq). About a fixed axis the rate law gives φ̇ = −k sin(φ/2), −k sin φ and
−k φ (:mod:`qfb_drake.core.closed_form`). DiffIK (:mod:`qfb_drake.run.diffik`) is the log form
with the gain 1/h, bounded by the arm's joint velocity limits: a user's default.

Tasks (the hand's position held unless said; 1 ms control period, log every 10 ms):

* ``start``: srs7, error about (1,−1,1)/√3 of 10°, 90°, 150°, 179°, 179.9°; for the rate law
  also the log form at K0 = 0.5/π, whose peak rate (at 180°) is δq's;
* ``noise``: srs7, rate law from exactly 180° with 1° rms orientation noise (DiffIK: on its
  target), seeds 0…n−1, the ``shortest`` and ``hybrid`` (δ = 0.2) sign policies;
* ``rotating``: srs7, 90° start, desired orientation turning at ω_d = (0, 0, 0.05) rad/s in W
  (86° in 30 s, within the joint limits);
* ``section_v``: the paper's task on t3_776 (circle of 0.2 m at 0.1 m/s, 90° yaw, K0 = 0.2);
* ``sign``: t3_776, 30° about the vertical with q_WD started in the other hemisphere
  (δη(0) < 0), each sign policy: the rotation travelled shows who unwinds.

Per run: ``t_conv_s``, the time after which the physical error stays below 1° (∞: not within
the run), beside ``t_conv_ref_s`` from the fixed-axis reference where one applies;
``rotation_deg``, the rotation the (true) hand travelled; ``peak_rate_deg_s``, its peak angular
speed; ``peak_K0e0``, the peak of the applied ‖K0 e0‖ (rad/s for the rate law, rad/s² for the
acceleration law) and ``K0_used_max`` (eq. 44's gain); the final physical error ``phiT_deg``;
for noise, the sign switches and ``t_leave_170_s``; for section V, ‖δq‖ at 10, 20, 30 s and
the peak position error; ``health``, the run's health status (for DiffIK: whether it ends
held at a joint limit, which its QP keeps and the laws do not).

Writes into ``--out``: ``start``, ``noise``, ``rotating``, ``section_v``, ``sign`` tables
(.csv/.md), ``error_forms.png`` (φ(t) from 90° and 179.9°, both laws, and the feedback
magnitude against φ), ``convergence.png`` (t_conv against the start angle), ``travel.png``
(rotation travelled under noise and under each sign policy) and ``index.html``.

    python experiments/error_forms.py --out results/error_forms
"""

import argparse
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qfb_drake import SimulationConfig, simulate
from qfb_drake.core import closed_form
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.output import analysis as an
from qfb_drake.output.figures_180 import plot_rotation_travelled
from qfb_drake.output.plots import save_figure
from qfb_drake.output.report import write_experiment_report
from qfb_drake.robot.drake_log import drake_log_level
from qfb_drake.run.diffik import diffik_run
from qfb_drake.core.quaternion import physical_angle

FORMS = (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION, FeedbackForm.LOGARITHM)
LOG_SLOW = "log, K0 = 0.5/π"  # the log form at δq's peak rate (rate law)
SYMBOL = {"quaternion": "δq", "euler": "2δη δq", "log": "φ r", "diffik": "DiffIK", LOG_SLOW: "φ r, K0/π"}
COLOUR = {"quaternion": "C0", "euler": "C3", "log": "C2", "diffik": "k", LOG_SLOW: "C8"}
AXIS = (1.0, -1.0, 1.0)
GAINS = {"rate": 0.5, "acceleration": 1.0}  # K0 (rate), k0 (acceleration); Kω = 2
KW = 2.0
CONVERGED_DEG = 1.0
TABLES = ("start", "noise", "rotating", "section_v", "sign")


@dataclass
class Case:
    """One run of a task: its table, its labels (the row's first columns) and its config;
    ``diffik``: run Drake's DiffIK on the config's task instead of the law."""

    table: str
    labels: dict
    config: SimulationConfig
    diffik: bool = False


def make_config(law: str, form, arm: str = "srs7", held: bool = True, **fields) -> SimulationConfig:
    fields = {"offset_axis": list(AXIS), "log_period": 0.01, "K0": GAINS[law], "Kw": KW, **fields}
    config = SimulationConfig(arm=arm, law=law, feedback=form, **fields)
    if held:
        config.circle.speed = 0.0  # hold the position: only the orientation moves
    return config


def cases_for(table: str, law: str, fields: dict, labels: dict, diffik: bool = True, **config):
    """The three forms (and DiffIK, once per task) on one configuration."""
    out = [Case(table, {**labels, "law": law, "feedback": form.value}, make_config(law, form, **config, **fields))
           for form in FORMS]
    if diffik:
        out.append(Case(table, {**labels, "law": "diffik", "feedback": "log, gain 1/h"},
                        make_config("rate", FORMS[0], **config, **fields), diffik=True))
    return out


def plan(short: bool) -> list[Case]:
    """Every run of the five tasks (module docstring); ``short``: a few, briefly."""
    angles, laws, duration = ((179.9,), ("rate",), 3.0) if short else \
        ((10.0, 90.0, 150.0, 179.0, 179.9), ("rate", "acceleration"), 30.0)
    cases = []
    for law in laws:
        for angle in angles:
            fields = dict(offset_angle_deg=angle, duration=duration)
            cases += cases_for("start", law, fields, {"phi0_deg": angle}, diffik=law == laws[0])
            if law == "rate":  # the log form at δq's peak rate: K0 π = 0.5
                cases.append(Case("start", {"phi0_deg": angle, "law": law, "feedback": LOG_SLOW},
                                  make_config(law, FeedbackForm.LOGARITHM, K0=GAINS[law] / math.pi,
                                              **fields)))
    seeds, noise_duration = (1, 1.0) if short else (6, 3.0)
    for policy in ("shortest", "hybrid"):
        for seed in range(seeds):
            cases += cases_for("noise", "rate", dict(offset_angle_deg=180.0, duration=noise_duration,
                                                     orientation_noise_deg=1.0, noise_seed=seed,
                                                     sign_policy=policy, log_period=2e-3),
                               {"policy": policy, "seed": seed}, diffik=policy == "shortest")
    for law in laws:
        cases += cases_for("rotating", law, dict(offset_angle_deg=90.0, duration=duration,
                                                 desired_angular_velocity=[0.0, 0.0, 0.05]),
                           {"w_d": "0.05 rad/s about z"}, diffik=law == laws[0])
    cases += [Case("section_v", {"law": "rate", "feedback": form.value},
                   SimulationConfig(feedback=form, duration=10.0 if short else 40.0)) for form in FORMS]
    cases.append(Case("section_v", {"law": "diffik", "feedback": "log, gain 1/h"},
                      SimulationConfig(duration=10.0 if short else 40.0), diffik=True))
    for law in laws:
        for policy in ("continuous",) if short else ("continuous", "shortest", "hybrid"):
            cases += cases_for("sign", law, dict(arm="t3_776", offset_axis=[0.0, 0.0, 1.0],
                                                 offset_angle_deg=30.0, flip_desired_quaternion=True,
                                                 sign_policy=policy, duration=duration),
                               {"policy": policy}, diffik=law == laws[0] and policy == "continuous")
    return cases


# ----------------------------------------------------------------------------- measurements


@dataclass
class Trace:
    """What the measurements read, from a run of the law or of DiffIK: the true hand q_WE,
    the desired q_WD (N, 4), the position error ‖e_p‖, and the law's logs (None for DiffIK)."""

    t: np.ndarray
    q_WE: np.ndarray
    q_WD: np.ndarray
    e_p: np.ndarray
    health: str = "completed"  # the law's RunHealth status; for DiffIK, a joint held at its limit
    result: object = None


def run_case(case: Case) -> Trace:
    if case.diffik:
        run = diffik_run(case.config)
        stuck = run.joints_at_limit()
        return Trace(run.t, run.q_WE, run.q_WD, np.linalg.norm(run.p_WE - run.p_WD, axis=1),
                     health=f"ends at the limit of {', '.join(stuck)}" if stuck else "completed")
    result = simulate(case.config)
    if not result.completed:
        print(f"{case.labels}: {result.message}", file=sys.stderr)
    noisy = case.config.orientation_noise_deg > 0.0
    q_WE = an.true_hand_quaternions(result) if noisy else an.quaternion_columns(result, "q_WE")
    return Trace(result.t, q_WE, an.quaternion_columns(result, "q_WD"),
                 np.linalg.norm(result.vectors("e_p"), axis=1), result.health.status, result)


def measure(case: Case, trace: Trace) -> dict:
    """One row: the labels, then the measurements of the module docstring."""
    t, phi = trace.t, np.degrees(an.shortest_angle(trace.q_WD, trace.q_WE))
    steps, dt = an.rotation_steps(trace.q_WE), np.diff(t)
    row = {**case.labels, "t_conv_s": an.time_to_leave(t, phi, CONVERGED_DEG),
           "t_conv_ref_s": reference_time(case), "rotation_deg": float(np.degrees(steps.sum())),
           "peak_rate_deg_s": float(np.degrees(np.max(steps[dt > 0] / dt[dt > 0]))),
           "phiT_deg": float(phi[-1]), "peak_position_error_m": float(trace.e_p.max())}
    r = trace.result
    K0e0 = None if r is None else r["K0_used"] * np.linalg.norm(r.vectors("e0_W"), axis=1)
    row["peak_K0e0"] = math.nan if r is None else float(K0e0.max())
    row["K0_used_max"] = math.nan if r is None else float(r["K0_used"].max())
    if case.table == "noise":
        row["switches"] = math.nan if r is None else int(r["switch_count"][-1])
        row["t_leave_170_s"] = an.time_to_leave(t, phi, 170.0)
    if case.table == "section_v":  # ‖δq‖ = sin(φ/2), beside eq. 22's closed form (DiffIK: none)
        for s in (x for x in (10.0, 20.0, 30.0) if x <= t[-1] + 1e-9):
            row[f"dq_{s:.0f}s"] = float(np.sin(np.radians(np.interp(s, t, phi)) / 2.0))
            row[f"dq_{s:.0f}s_ref"] = math.nan if case.diffik else \
                float(closed_form.dq_norm(s, math.pi / 2, 0.2, case.config.feedback))
    row["completed"] = True if r is None else r.completed
    row["health"] = trace.health
    return row


def reference_time(case: Case) -> float:
    """t_conv of the fixed-axis reference where one applies (constant desired orientation, no
    noise, position held), from the angle of the pair the law starts with; else NaN."""
    c = case.config
    if case.diffik or c.orientation_noise_deg > 0.0 or any(c.desired_angular_velocity) \
            or c.circle.speed != 0.0:
        return math.nan
    from qfb_drake.run.reference import initial_error_angle

    form, k = FeedbackForm(c.feedback), float(np.ravel(c.resolved_K0())[0])
    phi0 = initial_error_angle(c)
    if c.law == "acceleration" and c.sign_policy == "continuous" and c.flip_desired_quaternion:
        phi0 = 2.0 * math.pi - math.radians(c.offset_angle_deg)  # eq. 44's sign unwinds too
    if c.law == "rate":
        return closed_form.travel_time(phi0, math.radians(CONVERGED_DEG), k, form) if phi0 > 0 else 0.0
    t = np.arange(0.0, 4.0 * c.duration, 1e-3)
    phi = an.acceleration_law_angle(t, phi0, k, KW, form, c.deta_min)
    return an.time_to_leave(t, np.degrees(physical_angle(phi)), CONVERGED_DEG)


# ----------------------------------------------------------------------------- figures


def plot_responses(traces: list, path: Path) -> Path:
    """φ(t) of the start task from 90° and 179.9° per law (DiffIK dashed), and the orientation
    feedback |K0 e0|/k0 against φ for each form and law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laws = sorted({c.labels["law"] for c, _ in traces if c.labels["law"] != "diffik"}, reverse=True)
    fig, axes = plt.subplots(1, len(laws) + 1, figsize=(5.2 * (len(laws) + 1), 4.3))
    for ax, law in zip(axes, laws):
        for case, trace in traces:
            if case.labels["law"] not in (law, "diffik") or case.labels["phi0_deg"] not in (90.0, 179.9):
                continue
            form = "diffik" if case.diffik else case.labels["feedback"]
            phi = np.degrees(an.shortest_angle(trace.q_WD, trace.q_WE))
            ax.semilogy(trace.t, np.maximum(phi, 1e-3), "--" if case.diffik else "-", color=COLOUR[form],
                        lw=1.2, alpha=1.0 if case.labels["phi0_deg"] > 90 else 0.5,
                        label=f"{SYMBOL[form]} from {case.labels['phi0_deg']:g}°")
        ax.axhline(CONVERGED_DEG, color="grey", lw=0.8)
        ax.set(title=f"resolved {law}: physical error angle", xlabel="time (s)", ylabel="φ (deg)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[-1]
    phi = np.linspace(0.0, np.pi, 721)
    for form in FORMS:
        ax.plot(np.degrees(phi), closed_form.rate_function(phi, form), color=COLOUR[form.value],
                label=f"rate law, |e0| = {SYMBOL[form.value]}")
        ax.plot(np.degrees(phi), an.acceleration_feedback_magnitude(phi, 1.0, form, 1e-3), ":",
                color=COLOUR[form.value], label=f"acceleration law, |K0 e0|/k0 ({SYMBOL[form.value]})")
    ax.set(title="feedback magnitude against the error angle", xlabel="φ (deg)", ylabel="per unit gain")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def plot_convergence(rows: list[dict], path: Path) -> Path:
    """t_conv against the start angle per law and form (the start task)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.3))
    for law, style in (("rate", "-o"), ("acceleration", "--s"), ("diffik", ":^")):
        for form in ("quaternion", "euler", "log", LOG_SLOW, "log, gain 1/h"):
            group = [r for r in rows if r["law"] == law and r["feedback"] == form]
            if group:
                key = "diffik" if law == "diffik" else form
                ax.semilogy([r["phi0_deg"] for r in group], [r["t_conv_s"] for r in group], style,
                            color=COLOUR[key], label=f"{law}, {SYMBOL[key]}")
    ax.set(title=f"time to stay below {CONVERGED_DEG:g}° (∞ not drawn)", xlabel="start error (deg)",
           ylabel="t_conv (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def plot_travel(tables: dict, path: Path) -> Path:
    """Bars: rotation travelled from 180° under noise (per form and policy) and for the 30°
    start with δη(0) < 0 under ``continuous``, beside what closing the error needed."""
    travel, needed = {}, {}
    for row in tables["noise"]:
        name = f"{row['policy']}\n{SYMBOL['diffik' if row['law'] == 'diffik' else row['feedback']]}\n180°+noise"
        travel.setdefault(name, []).append(row["rotation_deg"])
        needed[name] = 180.0 - row["phiT_deg"]
    for row in tables["sign"]:
        if row["policy"] == "continuous" and row["law"] in ("rate", "diffik"):
            name = f"continuous\n{SYMBOL['diffik' if row['law'] == 'diffik' else row['feedback']]}\n30°, δη<0"
            travel[name] = [row["rotation_deg"]]
            needed[name] = 30.0 - row["phiT_deg"]
    return plot_rotation_travelled(travel, path, "rotation travelled by the hand (rate law)", needed,
                                   "error closed")


# ----------------------------------------------------------------------------- the experiment


def run(out, short: bool = False, progress: bool = True) -> dict:
    """Run :func:`plan`; return ``{"tables": {task: rows}, "texts": {task: markdown}}``."""
    out = Path(out)
    tables, traces = {name: [] for name in TABLES}, []
    for case in plan(short):
        if progress:
            print(case.table, case.labels, file=sys.stderr)
        with drake_log_level(logging.ERROR):  # DiffIK's "stuck" at its speed limits
            trace = run_case(case)
        tables[case.table].append(measure(case, trace))
        if case.table == "start":
            traces.append((case, trace))
    formats = {"t_conv_s": ".3g", "t_conv_ref_s": ".3g", "rotation_deg": ".1f", "phiT_deg": ".3g",
               "peak_rate_deg_s": ".3g", "peak_position_error_m": ".2g"}
    texts = {name: an.write_table(rows, out, name, formats) for name, rows in tables.items()}
    figures = [plot_responses(traces, out / "error_forms.png"),
               plot_convergence(tables["start"], out / "convergence.png"),
               plot_travel(tables, out / "travel.png")]
    write_experiment_report(out, "Orientation-error forms side by side: δq, 2δη δq, φ r and DiffIK",
                            {name: rows for name, rows in tables.items()}, figures, formats=formats,
                            text=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1])
    return {"tables": tables, "texts": texts}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/error_forms", help="output folder")
    parser.add_argument("--short", action="store_true",
                        help="179.9° only, rate law, one noise seed, continuous sign only, short runs (tests)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    outcome = run(args.out, args.short, progress=not args.quiet)
    for name, text in outcome["texts"].items():
        print(f"\n{name}:\n{text}", end="")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(r["completed"] for rows in outcome["tables"].values() for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
