"""Figures of the 180° study (experiments/noise_near_180.py, unwinding.py): sign switches, travel.

* :func:`plot_sign_switches`: per sign policy, the δη the law uses and the measured δη of
  q_WD* ⊗ q_WE (sign as measured, no policy), the band where the policy cannot switch (±δ for
  ``hybrid``; the switching line δη = 0 for ``shortest``; ``continuous`` never switches), and a
  tick at every switch of the applied sign, with the count in the panel's title.
* :func:`plot_rotation_travelled`: the rotation the hand travelled per policy, as bars (mean
  over the runs, with the range), each with a mark at the rotation its runs needed (the
  physical error closed, e.g. 180° − φ(T)): what a bar has above its mark is travel wasted.
"""

from __future__ import annotations

import numpy as np

from qfb_drake.output import analysis as an
from qfb_drake.output.plots import plt, save_figure

POLICY_COLOURS = {"shortest": "C3", "continuous": "C2", "hybrid": "C0"}


def colour(label: str) -> str:
    return POLICY_COLOURS.get(label.split()[0], "C7")


def switch_times(result) -> np.ndarray:
    """Times of the logged samples at which the applied sign's switch count went up."""
    changed = np.flatnonzero(np.diff(result["switch_count"]) != 0)
    return result.t[changed + 1]


def measured_deta(result) -> np.ndarray:
    """δη of q_WD* ⊗ q_WE from the logged quaternions (measured, sign kept continuous)."""
    return np.sum(an.quaternion_columns(result, "q_WD") * an.quaternion_columns(result, "q_WE"), axis=1)


def plot_sign_switches(runs: dict, path, title: str, t_max: float | None = None) -> object:
    """One panel per policy; ``runs`` maps a label ("shortest", "hybrid δ=0.2", …) to a
    SimulationResult (its config gives the policy and δ)."""
    labels = list(runs)
    fig, axes = plt.subplots(len(labels), 1, figsize=(10, 2.6 * len(labels) + 0.8), sharex=True,
                             squeeze=False)
    for ax, label in zip(axes[:, 0], labels):
        result = runs[label]
        config = result.config
        policy = getattr(config.sign_policy, "value", config.sign_policy)
        t = result.t
        c = colour(label)
        if policy == "hybrid":
            d = config.hysteresis
            ax.axhspan(-d, d, color=c, alpha=0.12, lw=0,
                       label=f"hysteresis band ±δ = ±{d:g}: h flips only when h δη < −δ")
        elif policy == "shortest":
            ax.axhline(0.0, color=c, lw=1.0, ls="--", label="switching line δη = 0")
        ax.plot(t, measured_deta(result), color="0.55", lw=0.8, label="δη measured (q_WD* ⊗ q_WE)")
        ax.plot(t, result["deta"], color=c, lw=1.6, label="δη used by the law")
        switches = switch_times(result)
        for k, s in enumerate(switches):
            ax.axvline(s, color="k", lw=0.6, alpha=0.6, label="sign switch" if k == 0 else None)
        n = int(result["switch_count"][-1])
        ax.set_title(f"{label}: {n} sign switch{'es' if n != 1 else ''}"
                     + (f", last at {switches[-1]:.3f} s" if len(switches) else ""), fontsize=11,
                     loc="left")
        ax.set_ylabel("δη")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right", ncol=2)
    axes[-1, 0].set_xlabel("time (s)")
    if t_max is not None:
        axes[-1, 0].set_xlim(0.0, t_max)
    fig.suptitle(title, fontsize=12)
    return save_figure(fig, path)


def plot_rotation_travelled(travel: dict, path, title: str, needed: dict | None = None,
                            needed_label: str = "rotation needed (the physical error closed)"):
    """Bars of the rotation travelled (deg) per policy: ``travel`` maps a label to the values
    of its runs (mean drawn, range as an error bar); ``needed`` maps a label to the mean
    rotation its runs needed, drawn as a black mark across the bar."""
    labels = list(travel)
    values = [np.asarray(travel[k], float) for k in labels]
    means = np.array([v.mean() for v in values])
    low = means - np.array([v.min() for v in values])
    high = np.array([v.max() for v in values]) - means
    fig, ax = plt.subplots(figsize=(1.6 * len(labels) + 3.5, 4.2))
    x = np.arange(len(labels))
    bars = ax.bar(x, means, color=[colour(k) for k in labels], alpha=0.85,
                  yerr=np.vstack((low, high)) if any(len(v) > 1 for v in values) else None,
                  capsize=5)
    for bar, v in zip(bars, values):
        text = f"{v.mean():.1f}°" + (f"\n({len(v)} runs)" if len(v) > 1 else "")
        ax.annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                    xytext=(0, 4), textcoords="offset points", ha="center", va="bottom", fontsize=9)
    top = means.max() + high.max()
    if needed:
        for i, label in enumerate(labels):
            if label in needed:
                ax.hlines(needed[label], i - 0.42, i + 0.42, color="k", lw=2.2,
                          label=needed_label if i == 0 else None)
        ax.legend(fontsize=8, loc="upper left")
        top = max(top, max(needed.values()))
    ax.set_xticks(x, labels)
    ax.set_ylabel("rotation travelled by the hand (deg)")
    ax.set_ylim(0, 1.25 * top + 1e-9)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(title, fontsize=11)
    return save_figure(fig, path)
