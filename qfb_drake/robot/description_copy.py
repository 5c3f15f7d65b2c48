"""The processed copy of a URDF or SDF file that Drake parses (from a string).

:func:`process` checks the structure (:mod:`qfb_drake.robot.structure`), refuses ``floating``
and ``planar`` joints, drops ``<collision>`` elements (the control loop uses no contact, and
Drake 1.51 rejects STL/DAE collision meshes), drops a ``<mimic>`` from a fixed joint (Drake
refuses a 0-DOF joint that mimics), resolves every visual mesh and texture through
:class:`~qfb_drake.robot.packages.ModelFiles` (confined to the model's roots; a reference
outside them is refused, an unknown package or a missing file drops that visual with a note),
converts meshes meshcat cannot draw to OBJ (:mod:`qfb_drake.robot.meshes`), rewrites their
URIs (and those of textures) to absolute ``file://`` ones (a copy parsed from a string cannot resolve relative paths),
renames a ``<material>`` defined again with another colour, and reads the ``<limit effort>``
and ``<mimic>`` values Drake does not keep. An SDF ``<include>`` is refused (what it pulls in
could not be checked). :func:`check_mjcf` confines an MJCF file's file
references the same way (Drake parses MJCF as it is).
"""

from __future__ import annotations

import contextlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from qfb_drake.robot import meshes, structure
from qfb_drake.robot.file_access import OutsideRoots, check_mesh
from qfb_drake.robot.packages import ModelFiles

_FREE_JOINTS = ("floating", "planar")


@dataclass
class DescriptionCopy:
    text: str  # the processed URDF or SDF
    notes: list  # what was changed or skipped
    efforts: dict  # {joint: <limit effort>}
    mimics: dict  # {follower: (leader, multiplier, offset)} from <mimic> elements
    structure: structure.Structure


def free_joint_error(url: str, name: str, kind: str, parent: str, child: str) -> ValueError:
    return ValueError(
        f"arm model {url}: joint '{name}' is a {kind} joint (between '{parent}' and '{child}'); "
        "qfb_drake welds the arm's root to the world itself: delete the joint (and its parent "
        "link if it is only a 'world' placeholder) or make it type 'fixed', and place the base "
        "with base_position / base_rpy_deg")


#: The deepest element nesting a model file may have (a URDF nests a few levels, an MJCF one level
#: per body of a chain; the processing below walks the tree recursively).
MAX_XML_DEPTH = 256


def parse_xml(text: str, source: str, expected: str) -> ET.Element:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        raise ValueError(f"could not load arm model {source}: not valid XML: {error}") from None
    stack = [(root, 1)]  # the depth, walked without recursion
    while stack:
        element, depth = stack.pop()
        if depth > MAX_XML_DEPTH:
            raise ValueError(f"could not load arm model {source}: elements nested more than "
                             f"{MAX_XML_DEPTH} deep (qfb_drake.robot.description_copy.MAX_XML_DEPTH)")
        stack.extend((child, depth + 1) for child in element)
    if root.tag != expected:
        raise ValueError(f"could not load arm model {source}: the root element is <{root.tag}>, not <{expected}>")
    return root


