"""Tables and figures from a sweep store: per-case summary, convergence times, rotation, basin.

Everything here reads the store (:func:`qfb_drake.sweep.store.read_columns`), so a report can
be made while a sweep runs, or long after, without the spec file. :func:`write_report` writes
them all into one folder (by default :func:`default_folder`, one per store).

* :func:`summarize` — per case: runs, failed, fraction converged by T, convergence-time median
  and 90th percentile, mean rotation travelled, the largest excess of rotation over the initial
  error (when the initial error is drawn), runs rotating more than 200°, sign switches;
* :func:`plot_histograms` — ``convergence_times.png`` and ``rotation.png``, one panel per case;
* :func:`plot_basin` — ``basin.png``: initial error angle against convergence time, coloured
  by sign policy, one panel per case of the other varied fields (runs that did not converge
  by T drawn as crosses at T).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qfb_drake.output.analysis import write_table  # noqa: E402
from qfb_drake.output.plots import save_figure  # noqa: E402
from qfb_drake.output.publish import OutputFolder  # noqa: E402
from qfb_drake.sweep.spec import SweepSpec  # noqa: E402
from qfb_drake.sweep.store import read_columns, read_spec  # noqa: E402

_COLOURS = {"continuous": "tab:red", "shortest": "tab:blue", "hybrid": "tab:green"}


def _percentile(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def summarize(store_path) -> list[dict]:
    """Per-case summary rows of the store (module docstring), in case order."""
    spec = read_spec(store_path)
    done = read_columns(store_path, "done")
    failed = read_columns(store_path, "failed")
    rows = []
    for case in range(spec.n_cases):
        mask = done["case_index"] == case
        converged = done["converged"][mask].astype(bool)
        times = done["t_converge"][mask][converged]
        rotation = done["total_rotation_deg"][mask]
        row = {k: spec.cases[case][k] for k in spec.varied}
        row.update(runs=int(mask.sum()), failed=int(np.sum(failed["case_index"] == case)),
                   fraction_converged=float(converged.mean()) if mask.any() else float("nan"),
                   t_converge_median=_percentile(times, 50), t_converge_p90=_percentile(times, 90),
                   rotation_mean_deg=float(rotation.mean()) if mask.any() else float("nan"))
        if spec.initial_error:
            excess = rotation - done["angle_deg"][mask]
            row["excess_rotation_max_deg"] = float(excess.max()) if mask.any() else float("nan")
        row.update(runs_rotating_over_200_deg=int(np.sum(rotation > 200.0)),
                   switches_total=int(done["switches"][mask].sum()))
        rows.append(row)
    return rows


def write_summary(store_path, out) -> str:
    """``summary.csv`` and ``summary.md`` in ``out``; returns the markdown."""
    rows = summarize(store_path)
    formats = {"fraction_converged": ".3f", "t_converge_median": ".2f", "t_converge_p90": ".2f",
               "rotation_mean_deg": ".1f", "excess_rotation_max_deg": ".1f"}
    return write_table(rows, out, "summary", formats)


def _panels(n: int):
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows + 0.6), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()[:n]


def _title(spec: SweepSpec, n_done: int) -> str:
    duration = spec.base.get("duration", 40.0)
    return f"{spec.name}: {n_done} runs, {spec.draws} draws per case, seed {spec.seed}, T = {duration:g} s"


def plot_histograms(store_path, out) -> list[Path]:
    """``convergence_times.png`` and ``rotation.png`` (one histogram per case) in ``out``."""
    spec = read_spec(store_path)
    done = read_columns(store_path, "done")
    written = []
    for column, name, xlabel in (
            ("t_converge", "convergence_times.png", f"time to φ < {spec.tolerance_deg:g}° (s)"),
            ("total_rotation_deg", "rotation.png", "rotation travelled by the hand (deg)")):
        fig, axes = _panels(spec.n_cases)
        for case, ax in enumerate(axes):
            values = done[column][done["case_index"] == case]
            values = values[np.isfinite(values)]
            ax.hist(values, bins=30, color="tab:blue")
            ax.set_title(spec.case_label(case), fontsize=8)
            ax.set_xlabel(xlabel, fontsize=8)
        fig.suptitle(_title(spec, len(done["idx"])), fontsize=10)
        written.append(save_figure(fig, Path(out) / name, dpi=100))
    return written


def plot_basin(store_path, out) -> Path | None:
    """``basin.png``: initial angle vs convergence time coloured by sign policy (module
    docstring); None when the store has no drawn initial error."""
    spec = read_spec(store_path)
    if not spec.initial_error:
        return None
    done = read_columns(store_path, "done")
    duration = float(spec.base.get("duration", 40.0))
    others = [k for k in spec.varied if k != "sign_policy"]
    keys = sorted({tuple(spec.cases[c][k] for k in others) for c in range(spec.n_cases)}, key=str)
    fig, axes = _panels(len(keys))
    for key, ax in zip(keys, axes):
        for case in range(spec.n_cases):
            if tuple(spec.cases[case][k] for k in others) != key:
                continue
            policy = spec.cases[case].get("sign_policy", spec.base.get("sign_policy", "shortest"))
            mask = done["case_index"] == case
            angle, t = done["angle_deg"][mask], done["t_converge"][mask]
            ok = np.isfinite(t)
            colour = _COLOURS.get(policy, "tab:gray")
            ax.scatter(angle[ok], t[ok], s=4, color=colour, label=f"{policy}", alpha=0.6)
            if np.any(~ok):
                ax.scatter(angle[~ok], np.full(np.sum(~ok), duration), s=12, marker="x", color=colour,
                           label=f"{policy}: not converged by T")
        ax.set_title(", ".join(f"{k}={v}" for k, v in zip(others, key)) or "all cases", fontsize=8)
        ax.set_xlabel("initial error angle (deg)", fontsize=8)
        ax.set_ylabel(f"time to φ < {spec.tolerance_deg:g}° (s)", fontsize=8)
        ax.set_xlim(0, 180)
        ax.legend(fontsize=6, markerscale=2)
    fig.suptitle(_title(spec, len(done["idx"])) + " — convergence basin", fontsize=10)
    return save_figure(fig, Path(out) / "basin.png", dpi=100)


#: Every file :func:`write_report` may write (a later report replaces them all).
REPORT_FILES = ("summary.csv", "summary.md", "convergence_times.png", "rotation.png", "basin.png")


def default_folder(store_path) -> Path:
    """Where a store's report goes by default: ``<store name>_report`` beside it, so two stores
    in one folder keep their own reports."""
    store_path = Path(store_path)
    return store_path.with_name(f"{store_path.stem}_report")


def write_report(store_path, out) -> str:
    """Summary tables and every figure into ``out``, published together
    (:class:`qfb_drake.output.publish.OutputFolder`: staged, ``summary.md`` last; a figure this
    report does not draw, e.g. ``basin.png`` without a drawn initial error, is removed); returns
    the summary markdown."""
    with OutputFolder(out) as folder:
        text = write_summary(store_path, folder.stage)
        plot_histograms(store_path, folder.stage)
        plot_basin(store_path, folder.stage)
        names = sorted(p.name for p in folder.stage.iterdir())
        folder.publish(names, "summary.md", owned=REPORT_FILES)
    return text
