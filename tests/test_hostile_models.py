"""Hostile and broken model files (issue 19): each is a small file written into ``tmp_path``.

Structural defects (a loop of joints, a link with two parents, lower > upper, zero or invalid
masses under computed torque) are ValueErrors naming the element, in ``load_arm`` and in
``qfb run`` / ``qfb pose`` / ``qfb arms`` (exit 2, one ``qfb`` line, nothing simulated); a
defect that used to hang runs under a time limit. Files a model pulls in from outside its
folder and packages (``file:///...``, a glTF buffer ``../``, ``package://x/../..``, an OBJ
material library) are refused with the path named, so no replay can embed them. A xacro file
is code: its ``${...}`` can run a shell command, and loading it logs a notice naming it.
"""

from __future__ import annotations

import json
import re
import signal
import textwrap
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.apps.cli import main
from qfb_drake.robot.arms import load_arm
from qfb_drake.robot.loading import LoadOptions
from qfb_drake.robot.xacro_files import is_xacro
from test_vendor_models import JOINTS, Q0, arm_urdf, package_xml, write

LIMIT_S = 20  # a load takes well under a second; the defects this guards against hung forever


@pytest.fixture(autouse=True)
def mesh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


@contextmanager
def time_limit(seconds: int = LIMIT_S):
    """Fail (instead of hanging) if the block runs longer than ``seconds``."""
    def expired(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: a hang")
    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def load(path, **options):
    plant = MultibodyPlant(0.0)
    with time_limit():
        arm = load_arm(plant, str(path), LoadOptions(**{"ee_frame": "tool0", **options}))
    return plant, arm


def cli_refuses(command: str, path: Path, tmp_path, capsys, message: str, *extra) -> None:
    """``qfb COMMAND`` exits 2 with one ``qfb`` line containing ``message``, writes nothing."""
    out = tmp_path / f"out_{command}"
    argv = {"run": ["run", "--arm", str(path), "--ee-frame", "tool0", "--q0", *map(str, Q0),
                    "--duration", "0.1", "--out", str(out)],
            "pose": ["pose", "--arm", str(path), "--ee-frame", "tool0", "--out", str(out)],
            "arms": ["arms", str(path)]}[command] + list(extra)
    with time_limit():
        code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("qfb") and message in err and "Traceback" not in err, err
    assert not (out / "run_replay.html").exists() and not (out / "run.npz").exists()


# ----------------------------------------------------------------------------- structure


def cycle_urdf() -> str:
    """joint1's parent is link6, the hand's link: base_link is left alone, links 1-6 a loop."""
    return arm_urdf().replace('<parent link="base_link"/><child link="link1"/>',
                              '<parent link="link6"/><child link="link1"/>')


def two_parents_urdf() -> str:
    """link3 hangs from joint3 (on link2) and from an extra joint on link1."""
    extra = ('<joint name="brace" type="revolute"><parent link="link1"/><child link="link3"/>'
             '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>')
    return arm_urdf().replace("</robot>", extra + "</robot>")


def world_cycle_urdf() -> str:
    """Every link a joint's child: base_link hangs from link6 (no root at all)."""
    return arm_urdf().replace("</robot>", '<joint name="closing" type="fixed"><parent link="link6"/>'
                                          '<child link="base_link"/></joint></robot>')


STRUCTURE = {
    "loop": (cycle_urdf, r"joints \[.*'joint1'.*\] form a kinematic loop"),
    "no root": (world_cycle_urdf, r"no root link \(every link is a joint's child\): joints \[.*'closing'"),
    "two parents": (two_parents_urdf, r"link 'link3' has two parents \(joints 'joint3' and 'brace'\)"),
    "lower > upper": (lambda: arm_urdf().replace('lower="-2.0" upper="2.0"', 'lower="2.0" upper="-2.0"', 1),
                      r"joint 'joint2' has lower limit 2.0 above its upper limit -2.0"),
    "NaN limit": (lambda: arm_urdf().replace('upper="2.5"', 'upper="nan"', 1), r"joint 'joint3' has a NaN limit"),
    "unknown link": (lambda: arm_urdf().replace('<child link="link4"/>', '<child link="link44"/>'),
                     r"joint 'joint4' has child link 'link44', which is not a link of the file"),
}


@pytest.mark.parametrize("case", STRUCTURE)
def test_a_broken_structure_is_a_value_error_naming_the_element(tmp_path, case):
    text, message = STRUCTURE[case]
    urdf = write(tmp_path / "arm.urdf", text())
    with pytest.raises(ValueError, match=message):
        load(urdf)


@pytest.mark.parametrize("command", ["run", "pose", "arms"])
@pytest.mark.parametrize("case", ["loop", "lower > upper"])
def test_the_cli_refuses_a_broken_structure_with_exit_2(tmp_path, capsys, command, case):
    message = {"loop": "form a kinematic loop",
               "lower > upper": "joint 'joint2' has lower limit 2.0 above its upper limit -2.0"}[case]
    urdf = write(tmp_path / "arm.urdf", STRUCTURE[case][0]())
    cli_refuses(command, urdf, tmp_path, capsys, message)


def test_a_drake_abort_while_parsing_becomes_a_value_error_naming_the_model(tmp_path):
    """Drake's failed C++ assertion reaches Python as SystemExit; MJCF is parsed by Drake
    without the URDF checks, so its lower > upper reaches Drake's joint.h."""
    mjcf = write(tmp_path / "arm.xml", textwrap.dedent("""\
        <mujoco model="m"><worldbody><body name="base"><body name="l1">
          <joint name="j1" type="hinge" axis="0 0 1" range="1 -1" limited="true"/>
          <geom type="box" size="0.1 0.1 0.1" mass="1"/></body></body></worldbody></mujoco>"""))
    with pytest.raises(ValueError, match=r"could not load arm model '.*arm\.xml': .*lower_limits"):
        load(mjcf, ee_frame=None)


def zero_masses(text: str) -> str:
    return re.sub(r'<mass value="[^"]*"/>', '<mass value="0"/>', text)


@pytest.mark.parametrize("case,edit,message", [
    ("zero mass everywhere", zero_masses, r"joint 'joint1' moves no mass"),
    ("negative mass", lambda t: t.replace('<mass value="4.0"/>', '<mass value="-4.0"/>', 1),
     r"link 'link1' has mass -4.0"),
    ("negative inertia", lambda t: t.replace('ixx="0.0325"', 'ixx="-0.0325"', 1),
     r"link 'link1' has an inertia that is not physically valid"),
    ("triangle inequality", lambda t: t.replace('izz="0.005"', 'izz="0.5"', 1),
     r"link 'link1' has an inertia that is not physically valid"),
])
def test_masses_are_checked_where_computed_torque_needs_them(tmp_path, capsys, case, edit, message):
    urdf = write(tmp_path / "arm.urdf", edit(arm_urdf()))
    with pytest.raises(ValueError, match=r"computed torque needs the model's masses.*" + message):
        load(urdf, dynamics=True)
    _, arm = load(urdf)  # kinematic joints do not use them: a note
    assert any(re.search(message, n) and "unused: kinematic joints" in n for n in arm.summary.notes)
    out = tmp_path / "out"
    code = main(["run", "--arm", str(urdf), "--ee-frame", "tool0", "--q0", *map(str, Q0),
                 "--joint-level", "computed_torque", "--duration", "0.1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and re.search(message, err) and not (out / "run.npz").exists(), err


def test_a_massless_tool_link_is_fine_for_computed_torque(tmp_path):
    """tool0 has no <inertial>, the fingers are massless: the controlled joints still move mass."""
    text = arm_urdf(gripper=True).replace('<mass value="0.1"/>', '<mass value="0"/>')
    assert text.count('<mass value="0"/>') == 2
    _, arm = load(write(tmp_path / "arm.urdf", text), dynamics=True)
    assert arm.joint_names == JOINTS


# ----------------------------------------------------------------------------- files outside


def secret(tmp_path) -> Path:
    """A file outside the model's package, which no replay may embed."""
    path = tmp_path / "secret" / "secret.obj"
    path.parent.mkdir(parents=True)
    trimesh.creation.box((0.1, 0.1, 0.1)).export(str(path))
    return path


def arm_package(tmp_path, visual) -> Path:
    package = tmp_path / "ws" / "arm_pkg"
    package_xml(package, "arm_pkg")
    (package / "meshes").mkdir(parents=True)
    return write(package / "urdf" / "arm.urdf", arm_urdf(visual=visual))


def mesh(uri: str):
    return lambda name: f'<visual><geometry><mesh filename="{uri}"/></geometry></visual>'


def gltf(path: Path, buffer_uri: str) -> Path:
    """A one-triangle glTF whose buffer is the file ``buffer_uri`` names."""
    document = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
                "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
                "buffers": [{"uri": buffer_uri, "byteLength": 36}],
                "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}],
                "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                               "min": [0, 0, 0], "max": [1, 1, 0]}]}
    path.write_text(json.dumps(document))
    return path


def test_a_visual_file_uri_outside_the_package_is_refused(tmp_path, capsys):
    target = secret(tmp_path)
    urdf = arm_package(tmp_path, mesh(target.as_uri()))
    with pytest.raises(ValueError, match=rf"visual mesh {re.escape(target.as_uri())} resolves to "
                                         rf"{re.escape(str(target))}, outside the model's folder"):
        load(urdf)
    cli_refuses("run", urdf, tmp_path, capsys, str(target))


def test_a_gltf_buffer_outside_the_package_is_refused(tmp_path, capsys):
    target = tmp_path / "secret.bin"
    target.write_bytes(np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], np.float32).tobytes())
    urdf = arm_package(tmp_path, mesh("package://arm_pkg/meshes/link.gltf"))
    relative = "../../../" + target.name  # meshes/ -> arm_pkg/ -> ws/ -> tmp_path
    gltf(urdf.parents[1] / "meshes" / "link.gltf", relative)
    with pytest.raises(ValueError, match=rf"file secret.bin it references resolves to {re.escape(str(target))}"):
        load(urdf)
    cli_refuses("run", urdf, tmp_path, capsys, str(target))


def test_a_gltf_buffer_inside_the_package_is_drawn(tmp_path):
    urdf = arm_package(tmp_path, mesh("package://arm_pkg/meshes/link.gltf"))
    buffer = urdf.parents[1] / "meshes" / "link.bin"
    buffer.write_bytes(np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], np.float32).tobytes())
    gltf(urdf.parents[1] / "meshes" / "link.gltf", "link.bin")
    _, arm = load(urdf)
    assert not any("not shown" in n for n in arm.summary.notes)


