"""The package map a model is parsed with: Drake's ``PackageMap``, and what it lacks on top.

:func:`populate` fills a parser's ``PackageMap``, the first source of a name winning:

1. the ``packages`` option ``{name: folder}`` (``--package NAME=PATH``): ``PackageMap.Add``;
2. ``package.xml`` files beside or above the model file, nearest first: ``AddPackageXml``;
3. ``ROS_PACKAGE_PATH``: ``PopulateFromRosPackagePath`` (ROS crawl semantics);
4. ROS 2's ``AMENT_PREFIX_PATH``: ``AddPackageXml`` of every ``<prefix>/share/<pkg>/package.xml``
   (the layout of an install space; Drake's ``PopulateFromEnvironment`` would crawl the whole
   prefix).

On top of the map, :class:`ModelFiles` resolves a file reference of the model (``package://``,
``model://``, ``file://``, a relative or absolute path) with ``PackageMap.ResolveUrl`` and
confines it to :class:`~qfb_drake.robot.file_access.Roots` (the model's folder and every
package's folder). One thing Drake lacks is added: a ``package://NAME/...`` whose ``NAME`` no
source knows but whose file lies in the model's own package (its ``package.xml`` says another
``<name>``) or in a folder called ``NAME`` between the model and that package (with no
``package.xml``: the model's folder, or a folder ``NAME`` in it), is mapped to that folder, and
:attr:`ModelFiles.notes` says so. A ``..`` that leaves the package is refused.
"""

from __future__ import annotations

import functools
import os
import threading
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlparse

from pydrake.multibody.parsing import PackageMap

from qfb_drake.robot.file_access import OutsideRoots, Roots

#: Held while the package environment is read, and by a xacro expansion, which points
#: AMENT_PREFIX_PATH at a scratch prefix for its duration (:mod:`qfb_drake.robot.xacro_files`).
ENVIRONMENT_LOCK = threading.Lock()
#: Packages of Drake's default map that are fetched from the network on first use.
_REMOTE_DEFAULTS = frozenset({"drake_models"})


def populate(package_map: PackageMap, model_dir: Path | None, explicit: dict) -> None:
    """Fill ``package_map`` (module docstring): ``explicit``, the package.xml files above
    ``model_dir`` (None: not known yet, a model given as a ``package://`` URL), the environment."""
    _add_explicit(package_map, explicit or {})
    if model_dir is not None:
        _add_above(package_map, model_dir)
    _add_environment(package_map)


def environment_packages() -> tuple:
    """(name, folder) pairs of ROS_PACKAGE_PATH and AMENT_PREFIX_PATH, first first."""
    with ENVIRONMENT_LOCK:  # not while a xacro expansion points AMENT_PREFIX_PATH elsewhere
        return _environment(os.environ.get("ROS_PACKAGE_PATH", ""), os.environ.get("AMENT_PREFIX_PATH", ""))


def package_name(package_xml: Path) -> str | None:
    """The ``<name>`` of a package.xml, read by Drake's ``AddPackageXml``; None if unreadable."""
    scratch = PackageMap.MakeEmpty()
    try:
        scratch.AddPackageXml(str(package_xml))
    except RuntimeError:
        return None
    names = scratch.GetPackageNames()
    return names[0] if names else None


def _add(package_map: PackageMap, name: str, folder) -> None:
    if not package_map.Contains(name):
        package_map.Add(name, str(folder))


def _add_explicit(package_map: PackageMap, explicit: dict) -> None:
    for name, folder in explicit.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"config field 'packages': package names must be strings; got {name!r}")
        path = Path(str(folder)).expanduser()
        if not path.is_dir():
            raise ValueError(f"config field 'packages': folder {path} for package '{name}' does not exist")
        if package_map.Contains(name) and Path(package_map.GetPath(name)).resolve() != path.resolve():
            package_map.Remove(name)  # the user's folder wins over a default
        _add(package_map, name, path.resolve())


def _add_above(package_map: PackageMap, model_dir: Path) -> None:
    for folder in [model_dir, *model_dir.parents]:
        xml = folder / "package.xml"
        name = package_name(xml) if xml.is_file() else None
        if name:
            _add(package_map, name, folder)


def _add_environment(package_map: PackageMap) -> None:
    for name, folder in environment_packages():
        _add(package_map, name, folder)


