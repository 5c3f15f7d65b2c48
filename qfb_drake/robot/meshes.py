"""Visual meshes in a format Drake's meshcat page draws.

Drake 1.51's ``Meshcat`` sends ``.obj``, ``.gltf``/``.glb`` and ``.dae`` meshes to the page
(its log says other formats "will not be visualized"); STL meshes are still sent and make the
browser throw ``TypeError: First argument to DataView constructor must be an ArrayBuffer``,
which leaves the scene empty. :func:`for_meshcat` keeps a drawable mesh as it is and converts
any other format that ``trimesh`` reads (STL, PLY, OFF, ...) to OBJ in a cache folder, named by
the content hash of the source file, so repeated loads reuse the conversion.

The OBJ files hold vertices and faces only (no normals: the page computes them, which halves
the file and the replay page); units are unchanged, so a URDF ``scale`` attribute still applies.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

#: Extensions the meshcat page draws as sent by Drake 1.51 (kept as they are).
DRAWABLE = frozenset({".obj", ".gltf", ".glb", ".dae"})

_CONVERTER_VERSION = b"qfb_drake.robot.meshes obj v1"


class MeshConversionError(ValueError):
    """A visual mesh that could not be made drawable (the message says why)."""


#: The largest mesh file a visual may use (read whole to convert, embedded whole in a replay):
#: 256 MiB, several times the largest visual meshes vendors ship.
MAX_MESH_BYTES = 256 * 2 ** 20


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/qfb_drake/meshes`` (default ``~/.cache``), or this user's own temp
    folder if that is not writable; a folder is used only if it is this user's and nobody
    else may write into it (:func:`_private`), so nobody else can plant a "conversion"."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    for folder in (Path(base) / "qfb_drake" / "meshes",
                   Path(tempfile.gettempdir()) / f"qfb_drake_meshes-{os.getuid()}"):
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK) and _private(folder):
            return folder
    raise MeshConversionError("no private writable cache folder for converted meshes")


def _private(path: Path) -> bool:
    """Owned by this user and not writable by group or others (a symlink is not followed)."""
    st = path.lstat()
    return st.st_uid == os.getuid() and not st.st_mode & 0o022


def for_meshcat(path: Path) -> Path:
    """``path`` itself if meshcat draws it, else an OBJ conversion of it in :func:`cache_dir`.

    Raises :class:`MeshConversionError` if the file is missing or ``trimesh`` cannot read it.
    """
    path = Path(path)
    check_size(path)
    if path.suffix.lower() in DRAWABLE:
        return path
    return convert_to_obj(path)


def check_size(path: Path) -> None:
    """:class:`MeshConversionError` if the mesh file ``path`` is missing or larger than
    :data:`MAX_MESH_BYTES` (checked before anything reads it)."""
    if not path.is_file():
        raise MeshConversionError(f"mesh file {path} does not exist")
    size = path.stat().st_size
    if size > MAX_MESH_BYTES:
        raise MeshConversionError(f"mesh file {path.name} is {size / 2 ** 20:.0f} MiB, more than the "
                                  f"{MAX_MESH_BYTES // 2 ** 20} MiB a visual may be "
                                  "(qfb_drake.robot.meshes.MAX_MESH_BYTES)")


def convert_to_obj(path: Path) -> Path:
    """An OBJ copy of the mesh ``path`` (vertices and faces), cached by content hash."""
    import trimesh

    data = Path(path).read_bytes()
    key = hashlib.sha256(_CONVERTER_VERSION + path.suffix.lower().encode() + data).hexdigest()[:24]
    target = cache_dir() / f"{key}.obj"
    if target.is_file() and not target.is_symlink() and _private(target):
        return target  # else converted again and replaced: a file someone else could have written
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as error:  # trimesh raises many types for unreadable input
        raise MeshConversionError(f"trimesh cannot read {path.name}: {error}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshConversionError(f"{path.name} holds no triangles trimesh can read")
    text = trimesh.exchange.obj.export_obj(
        mesh, include_normals=False, include_color=False, include_texture=False, digits=6,
        header=f"converted from {path.name} by qfb_drake")
    scratch = target.with_suffix(f".{os.getpid()}.tmp")
    scratch.write_text(text)
    os.replace(scratch, target)  # atomic: a parallel run never reads half a file
    return target
