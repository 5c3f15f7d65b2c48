"""run_to_folder: simulate one configuration and write its logs, figure and meshcat replay."""

import contextlib
from pathlib import Path

from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.reference import fixed_axis_closed_form
from qfb_drake.output.files import save_logs
from qfb_drake.output.plots import plot_orientation_response
from qfb_drake.output.report import write_run_report
from qfb_drake.run.simulate import SimulationResult, simulate
from qfb_drake.output.replay import has_geometry, replay_meshcat, save_replay


def run_to_folder(
    config: SimulationConfig,
    folder,
    stem: str,
    title: str,
    meshcat=None,
    replay: bool = True,
    progress: bool = True,
    realtime_rate: float | None = None,
    report_page: str | None = "index.html",
) -> SimulationResult:
    """Simulate ``config``; write ``stem``.npz/.csv/.yaml, ``stem``.png and ``stem``_replay.html.

    ``meshcat``: a live view to draw into (and record the replay in). Without one, a replay
    is recorded in a loopback Meshcat of this run alone
    (:func:`qfb_drake.output.replay.replay_meshcat`). A run without
    geometry (the free hand) writes no replay and needs no Meshcat. A run that stopped before
    its first sample writes its (empty) logs and no figure. ``report_page``: the run's report
    page (:func:`qfb_drake.output.report.write_run_report`) in ``folder``, or None for none.
    """
    folder = Path(folder)
    replay_url = None
    record = replay and has_geometry(config)
    if not has_geometry(config):
        meshcat = None
    with contextlib.ExitStack() as stack:
        if meshcat is not None:
            meshcat.Delete()
            meshcat.DeleteRecording()
        elif record:
            meshcat = stack.enter_context(replay_meshcat())
            replay_url = meshcat.web_url()
        result = simulate(config, meshcat=meshcat, record=record, progress=progress,
                          realtime_rate=realtime_rate)
        files = save_logs(result, folder, stem)
        if record:
            files["html"] = save_replay(meshcat, folder / f"{stem}_replay.html")
    if len(result.t):
        closed = fixed_axis_closed_form(config, result.t)
        files["png"] = plot_orientation_response(result, folder / f"{stem}.png", title, closed)
    if report_page is not None:
        files["report"] = write_run_report(folder, result, stem, title, dict(files), page=report_page)
    result.extras["files"] = files
    result.extras["replay_meshcat_url"] = replay_url  # the recorder's address, if one was used
    return result