@functools.lru_cache(maxsize=8)
def _environment(ros_package_path: str, ament_prefix_path: str) -> tuple:
    """Cached on the variables' values: a sweep loads the arm once per run."""
    found = PackageMap.MakeEmpty()
    if ros_package_path:
        found.PopulateFromRosPackagePath()
    for prefix in filter(None, ament_prefix_path.split(os.pathsep)):
        share = Path(prefix) / "share"
        for xml in sorted(share.glob("*/package.xml")) if share.is_dir() else ():
            name = package_name(xml)
            if name:
                _add(found, name, xml.parent)
    return tuple((name, found.GetPath(name)) for name in found.GetPackageNames())


def local_packages(package_map: PackageMap) -> dict:
    """``{name: folder}`` of the map's packages, without fetching a remote one."""
    return {n: Path(package_map.GetPath(n)) for n in package_map.GetPackageNames()
            if n not in _REMOTE_DEFAULTS}


class ModelFiles:
    """Resolves and confines the files one model references (module docstring)."""

    def __init__(self, package_map: PackageMap, model_path: Path):
        self.package_map, self.model_dir = package_map, model_path.parent
        self.roots = Roots([self.model_dir, *local_packages(package_map).values()])
        self.notes: list[str] = []

    def resolve(self, uri: str, what: str) -> Path:
        """The file ``uri`` names, checked to lie inside the roots. ValueError: an unknown
        package, an unsupported scheme, a missing file, or a path outside the roots."""
        parsed = urlparse(uri)
        if parsed.scheme in ("package", "model"):
            self._know(parsed.netloc, unquote(parsed.path).lstrip("/"), uri)
        elif parsed.scheme not in ("", "file") and len(parsed.scheme) > 1:  # 'C:' is a drive
            raise ValueError(f"{what} {uri}: URI scheme '{parsed.scheme}://' is not supported")
        if parsed.scheme in ("package", "model", "file"):
            path = Path(self._drake_resolve(uri, what))
        else:
            path = Path(uri).expanduser()
            path = path if path.is_absolute() else self.model_dir / path
        if parsed.scheme in ("package", "model"):
            base = Path(self.package_map.GetPath(parsed.netloc))
            Roots([base]).check(path, f"{what} {uri} (package '{parsed.netloc}')")
            self.roots.add(base)
        self.roots.check(path, f"{what} {uri}")
        if not path.exists():
            raise ValueError(f"{what} {uri}: file {path} does not exist")
        return path

    def _drake_resolve(self, uri: str, what: str) -> str:
        try:
            return self.package_map.ResolveUrl(uri)
        except RuntimeError as error:  # Drake: the file does not exist (message names it)
            raise ValueError(f"{what} {uri}: {error}") from None

    def _know(self, name: str, rest: str, uri: str) -> None:
        """Map an unknown package name to the model's own package, or refuse it."""
        if self.package_map.Contains(name):
            return
        if ".." in PurePosixPath(rest).parts:
            raise OutsideRoots(f"{uri}: a '..' in a path of the unknown package '{name}' is refused")
        self._map_unknown(name, rest, uri)

    def _map_unknown(self, name: str, rest: str, uri: str) -> None:
        for candidate in self._fallback_folders(name):
            if rest and (candidate / rest).exists():
                self.package_map.Add(name, str(candidate))
                said = package_name(candidate / "package.xml") if (candidate / "package.xml").is_file() else None
                why = f"its package.xml says '{said}'" if said else "no package.xml names it"
                self.notes.append(f"package '{name}' mapped to {candidate} ({why})")
                return
        known = ", ".join(n for n in self.package_map.GetPackageNames()) or "none"
        raise ValueError(
            f"unknown package '{name}' in {uri}: no package.xml beside or above the model, in "
            f"ROS_PACKAGE_PATH or AMENT_PREFIX_PATH names it, and the model's own package holds no "
            f"'{rest}'; give its folder with the 'packages' field (--package {name}=PATH); known: {known}")

    def _fallback_folders(self, name: str) -> list[Path]:
        """The model's own package (nearest package.xml above it) and, between the model and
        that package, folders called ``name`` or holding one; with no package.xml, only the
        model's folder itself (called ``name``, or holding a folder ``name``): never its parent
        or a sibling, which lie outside what the user gave."""
        above = [self.model_dir, *self.model_dir.parents]
        top = next((i for i, f in enumerate(above) if (f / "package.xml").is_file()), None)
        region = above[:top + 1] if top is not None else above[:1]
        found = []
        for folder in region:
            if folder.name == name or (top is not None and folder == above[top]):
                found.append(folder)
            if (folder / name).is_dir():
                found.append(folder / name)
        return found
