"""run_to_folder: simulate one configuration and write its logs, figure and meshcat replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qfb_drake.closed_form import dq_norm as closed_form_dq_norm
from qfb_drake.config import Law, SimulationConfig
from qfb_drake.output import save_logs
from qfb_drake.plots import plot_orientation_response
from qfb_drake.report import write_run_report
from qfb_drake.simulate import SimulationResult, simulate
from qfb_drake.visualization import save_replay


def fixed_axis_closed_form(config: SimulationConfig, t: np.ndarray):
    """``(t, ‖δq‖)`` of eq. 22's closed form when it applies to ``config``, else None.

    It applies to the rate law with a constant desired orientation and an isotropic K0.
    """
    K0 = config.resolved_K0()
    if config.law is not Law.RATE or np.size(K0) != 1 or any(config.desired_angular_velocity):
        return None
    phi0 = np.radians(abs(config.offset_angle_deg)) % (2 * np.pi)
    phi0 = min(phi0, 2 * np.pi - phi0)  # the shortest-way angle the error starts from
    return t, closed_form_dq_norm(t, phi0, float(np.ravel(K0)[0]), config.feedback)


def run_to_folder(
    config: SimulationConfig,
    folder,
    stem: str,
    title: str,
    meshcat=None,
    replay: bool = True,
    progress: bool = True,
    realtime_rate: float = 0.0,
    report_page: str | None = "index.html",
) -> SimulationResult:
    """Simulate ``config``; write ``stem``.npz/.csv/.yaml, ``stem``.png and ``stem``_replay.html.

    The replay needs ``meshcat``; without one no replay is written. ``report_page``: the run's
    report page (:func:`qfb_drake.report.write_run_report`) in ``folder``, or None for none.
    """
    folder = Path(folder)
    if meshcat is not None:
        meshcat.Delete()
        meshcat.DeleteRecording()
    result = simulate(config, meshcat=meshcat, record=replay and meshcat is not None,
                      progress=progress, realtime_rate=realtime_rate)
    files = save_logs(result, folder, stem)
    closed = fixed_axis_closed_form(config, result.t)
    files["png"] = plot_orientation_response(result, folder / f"{stem}.png", title, closed)
    if replay and meshcat is not None:
        files["html"] = save_replay(meshcat, folder / f"{stem}_replay.html")
    if report_page is not None:
        files["report"] = write_run_report(folder, result, stem, title, dict(files), page=report_page)
    result.extras["files"] = files
    return result
