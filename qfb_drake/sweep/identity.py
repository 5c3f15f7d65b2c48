"""What a sweep's numbers depend on besides its spec: the model files and the code.

:func:`identity` is kept in the store beside the spec's hash; a resume whose identity differs
is refused with :func:`changes` (so one store never mixes the results of two models or two
versions of the code). It holds

* ``qfb_drake``, ``drake``: the installed versions;
* ``source``: SHA-256 over the names and contents of the ``qfb_drake`` package's Python files,
  which sees an edit of the code that did not raise the version;
* ``models``: SHA-256 of the files of each model the spec's runs load: for a registered arm
  every file of the shipped models folder (:func:`qfb_drake.robot.arms.models_dir`), for a
  model path or URL that file itself (the files a xacro includes and the meshes a model names
  are not hashed); a file that cannot be found is recorded as ``missing``.

The arms are those of every case (base and case fields) and every value of a random ``arm``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import qfb_drake
from qfb_drake.output.files import file_sha256
from qfb_drake.robot.loading import model_path
from qfb_drake.robot.xacro_files import is_xacro
from qfb_drake.robot.arms import ARMS, FREE_HAND, models_dir, resolve_arm
from qfb_drake.run import config as cfg

MISSING = "missing"


def _tree_hash(folder: Path, pattern: str) -> str:
    """One SHA-256 over the relative names and contents of ``folder``'s files matching ``pattern``."""
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts):
        digest.update(path.relative_to(folder).as_posix().encode() + b"\0" + file_sha256(path).encode())
    return digest.hexdigest()


def _model_path(url: str, packages: dict) -> Path | None:
    """The file a model URL or path names, found as loading finds it
    (:func:`qfb_drake.robot.loading.model_path`: the given packages, the model's own, the
    environment's); None when it cannot be resolved now."""
    from pydrake.multibody.parsing import PackageMap

    try:
        return model_path(url, PackageMap(), packages or {})
    except ValueError:
        return None


def model_hashes(arm: str, packages: dict) -> dict[str, str]:
    """``{file: sha256}`` of what loading ``arm`` reads (module docstring)."""
    spec = resolve_arm(arm)
    if spec is FREE_HAND:
        return {}
    if spec.url in {a.url for a in ARMS.values()}:
        return {"qfb_drake models folder": _tree_hash(models_dir(), "*")}
    path = _model_path(spec.url, packages)
    return {spec.url: file_sha256(path) if path is not None and path.is_file() else MISSING}


def _arms(spec) -> set[tuple[str, str]]:
    """(arm, packages as sorted items) of every case and every random arm value."""
    default = cfg.SimulationConfig().arm
    found = set()
    for case in range(spec.n_cases):
        data = spec.config_data(case)
        packages = tuple(sorted((data.get("packages") or {}).items()))
        arms = [data.get("arm", default)]
        arms += [v for d in spec.random if d.name == "arm" for v in d.extremes()]
        found |= {(str(a), packages) for a in arms}
    return found


def xacro_models(spec) -> list[str]:
    """The arms of ``spec`` whose loading expands xacro (runs the Python in its expressions)."""
    return sorted({arm for arm, _ in _arms(spec) if is_xacro(arm)})


def identity(spec) -> dict:
    """The versions, the code's hash and the model files' hashes of ``spec`` (module docstring)."""
    models: dict[str, str] = {}
    for arm, packages in sorted(_arms(spec)):
        models.update(model_hashes(arm, dict(packages)))
    return {"qfb_drake": cfg.distribution_version("qfb_drake"), "drake": cfg.distribution_version("drake"),
            "source": _tree_hash(Path(qfb_drake.__file__).parent, "*.py"), "models": models}


def changes(old: dict, new: dict) -> list[str]:
    """What differs between two identities, in words."""
    said = [f"{name} {old.get(name)} → {new.get(name)}" for name in ("qfb_drake", "drake")
            if old.get(name) != new.get(name)]
    if old.get("source") != new.get("source"):
        said.append("the qfb_drake code (the hash of its Python files)")
    before, after = old.get("models") or {}, new.get("models") or {}
    for name in sorted(set(before) | set(after)):
        if before.get(name) != after.get(name):
            said.append(f"model file {name} ({before.get(name, 'absent')[:12]} → {after.get(name, 'absent')[:12]})")
    return said