def process(text: str, source: str, files: ModelFiles, kind: str) -> DescriptionCopy:
    """The processed copy of a URDF (``kind="urdf"``) or SDF file (module docstring)."""
    root = parse_xml(text, source, "robot" if kind == "urdf" else "sdf")
    for joint in root.iter("joint") if kind == "urdf" else ():  # Drake frees a 'floating' child silently
        if joint.get("type") in _FREE_JOINTS:
            raise free_joint_error(source, joint.get("name"), joint.get("type"),
                                   _link_of(joint, "parent"), _link_of(joint, "child"))
    for include in root.iter("include") if kind == "sdf" else ():
        raise ValueError(f"could not load arm model {source}: SDF <include> of "
                         f"{(include.findtext('uri') or '').strip()!r} is not supported (what it pulls in "
                         "cannot be checked before Drake parses it): merge the included model into the file")
    checked = structure.read(root, kind, source)
    parents = {child: parent for parent in root.iter() for child in parent}
    notes = _drop_collisions(root, parents)
    notes += _drop_fixed_mimics(root) if kind == "urdf" else []
    notes += _visual_meshes(root, parents, files, kind)
    if kind == "sdf":
        notes += _textures(root, files, kind)
        return DescriptionCopy(ET.tostring(root, encoding="unicode"), notes, _sdf_efforts(root), {}, checked)
    notes += _textures(root, files, kind) + _rename_materials(root)
    efforts, mimics = _urdf_joint_values(root, source)
    return DescriptionCopy(ET.tostring(root, encoding="unicode"), notes, efforts, mimics, checked)


def _link_of(joint: ET.Element, tag: str) -> str:
    element = joint.find(tag)
    return element.get("link", "?") if element is not None else "?"


def _drop_collisions(root: ET.Element, parents: dict) -> list[str]:
    collisions = list(root.iter("collision"))
    for element in collisions:
        parents[element].remove(element)
    return [f"dropped {len(collisions)} <collision> element(s) (the control loop uses no contact)"] if collisions else []


def _drop_fixed_mimics(root: ET.Element) -> list[str]:
    dropped = []
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if joint.get("type") == "fixed" and mimic is not None:
            joint.remove(mimic)
            dropped.append(joint.get("name", "?"))
    return [f"dropped <mimic> of fixed joint(s) {', '.join(dropped)} (a fixed joint does not move)"] if dropped else []


def _mesh_uri(mesh: ET.Element, kind: str):
    """(get, set) of a visual mesh's file reference: URDF ``filename=``, SDF ``<uri>``."""
    if kind == "urdf":
        return mesh.get("filename"), lambda value: mesh.set("filename", value)
    uri = mesh.find("uri")
    if uri is None:
        return None, None
    return (uri.text or "").strip(), lambda value: setattr(uri, "text", value)


def _visual_meshes(root: ET.Element, parents: dict, files: ModelFiles, kind: str) -> list[str]:
    converted, failed = {}, []
    for visual in list(root.iter("visual")):
        mesh = visual.find("geometry/mesh")
        uri, set_uri = _mesh_uri(mesh, kind) if mesh is not None else (None, None)
        if not uri:
            continue
        try:
            path = files.resolve(uri, "visual mesh")
            check_mesh(path, files.roots, f"visual mesh {uri}")  # confined, its size, its references
            drawable = meshes.for_meshcat(path)
        except OutsideRoots:
            raise
        except (ValueError, meshes.MeshConversionError) as error:
            failed.append(f"{uri} ({error})")
            parents[visual].remove(visual)
            continue
        if drawable != path:
            converted.setdefault(path.suffix.lower().lstrip(".").upper(), set()).add(path)
        set_uri(drawable.resolve().as_uri())
    notes = [f"converted {len(paths)} {suffix} visual mesh(es) to OBJ for meshcat"
             for suffix, paths in converted.items()]
    if failed:
        notes.append(f"{len(failed)} visual mesh(es) not shown: " + "; ".join(failed))
    return notes


_SDF_MAPS = frozenset({"albedo_map", "diffuse_map", "normal_map", "roughness_map", "metalness_map",
                       "ambient_occlusion_map", "emissive_map", "light_map"})


def _texture_refs(root: ET.Element, kind: str):
    """(uri, set) of each texture file reference: URDF ``<texture filename>``, SDF ``*_map``."""
    for element in root.iter():
        if kind == "urdf" and element.tag == "texture" and element.get("filename"):
            yield element.get("filename"), lambda value, e=element: e.set("filename", value)
        elif kind == "sdf" and str(element.tag).rsplit("}", 1)[-1].split(":")[-1] in _SDF_MAPS \
                and (element.text or "").strip():
            yield element.text.strip(), lambda value, e=element: setattr(e, "text", value)


