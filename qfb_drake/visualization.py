"""Meshcat: a local server for live viewing, and a recorded replay saved as one HTML file."""

from __future__ import annotations

from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatParams


def start_meshcat(host: str = "localhost", port: int | None = None) -> Meshcat:
    """A Meshcat server listening on ``host`` (localhost unless asked otherwise)."""
    params = MeshcatParams()
    params.host = host
    if port is not None:
        params.port = port
    meshcat = Meshcat(params)
    return meshcat


def save_replay(meshcat: Meshcat, path) -> Path:
    """Write ``meshcat.StaticHtml()`` (scene + recorded animation) to ``path``.

    The page carries the scene, the animation and meshcat's JavaScript, so it opens in a browser
    without a network or a running server.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
