"""The folders a model may read files from, and the check of every file it pulls in.

A model file is untrusted input: a visual ``file:///any/secret.obj``, a glTF buffer
``../../../secret.bin`` or ``package://x/../../etc/passwd`` would otherwise be read and, in a
meshcat replay, base64-embedded in ``run_replay.html``. :class:`Roots` holds the allowed
folders, the model file's own folder and the folder of every package in the model's package
map (:mod:`qfb_drake.robot.packages`); :meth:`Roots.check` refuses any other path with a
ValueError naming it. The check is on the real path (symbolic links followed), so a link inside
a package that leads out of it is refused too.

:func:`mesh_dependencies` lists the files a mesh pulls in that Drake's meshcat reads and sends
along: a glTF's (``.gltf``, ``.glb``) buffer and image URIs, an OBJ's ``mtllib`` files and
their texture maps, a COLLADA file's ``<init_from>`` images.
"""

from __future__ import annotations

import json
import os
import re
import struct
import xml.etree.ElementTree as ET
from pathlib import Path
from urllib.parse import unquote, urlparse

from qfb_drake.robot.meshes import check_size

_ALLOW = "to allow a folder, give it as a package (--package NAME=FOLDER, config field 'packages')"


class OutsideRoots(ValueError):
    """A file reference that leads outside the model's folder and its packages."""


class Roots:
    """The folders a model's files must lie in (real paths)."""

    def __init__(self, folders=()):
        self._folders: list[Path] = []
        for folder in folders:
            self.add(folder)

    def add(self, folder) -> None:
        real = Path(os.path.realpath(folder))
        if real not in self._folders:
            self._folders.append(real)

    @property
    def folders(self) -> tuple[Path, ...]:
        return tuple(self._folders)

    def contains(self, path) -> bool:
        real = Path(os.path.realpath(path))
        return any(real == root or root in real.parents for root in self._folders)

    def check(self, path, what: str) -> Path:
        """``path`` if it lies inside a root; else :class:`OutsideRoots` naming ``what`` and the path."""
        if not self.contains(path):
            shown = ", ".join(str(f) for f in self._folders[:4]) + (" ..." if len(self._folders) > 4 else "")
            raise OutsideRoots(f"{what} resolves to {os.path.realpath(path)}, outside the model's folder and "
                             f"its packages ({shown}): refused; {_ALLOW}")
        return Path(path)


def check_mesh(path: Path, roots: Roots, what: str) -> None:
    """The mesh file and every file it pulls in (:func:`mesh_dependencies`) inside ``roots``;
    its size within :data:`qfb_drake.robot.meshes.MAX_MESH_BYTES`, checked before its
    references are read (:class:`~qfb_drake.robot.meshes.MeshConversionError` past it)."""
    roots.check(path, what)
    if Path(path).is_file():
        check_size(Path(path))
    for dependency in mesh_dependencies(path):
        roots.check(dependency, f"{what}: file {dependency.name} it references")


def mesh_dependencies(path: Path) -> list[Path]:
    """Files (existing ones) the mesh ``path`` references, resolved against its folder."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".gltf":
            references = _gltf_uris(json.loads(path.read_text(errors="replace")))
        elif suffix == ".glb":
            references = _gltf_uris(_glb_json(path.read_bytes()))
        elif suffix == ".obj":
            return _obj_files(path)
        elif suffix == ".dae":
            references = _dae_images(path)
        else:
            return []
    except (OSError, ValueError, ET.ParseError, struct.error):
        return []  # unreadable: Drake reports it, and it references nothing we could follow
    return _existing(path.parent, references)


def _existing(folder: Path, references) -> list[Path]:
    found = []
    for reference in references:
        if not reference or reference.startswith("data:"):
            continue
        parsed = urlparse(reference)
        text = unquote(parsed.path) if parsed.scheme in ("", "file") else None
        if text is None:
            continue
        candidate = Path(text) if Path(text).is_absolute() else folder / text
        if candidate.exists():
            found.append(candidate)
    return found


def _gltf_uris(document) -> list[str]:
    if not isinstance(document, dict):
        return []
    uris = []
    for key in ("buffers", "images"):
        for item in document.get(key) or ():
            if isinstance(item, dict) and isinstance(item.get("uri"), str):
                uris.append(item["uri"])
    return uris


def _glb_json(data: bytes):
    """The JSON chunk of a binary glTF (magic, version, length; then chunk length, type)."""
    if len(data) < 20 or data[:4] != b"glTF":
        return None
    length, kind = struct.unpack_from("<I4s", data, 12)
    if kind != b"JSON":
        return None
    return json.loads(data[20:20 + length].decode("utf-8", errors="replace"))


_MTL_MAP = re.compile(r"^\s*(map_\w+|bump|disp|decal|refl|norm)\s+(.+?)\s*$", re.IGNORECASE)


def _obj_files(path: Path) -> list[Path]:
    libraries = []
    with path.open(errors="replace") as lines:
        for line in lines:
            if line.startswith("mtllib"):
                libraries += _existing(path.parent, line.split()[1:])
    found = list(libraries)
    for library in libraries:
        with library.open(errors="replace") as lines:
            maps = [m.group(2).split()[-1] for m in map(_MTL_MAP.match, lines) if m]
        found += _existing(library.parent, maps)
    return found


def _dae_images(path: Path) -> list[str]:
    return [(e.text or "").strip() for e in ET.parse(path).getroot().iter()
            if e.tag.rsplit("}", 1)[-1] == "init_from"]