def _textures(root: ET.Element, files: ModelFiles, kind: str) -> list[str]:
    """Texture files: resolved, confined (outside the roots: refused), made absolute."""
    dropped = []
    for uri, set_uri in list(_texture_refs(root, kind)):
        try:
            set_uri(files.resolve(uri, "texture").resolve().as_uri())
        except OutsideRoots:
            raise
        except ValueError as error:
            dropped.append(f"{uri} ({error})")
    return [f"{len(dropped)} texture(s) not found: " + "; ".join(dropped)] if dropped else []


def _material_signature(element: ET.Element) -> tuple:
    return tuple(sorted((child.tag, tuple(sorted(child.attrib.items()))) for child in element))


def _rename_materials(root: ET.Element) -> list[str]:
    definitions: dict[str, tuple] = {}
    renamed = []
    for material in root.iter("material"):
        name = material.get("name")
        if not name or len(material) == 0:  # a reference, not a definition
            continue
        signature = _material_signature(material)
        if name not in definitions:
            definitions[name] = signature
        elif definitions[name] != signature:
            k = 2
            while f"{name}_{k}" in definitions:
                k += 1
            material.set("name", f"{name}_{k}")
            definitions[f"{name}_{k}"] = signature
            renamed.append(f"'{name}' -> '{name}_{k}'")
    return ["material(s) defined twice with different colours renamed: " + ", ".join(renamed)] if renamed else []


def _urdf_joint_values(root: ET.Element, source: str) -> tuple[dict, dict]:
    efforts, mimics = {}, {}
    for joint in root.iter("joint"):
        name, limit, mimic = joint.get("name"), joint.find("limit"), joint.find("mimic")
        try:
            if limit is not None and limit.get("effort") is not None:
                efforts[name] = float(limit.get("effort"))
            if mimic is not None and mimic.get("joint"):
                mimics[name] = (mimic.get("joint"), float(mimic.get("multiplier", 1.0)),
                                float(mimic.get("offset", 0.0)))
        except ValueError:
            raise ValueError(f"could not load arm model {source}: joint '{name}' has a <limit> or "
                             "<mimic> attribute that is not a number") from None
    return efforts, mimics


def _sdf_efforts(root: ET.Element) -> dict:
    efforts = {}
    for joint in root.iter("joint"):
        with contextlib.suppress(TypeError, ValueError):
            efforts[joint.get("name")] = float(joint.findtext("axis/limit/effort"))
    return efforts


# ----------------------------------------------------------------------------- MJCF


_MJCF_DIRS = {"mesh": "meshdir", "texture": "texturedir", "hfield": "assetdir", "skin": "assetdir"}


def check_mjcf(path: Path, files: ModelFiles, seen: frozenset = frozenset()) -> None:
    """Every ``file`` attribute of an MJCF file (and its ``<include>`` files) inside the roots;
    ``<compiler meshdir/texturedir/assetdir>`` are applied as MuJoCo applies them."""
    if path.resolve() in seen:
        raise ValueError(f"MJCF file {path} includes itself")
    seen = seen | {path.resolve()}
    root = parse_xml(path.read_text(), str(path), "mujoco")
    compiler = root.find("compiler")
    dirs = {k: compiler.get(k) for k in ("meshdir", "texturedir", "assetdir")} if compiler is not None else {}
    for element in root.iter():
        for attribute, value in element.attrib.items():
            if not attribute.startswith("file") or not value:
                continue
            folder = dirs.get(_MJCF_DIRS.get(element.tag, "")) or dirs.get("assetdir") or ""
            target = Path(value) if Path(value).is_absolute() else path.parent / folder / value
            what = f"MJCF <{element.tag} {attribute}=\"{value}\">"
            if element.tag == "include":
                files.roots.check(target, what)
                if target.is_file():
                    check_mjcf(target, files, seen)
            else:
                check_mesh(target, files.roots, what)
