"""Figures in the layout of the paper's Figs. 4 and 5 (matplotlib, written as PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qfb_drake.run.simulate import SimulationResult  # noqa: E402


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Lay out ``fig``, write it as PNG to ``path`` (folders made as needed), close it."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_orientation_response(result: SimulationResult, path, title: str, closed_form=None) -> Path:
    """‖δq‖, roll/pitch/yaw errors and ‖e_p‖ against time, as in Figs. 4/5.

    ``closed_form``: optional ``(t, dq_norm)`` drawn dashed over the simulated ‖δq‖.
    """
    t = result.t
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.5), sharex=True)
    ax = axes[0]
    ax.plot(t, result["dq_norm"], label="simulated")
    if closed_form is not None:
        ax.plot(closed_form[0], closed_form[1], "k--", lw=1, label="closed form (eq. 22, fixed axis)")
    ax.set_ylabel("‖δq‖")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right")
    ax.grid(True, alpha=0.3)
    ax = axes[1]
    for name, label in (("roll_err", "roll"), ("pitch_err", "pitch"), ("yaw_err", "yaw")):
        ax.plot(t, np.degrees(result[name]), label=label)
    ax.set_ylabel("orientation error (deg)")
    ax.legend(loc="upper right")
    ax.grid(True, alpha=0.3)
    ax = axes[2]
    ax.plot(t, 1e3 * np.linalg.norm(result.vectors("e_p"), axis=1))
    ax.set_ylabel("‖e_p‖ (mm)")
    ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_comparison(results: dict[str, SimulationResult], path, title: str) -> Path:
    """‖δq‖ of several runs on one log-scale axis (convergence rates of eqs. 29 and 32)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for label, result in results.items():
        ax.semilogy(result.t, np.maximum(result["dq_norm"], 1e-16), label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("‖δq‖")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return save_figure(fig, path)
