"""Meshcat: a server for the live view, one for recording a replay, and the replay as one HTML file.

Meshcat is started only when a run draws something: the run has geometry (an arm model, not
the free hand) and either a live view or a replay is asked for. Drake's
Meshcat always serves HTTP, so a replay-only run records in a server on the loopback interface
at an ephemeral port (``MeshcatParams.port = 0``; None would mean the first free port from
7000): runs at once, in threads or processes, never collide (:func:`replay_meshcat`).

Such a server cannot be shut down while a diagram that drew into it lives, and in Drake 1.51 a
diagram holding a Python LeafSystem is never freed (drake#22515, drake#23161; measured here:
a diagram with one empty Python LeafSystem and a MeshcatVisualizer keeps its port open after
``del`` and ``gc.collect()``). So a recorder is not created per run but taken from a pool and
returned, cleared, when the run ends. A Meshcat may only be used from the thread that made it,
so the pool is per thread: a process holds one recorder per thread that recorded a replay,
not one per run.
"""

import contextlib
import ipaddress
import logging
import socket
import threading
from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatParams

from qfb_drake.robot.drake_log import collected_drake_warnings


def start_meshcat(host: str = "localhost", port: int | None = None) -> Meshcat:
    """A Meshcat server listening on ``host`` (localhost unless asked otherwise).

    ``port``: None takes the first free port from 7000 (Drake's default, a stable address for
    a browser tab); 0 an ephemeral one; else 1024–65535 (Drake refuses the privileged ones).
    ValueError, naming the host and port, when it cannot listen there.
    """
    if port is not None and port != 0 and not 1024 <= port <= 65535:
        raise ValueError(f"meshcat port must be 1024..65535 (or 0 for any free port); got {port}")
    params = MeshcatParams()
    params.host = host
    params.port = port
    try:
        return Meshcat(params)
    except RuntimeError as e:  # Drake: "Meshcat failed to open a websocket port."
        where = f"{host}:{port}" if port is not None else f"{host} (ports from 7000)"
        raise ValueError(f"meshcat could not listen on {where}: {e}") from None


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        found = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(found) and all(ipaddress.ip_address(a[4][0].split("%")[0]).is_loopback for a in found)


def exposure_warning(host: str, url: str, controls: bool) -> str | None:
    """None for a loopback ``host``; else a warning saying who can reach the page at ``url``
    and what they can do there (``controls``: the page has ``qfb live``'s sliders and Stop)."""
    if is_loopback(host):
        return None
    every = host in ("", "0.0.0.0", "::")
    where = "every network interface of this machine" if every else f"the network interface of {host}"
    can = ("watch the arm, move the desired orientation, the gains and the feedback form, and "
           "press Stop" if controls else "watch the run")
    port = url.rsplit(":", 1)[-1].strip("/")
    return (f"warning: meshcat listens on {where} (--host {host}): anyone who can reach this "
            f"machine on port {port} can open {url} and {can}; meshcat has no password and no "
            f"encryption. Keep --host localhost (the default) and watch from another machine "
            f"through an SSH tunnel (ssh -L {port}:localhost:{port} THIS_MACHINE).")


def has_geometry(config) -> bool:
    """Whether a run of ``config`` has anything to draw (the free hand has no model)."""
    from qfb_drake.robot.arms import FREE_HAND, resolve_arm

    return resolve_arm(config.arm) is not FREE_HAND


_thread_pool = threading.local()  # .idle: this thread's idle recorders


def _new_recorder() -> Meshcat:
    """A loopback Meshcat without its "listening at ..." line: what Drake logs in this thread
    while it starts is collected (safe beside model loads in other threads), its warnings told."""
    with collected_drake_warnings() as warnings:
        meshcat = start_meshcat("127.0.0.1", 0)
    for message in warnings:
        logging.getLogger("drake").warning(message)
    return meshcat


@contextlib.contextmanager
def replay_meshcat():
    """A Meshcat for recording one run's replay: loopback, ephemeral port, this run's alone.

    Taken from this thread's idle recorders (or started), cleared, and given back cleared when
    the block ends (module docstring: why it is not shut down).
    """
    idle = _thread_pool.__dict__.setdefault("idle", [])
    meshcat = idle.pop() if idle else _new_recorder()
    meshcat.Delete()
    meshcat.DeleteRecording()
    try:
        yield meshcat
    finally:
        meshcat.Delete()
        meshcat.DeleteRecording()
        idle.append(meshcat)


def save_replay(meshcat: Meshcat, path) -> Path:
    """Write ``meshcat.StaticHtml()`` (scene + recorded animation) to ``path``.

    The page carries the scene, the animation and meshcat's JavaScript, so it opens in a browser
    without a network or a running server.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