@pytest.mark.parametrize("uri", ["package://x/../../../secret/secret.obj",
                                 "package://arm_pkg/../../secret/secret.obj",
                                 "../../../secret/secret.obj"])
def test_a_path_that_climbs_out_of_the_package_is_refused(tmp_path, uri):
    """On the old loader the unknown package 'x' was mapped to the model's folder because the
    climbed-to file existed."""
    target = secret(tmp_path)
    urdf = arm_package(tmp_path, mesh(uri))
    assert target.is_file()
    with pytest.raises(ValueError, match=r"refused"):
        load(urdf)


def test_an_obj_material_library_outside_the_package_is_refused(tmp_path):
    outside = tmp_path / "secret.mtl"
    outside.write_text("newmtl m\nKd 1 0 0\n")
    urdf = arm_package(tmp_path, mesh("package://arm_pkg/meshes/link.obj"))
    obj = urdf.parents[1] / "meshes" / "link.obj"
    trimesh.creation.box((0.1, 0.1, 0.1)).export(str(obj))
    obj.write_text(f"mtllib ../../../{outside.name}\n" + obj.read_text())
    with pytest.raises(ValueError, match=rf"file secret.mtl it references resolves to {re.escape(str(outside))}"):
        load(urdf)


def test_an_mjcf_mesh_outside_the_model_folder_is_refused(tmp_path):
    target = secret(tmp_path)
    mjcf = write(tmp_path / "model" / "arm.xml", textwrap.dedent(f"""\
        <mujoco model="m"><compiler meshdir="../secret"/>
          <asset><mesh name="s" file="{target.name}"/></asset>
          <worldbody><body name="l1"><joint name="j1" type="hinge"/>
            <geom type="mesh" mesh="s" mass="1"/></body></worldbody></mujoco>"""))
    with pytest.raises(ValueError, match=rf"MJCF <mesh file=\"secret.obj\"> resolves to {re.escape(str(target))}"):
        load(mjcf, ee_frame=None)


