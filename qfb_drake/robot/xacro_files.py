"""Xacro files, expanded with the ``xacro`` package's public API, and treated as what they are: code.

A xacro file is a program. Its ``${...}`` expressions are Python evaluated by xacro, and they
can reach ``os.system`` (through ``python.vars`` / ``python.type``); expanding a file runs
them with this process's rights (xacro's own guard, no ``__`` names, does not stop that). So a
xacro model is expanded only when the user says it is trusted (``trust_xacro``,
``--trust-xacro``): otherwise loading refuses it before reading it (:func:`untrusted_message`).
When trusted, :func:`expand` prints a one-line notice naming the file on stderr (once per file
and process) and the load summary notes it. No other model format executes anything.
:func:`is_xacro` says whether loading a model file expands xacro (also for a ``.urdf`` whose
XML uses xacro, as some vendors ship).

``$(find pkg)`` resolves through xacro's own lookup, ``ament_index_python``'s
``get_package_share_directory``, which reads ``AMENT_PREFIX_PATH``. For the expansion that
variable points at a scratch prefix whose ament index lists exactly the packages of the
model's package map (``share/<pkg>`` a link to the package's folder), so ``$(find)`` and
``package://`` agree; the scratch paths are replaced by the packages' folders in the result.
Every file xacro included must lie inside the model's roots
(:class:`~qfb_drake.robot.file_access.Roots`). xacro keeps module-level state and the variable is
process-wide, so expansions hold :data:`qfb_drake.robot.packages.ENVIRONMENT_LOCK`.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from pathlib import Path

from qfb_drake.robot.packages import ENVIRONMENT_LOCK, ModelFiles, local_packages

_NOTICED: set[str] = set()
_SNIFF_BYTES = 65536
_PACKAGE_NAME = re.compile(r"[a-zA-Z0-9][a-zA-Z0-9_-]+")  # REP 127, as ament_index_python checks
_NOT_FOUND = re.compile(r"package '([^']+)' not found")


def is_xacro(model) -> bool:
    """Whether loading ``model`` (a path, ``file://`` URL, ``package://`` URL or arm name)
    expands xacro: its name ends in ``.xacro``, or it is a local ``.urdf`` whose text uses the
    xacro namespace. A ``package://`` URL is judged by its name alone."""
    text = str(model)
    if text.lower().endswith(".xacro"):
        return True
    if text.startswith("file://"):
        text = text[len("file://"):]
    elif "://" in text:
        return False
    path = Path(text).expanduser()
    if path.suffix.lower() != ".urdf" or not path.is_file():
        return False
    with path.open("rb") as file:
        head = file.read(_SNIFF_BYTES)
    return b"xmlns:xacro" in head or b"<xacro:" in head


def untrusted_message(path: Path) -> str:
    """Why a xacro model is refused without ``trust_xacro``, and how to allow it."""
    return (f"arm model {path} is a xacro file: expanding it runs the Python in its ${{...}} "
            "expressions with your rights, so it is refused unless you trust it: pass --trust-xacro "
            "(config field 'trust_xacro')")


def notice(path: Path) -> str:
    """The one-line notice, printed on stderr once per file and process."""
    line = (f"qfb: expanding xacro file {path}: xacro runs the Python in its ${{...}} "
            "expressions with your rights; load only files you trust")
    if str(path) not in _NOTICED:
        _NOTICED.add(str(path))
        print(line, file=sys.stderr, flush=True)
    return line


def expand(path: Path, files: ModelFiles) -> str:
    """The URDF text of the xacro file ``path`` (module docstring); ValueError on failure."""
    import xacro

    notice(path)
    with ENVIRONMENT_LOCK, tempfile.TemporaryDirectory(prefix="qfb_ament_") as scratch:
        share = Path(scratch) / "share"
        folders = _ament_prefix(share, files)
        try:
            with _environment("AMENT_PREFIX_PATH", scratch):
                text = xacro.process_file(str(path)).toxml()
        except Exception as error:  # xacro raises its own exception types, wrapping others
            raise _expansion_error(path, error) from None
        for include in xacro.all_includes:  # while the scratch links exist
            files.roots.check(include, f"xacro file {path}: included file {include}")
    prefix = re.escape(str(share)) + r"/([^/\s\"'<>]+)"
    return re.sub(prefix, lambda m: folders.get(m.group(1), m.group(0)), text)


def _ament_prefix(share: Path, files: ModelFiles) -> dict:
    """An ament index under ``share`` listing the package map's local packages; {name: folder}."""
    index = share / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    folders = {}
    for name, folder in local_packages(files.package_map).items():
        if _PACKAGE_NAME.fullmatch(name):
            (index / name).touch()
            (share / name).symlink_to(folder, target_is_directory=True)
            folders[name] = str(folder)
    return folders


@contextlib.contextmanager
def _environment(name: str, value: str):
    saved = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = saved


def _expansion_error(path: Path, error: BaseException) -> ValueError:
    chain, seen = [error], set()
    while chain[-1] is not None and id(chain[-1]) not in seen:
        seen.add(id(chain[-1]))
        last = chain[-1]
        chain.append(getattr(last, "exc", None) or last.__cause__ or last.__context__)
    for item in chain:
        match = _NOT_FOUND.search(str(item)) if item is not None else None
        if match:
            name = match.group(1)
            return ValueError(
                f"could not expand xacro file {path}: $(find {name}): unknown package; give its "
                f"folder with --package {name}=PATH (config field 'packages')")
    return ValueError(f"could not expand xacro file {path}: {error}")
