"""Meshcat: a server for the live view, one for recording a replay, and the replay as one HTML file.

Meshcat is started only when a run draws something: the run has geometry (an arm model, not
the free hand) and either a live view or a replay is asked for (:func:`needs_meshcat`). Drake's
Meshcat always serves HTTP, so a replay-only run binds the loopback interface on an ephemeral
port (``MeshcatParams.port = 0``; None would mean the first free port from 7000) and the server
is released when the run ends (:func:`replay_meshcat`): runs at once never collide.
"""

import contextlib
import logging
from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatParams


def start_meshcat(host: str = "localhost", port: int | None = None) -> Meshcat:
    """A Meshcat server listening on ``host`` (localhost unless asked otherwise).

    ``port``: None takes the first free port from 7000 (Drake's default, a stable address for
    a browser tab); 0 an ephemeral one.
    """
    params = MeshcatParams()
    params.host = host
    params.port = port
    return Meshcat(params)


def has_geometry(config) -> bool:
    """Whether a run of ``config`` has anything to draw (the free hand has no model)."""
    from qfb_drake.arms import FREE_HAND, resolve_arm

    return resolve_arm(config.arm) is not FREE_HAND


def needs_meshcat(config, live: bool, replay: bool) -> bool:
    """Meshcat is started only for a run with geometry and a live view or a replay."""
    return (live or replay) and has_geometry(config)


@contextlib.contextmanager
def replay_meshcat():
    """A Meshcat for recording only: loopback, ephemeral port, released on exit.

    The server stops when the last reference goes (the diagram's visualizer holds one while
    it lives), so callers must not keep the yielded object or the diagram beyond the block.
    """
    drake_log = logging.getLogger("drake")  # no "Meshcat listening at ..." for a recorder
    level = drake_log.level
    drake_log.setLevel(logging.WARNING)
    try:
        meshcat = start_meshcat("127.0.0.1", 0)
    finally:
        drake_log.setLevel(level)
    try:
        yield meshcat
    finally:
        del meshcat


def save_replay(meshcat: Meshcat, path) -> Path:
    """Write ``meshcat.StaticHtml()`` (scene + recorded animation) to ``path``.

    The page carries the scene, the animation and meshcat's JavaScript, so it opens in a browser
    without a network or a running server.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