# ----------------------------------------------------------------------------- xacro is code


def evil_xacro(marker: Path) -> str:
    """A ``${...}`` that reaches os.system through python.vars / python.type (no '__' names)."""
    return textwrap.dedent(f"""\
        <?xml version="1.0"?>
        <robot name="evil" xmlns:xacro="http://www.ros.org/wiki/xacro">
          <xacro:property name="g" value="${{python.vars(python.type(xacro.tokenize))['__globals__']}}"/>
          <xacro:property name="run" value="${{python.vars(python.type(g))['__get__'](g, xacro.tokenize)['os'].system('touch {marker}')}}"/>
          <link name="base${{run}}"/>
        </robot>""")


def test_a_xacro_file_is_code_refused_unless_trusted(tmp_path, capfd):
    """A xacro file is a program: without ``trust_xacro`` loading refuses it, through the
    library and every command, and runs nothing (no marker). Trusted, it runs — the risk the
    user took — and loading names the file, before running it, on one line, and notes it."""
    marker = tmp_path / "MARKER"
    path = write(tmp_path / "robot.urdf.xacro", evil_xacro(marker))
    assert is_xacro(path)
    for disguised in (path, write(tmp_path / "robot.urdf", evil_xacro(marker))):
        with pytest.raises(ValueError, match=r"is a xacro file: expanding it runs the Python .* "
                                             r"pass --trust-xacro \(config field 'trust_xacro'\)"):
            load(disguised, ee_frame=None)
    for command in ("run", "pose", "arms"):
        cli_refuses(command, path, tmp_path, capfd, "is a xacro file: expanding it runs the Python")
    assert not marker.exists()
    _, arm = load(path, ee_frame=None, trust_xacro=True)  # the expanded model: one link, no joints
    assert marker.exists()
    notices = [line for line in capfd.readouterr().err.splitlines() if "expanding xacro" in line]
    assert notices == [f"qfb: expanding xacro file {path}: xacro runs the Python in its ${{...}} "
                       "expressions with your rights; load only files you trust"]
    assert "expanded xacro file robot.urdf.xacro (xacro runs the code in it)" in arm.summary.notes


