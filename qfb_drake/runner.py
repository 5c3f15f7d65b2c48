"""run_to_folder: simulate one configuration and write its logs, figure and meshcat replay."""

import contextlib
from pathlib import Path

import numpy as np

from qfb_drake.closed_form import error_angle as closed_form_error_angle, sampled_error_angle
from qfb_drake.config import FeedbackForm, Law, SignPolicy, SimulationConfig
from qfb_drake.output import save_logs
from qfb_drake.plots import plot_orientation_response
from qfb_drake.report import write_run_report
from qfb_drake.simulate import SimulationResult, simulate
from qfb_drake.visualization import has_geometry, replay_meshcat, save_replay


def initial_error_angle(config: SimulationConfig) -> float:
    r"""φ(0) ∈ [0, 2π] of the error pair the rate law feeds back, from the configured start.

    The hand starts rotated by θ = ``offset_angle_deg`` about the offset axis from the desired
    orientation, so ``q_WD(0)* ⊗ q_WE(0)`` has δη = cos(θ/2), or −cos(θ/2) with
    ``flip_desired_quaternion`` (q_WD → −q_WD negates the pair), and ‖δq‖ = |sin(θ/2)|:
    ``φ = 2 atan2(|sin(θ/2)|, ±cos(θ/2))``. A pair with δη < 0 is (φ' = 2π − φ_short about −r).

    * ``shortest`` negates such a pair, and ``hybrid`` starts with h(0) = sign δη(0): both feed
      back the short-way angle ``min(φ, 2π − φ)``.
    * ``continuous`` keeps the pair: e0 = δq then drives φ' through π to 0, the long way
      (φ̇ = −k sin(φ/2) holds on all of [0, 2π), see :mod:`qfb_drake.closed_form`), so the
      closed form starts from φ' itself.
    * The Euler form e0 = 2 δη δq is the same for both signs of the pair, so under every
      policy the hand turns as from the short-way angle.
    """
    half = 0.5 * np.radians(config.offset_angle_deg)
    deta = -np.cos(half) if config.flip_desired_quaternion else np.cos(half)
    phi = 2.0 * np.arctan2(abs(np.sin(half)), deta)
    if config.sign_policy is SignPolicy.CONTINUOUS and config.feedback is FeedbackForm.QUATERNION:
        return float(phi)
    return float(min(phi, 2.0 * np.pi - phi))


def fixed_axis_angle(config: SimulationConfig, t: np.ndarray, sampled: bool = False):
    """φ(t) of eq. 22's fixed-axis solution when it applies to ``config``, else None.

    It applies to the rate law with a constant desired orientation and an isotropic K0,
    starting from :func:`initial_error_angle`. ``sampled``: the solution under the
    configuration's zero-order hold (:func:`qfb_drake.closed_form.sampled_error_angle`) instead
    of in continuous time.
    """
    K0 = config.resolved_K0()
    if config.law is not Law.RATE or np.size(K0) != 1 or any(config.desired_angular_velocity):
        return None
    phi0, k = initial_error_angle(config), float(np.ravel(K0)[0])
    if sampled and config.control_period > 0.0:
        return sampled_error_angle(t, phi0, k, config.feedback, config.control_period)
    return closed_form_error_angle(t, phi0, k, config.feedback)


def fixed_axis_closed_form(config: SimulationConfig, t: np.ndarray):
    """``(t, ‖δq‖)`` of eq. 22's closed form (continuous time) when it applies, else None."""
    phi = fixed_axis_angle(config, t)
    return None if phi is None else (t, np.sin(0.5 * phi))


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
    (:func:`qfb_drake.visualization.replay_meshcat`). A run without
    geometry (the free hand) writes no replay and needs no Meshcat. A run that stopped before
    its first sample writes its (empty) logs and no figure. ``report_page``: the run's report
    page (:func:`qfb_drake.report.write_run_report`) in ``folder``, or None for none.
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
