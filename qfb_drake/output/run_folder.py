"""run_to_folder: simulate one configuration and publish its logs, figure, replay and page at once."""

import contextlib
from pathlib import Path

from qfb_drake.output.files import record_files, save_logs
from qfb_drake.output.plots import plot_orientation_response
from qfb_drake.output.publish import OutputError, OutputFolder
from qfb_drake.output.replay import has_geometry, replay_meshcat, save_replay
from qfb_drake.output.report import write_run_report
from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.reference import fixed_axis_closed_form
from qfb_drake.run.simulate import SimulationResult, simulate


def run_files(stem: str, report_page: str | None) -> set[str]:
    """Every file name a run ``stem`` may write (what a later run of that stem replaces)."""
    names = {f"{stem}{suffix}" for suffix in (".npz", ".csv", ".yaml", ".png", "_replay.html")}
    return names | ({report_page} if report_page else set())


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

    ``folder``: a path, claimed here before the simulation starts, or an
    :class:`~qfb_drake.output.publish.OutputFolder` the caller claimed (and releases). The files
    are written into its staging folder and published together, the record ``stem``.yaml last
    with the size and SHA-256 of every other file; files of an earlier run of ``stem`` that this
    run does not write are removed (:mod:`qfb_drake.output.publish`). An unusable folder, or a
    write that fails (full disk), raises :class:`~qfb_drake.output.publish.OutputError` and
    leaves the folder as it was.

    ``meshcat``: a live view to draw into (and record the replay in). Without one, a replay
    is recorded in a loopback Meshcat of this run alone
    (:func:`qfb_drake.output.replay.replay_meshcat`). A run without
    geometry (the free hand) writes no replay and needs no Meshcat. A run that stopped before
    its first sample writes its (empty) logs and no figure. ``report_page``: the run's report
    page (:func:`qfb_drake.output.report.write_run_report`) in ``folder``, or None for none.
    """
    with contextlib.ExitStack() as stack:
        out = folder if isinstance(folder, OutputFolder) else stack.enter_context(OutputFolder(folder))
        result, recorder, replay_url = _simulate(config, meshcat, replay, progress, realtime_rate, stack)
        try:
            staged = _write(result, out.stage, stem, title, recorder, report_page)
        except OSError as e:
            raise OutputError(f"could not write the results into {out.path}: {e}; the folder was "
                              "left as it was") from None
        published = out.publish([p.name for p in staged.values()], f"{stem}.yaml",
                                owned=run_files(stem, report_page))
    result.extras["files"] = {kind: published[p.name] for kind, p in staged.items()}
    result.extras["replay_meshcat_url"] = replay_url  # the recorder's address, if one was used
    return result


def _simulate(config, meshcat, replay, progress, realtime_rate, stack):
    """The run, and the Meshcat that recorded its replay (None for none) with its address when
    it is this run's own recorder."""
    geometry = has_geometry(config)
    record = replay and geometry
    if not geometry:
        meshcat = None
    replay_url = None
    if meshcat is not None:
        meshcat.Delete()
        meshcat.DeleteRecording()
    elif record:
        meshcat = stack.enter_context(replay_meshcat())
        replay_url = meshcat.web_url()
    result = simulate(config, meshcat=meshcat, record=record, progress=progress,
                      realtime_rate=realtime_rate)
    return result, meshcat if record else None, replay_url


def _write(result, folder: Path, stem: str, title: str, recorder, report_page) -> dict:
    """Every file of the run into ``folder`` (the staging folder), the record's file list last."""
    files = save_logs(result, folder, stem)
    if recorder is not None:
        files["html"] = save_replay(recorder, folder / f"{stem}_replay.html")
    if len(result.t):
        closed = fixed_axis_closed_form(result.config, result.t)
        files["png"] = plot_orientation_response(result, folder / f"{stem}.png", title, closed)
    if report_page is not None:
        files["report"] = write_run_report(folder, result, stem, title, dict(files), page=report_page)
    record_files(files["yaml"], [p for kind, p in files.items() if kind != "yaml"])
    return files