def test_a_plain_urdf_runs_nothing(tmp_path):
    """The same ``${...}`` in a URDF without the xacro namespace is just text."""
    marker = tmp_path / "MARKER"
    text = evil_xacro(marker).replace(' xmlns:xacro="http://www.ros.org/wiki/xacro"', "")
    text = re.sub(r"<xacro:property[^>]*/>\n", "", text).replace("${run}", "${python.vars(python)}")
    path = write(tmp_path / "robot.urdf", text)
    assert not is_xacro(path)
    plant, _ = load(path, ee_frame=None)
    assert not marker.exists() and plant.HasBodyNamed("base${python.vars(python)}")


def test_the_cli_prints_the_xacro_notice_once_per_file(tmp_path, capfd):
    package_xml(tmp_path, "xacro_pkg")
    path = write(tmp_path / "urdf" / "arm.urdf.xacro", arm_urdf().replace(
        '<robot name="vendor_arm">', '<robot name="vendor_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">'))
    assert main(["arms", "--trust-xacro", str(path)]) == 0
    err = capfd.readouterr().err
    assert err.count(f"expanding xacro file {path}") == 1, err


def test_an_sdf_include_and_an_sdf_texture_outside_the_package_are_refused(tmp_path):
    from test_vendor_models import arm_sdf, stl_meshes

    stl_meshes(tmp_path / "model" / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    target = tmp_path / "secret.png"
    target.write_bytes(b"\x89PNG\r\n\x1a\n")
    text = arm_sdf("meshes")
    textured = text.replace('<visual name="v">', f'<visual name="v"><material><pbr><metal><albedo_map>'
                                                 f'../{target.name}</albedo_map></metal></pbr></material>', 1)
    with pytest.raises(ValueError, match=rf"texture ../secret.png resolves to {re.escape(str(target))}"):
        load(write(tmp_path / "model" / "arm.sdf", textured))
    included = text.replace("</model>", "<include><uri>model://elsewhere</uri></include></model>")
    with pytest.raises(ValueError, match=r"SDF <include> of 'model://elsewhere' is not supported"):
        load(write(tmp_path / "model" / "included.sdf", included))


def test_an_sdf_link_without_inertial_has_sdf_s_default_mass_for_computed_torque(tmp_path):
    """SDF's default <inertial> is mass 1 (URDF's is none): link6 moves mass without one."""
    from test_vendor_models import arm_sdf, stl_meshes

    stl_meshes(tmp_path / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    text = re.sub(r'(<link name="link6">.*?)<inertial>.*?</inertial>', r"\1", arm_sdf("meshes"))
    plant, arm = load(write(tmp_path / "arm.sdf", text), dynamics=True)
    assert arm.joint_names == JOINTS and plant.GetBodyByName("link6").default_mass() == 1.0


def test_without_a_package_xml_an_unknown_package_is_looked_for_only_inside_the_model_folder(tmp_path):
    """With no package.xml, ``package://NAME`` may map to a folder called NAME inside the model's
    folder (or the model's folder itself), never to its parent or a sibling of it: those lie
    outside what the user pointed at, and their meshes would be embedded in the replay. Such
    a visual is not shown, and the note says which package is unknown and which flag maps it."""
    from test_vendor_models import mesh_visual, stl_meshes

    model_dir = tmp_path / "parent" / "model"
    names = ["base_link"] + [f"link{i}" for i in range(1, 7)]
    stl_meshes(tmp_path / "parent" / "secret", names)
    for uri, unknown in (("package://parent/secret", "parent"),   # the model folder's parent, by its name
                         ("package://secret", "secret")):         # a sibling of the model folder
        _, arm = load(write(model_dir / "arm.urdf", arm_urdf(visual=mesh_visual(uri))))
        notes = " ".join(arm.summary.notes)
        assert notes.startswith(f"7 visual mesh(es) not shown: {uri}/base_link.stl (unknown package '{unknown}'")
        assert f"--package {unknown}=PATH" in notes and "mapped to" not in notes
    # inside the model's folder the convenience stays: package://NAME → model/NAME
    stl_meshes(model_dir / "arm_meshes", names)
    _, arm = load(write(model_dir / "arm.urdf", arm_urdf(visual=mesh_visual("package://arm_meshes"))))
    assert any(f"package 'arm_meshes' mapped to {model_dir / 'arm_meshes'}" in n for n in arm.summary.notes)


def test_a_model_file_or_a_mesh_too_large_to_read_is_refused_before_it_is_read(tmp_path, monkeypatch):
    """A 1.5 GB (sparse) URDF reached 3.2 GB of memory and a 1.5 GB STL 4.7 GB before failing (a
    hostile-input audit). Sizes are checked on the file before anything reads it: the model is
    refused; the mesh, a visual, is left out with a note. (The limits are lowered here so that
    the files can stay small.)"""
    from qfb_drake.robot import loading, meshes
    from test_vendor_models import mesh_visual, stl_meshes

    names = ["base_link"] + [f"link{i}" for i in range(1, 7)]
    stl_meshes(tmp_path / "meshes", names)
    path = write(tmp_path / "arm.urdf", arm_urdf(visual=mesh_visual("meshes")))
    size = path.stat().st_size
    monkeypatch.setattr(loading, "MAX_MODEL_BYTES", size - 1)
    with pytest.raises(ValueError, match=rf"file {re.escape(str(path))} is 0 MiB, more than the 0 MiB a model file may be"):
        load(path)
    monkeypatch.setattr(loading, "MAX_MODEL_BYTES", size)
    monkeypatch.setattr(meshes, "MAX_MESH_BYTES", (tmp_path / "meshes" / "link3.stl").stat().st_size - 1)
    _, arm = load(path)
    assert arm.summary.notes[0].startswith("7 visual mesh(es) not shown: meshes/base_link.stl (mesh file "
                                           "base_link.stl is 0 MiB, more than the 0 MiB a visual may be")


def test_a_model_with_thousands_of_links_is_refused_before_its_checks_walk_it(tmp_path):
    """A 10 000-link chain did not load in 110 s (the per-joint walks are quadratic: a
    hostile-input audit): refused at once, naming the counts and the limit."""
    from qfb_drake.robot.structure import MAX_LINKS

    n = MAX_LINKS + 1
    parts = ['<robot name="long">'] + [f'<link name="l{i}"/>' for i in range(n)]
    parts += [f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
              f'<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
              for i in range(1, n)]
    path = write(tmp_path / "long.urdf", "".join(parts + ["</robot>"]))
    with pytest.raises(ValueError, match=rf"{n} links and {n - 1} joints; the limit is {MAX_LINKS}"):
        load(path, ee_frame=None)


def test_a_cached_conversion_anyone_could_have_written_is_not_trusted(tmp_path, monkeypatch):
    """The STL → OBJ cache is keyed by the source's hash; a file of that name that is writable by
    others (or a symlink) may have been planted — say with an ``mtllib`` reaching outside the
    model's folder, which the replay would embed (a hostile-input audit): it is converted again."""
    from qfb_drake.robot import meshes
    from test_vendor_models import stl_meshes

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    stl_meshes(tmp_path / "m", ["part"])
    stl = (tmp_path / "m" / "part.stl").read_bytes()
    good = meshes.convert_to_obj(tmp_path / "m" / "part.stl")
    honest = good.read_text()
    assert "mtllib" not in honest
    good.write_text("mtllib /etc/outside.mtl\n" + honest)
    good.chmod(0o666)  # world-writable: anyone could have put it there
    again = meshes.convert_to_obj(tmp_path / "m" / "part.stl")
    assert again == good and again.read_text() == honest
    good.unlink()
    good.symlink_to(tmp_path / "m" / "part.stl")  # a symlink in its place: not followed
    assert meshes.convert_to_obj(tmp_path / "m" / "part.stl").read_text() == honest
    assert not good.is_symlink() and (tmp_path / "m" / "part.stl").read_bytes() == stl  # the STL intact
    # a shared cache folder someone else may write into is not used at all
    (tmp_path / "cache" / "qfb_drake" / "meshes").chmod(0o777)
    assert meshes.cache_dir() != tmp_path / "cache" / "qfb_drake" / "meshes"


def test_xml_nested_too_deeply_is_refused_naming_the_limit(tmp_path):
    """100 000 nested elements gave "maximum recursion depth exceeded" (a hostile-input audit)."""
    from qfb_drake.robot.description_copy import MAX_XML_DEPTH

    path = write(tmp_path / "deep.urdf", '<robot name="d"><link name="base_link"/>' + "<a>" * 100_000
                 + "</a>" * 100_000 + "</robot>")
    with pytest.raises(ValueError, match=f"elements nested more than {MAX_XML_DEPTH} deep"):
        load(path, ee_frame=None)
    # a real description nests a few levels: every shipped-style test model still loads
    plant, _ = load(write(tmp_path / "arm.urdf", arm_urdf()))
    assert plant.HasFrameNamed("tool0")
