"""Configuration through Drake's YAML machinery, the ``qfb`` subcommands, meshcat only when needed,
and the regression tests of issue 8 (run.yaml round trip, the free hand from the CLI, V_eq37
with k0 ≠ 1, the closed-form overlay under ``continuous``, a run that stops at t = 0)."""

import copy
import dataclasses
import importlib.metadata
import pickle
import threading
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load
from pydrake.systems.analysis import SimulatorConfig

from qfb_drake import SimulationConfig, simulate
from qfb_drake.robot.arms import ARMS
from qfb_drake.apps.cli import build_parser, config_from_args, experiments, main
from qfb_drake.core.closed_form import dq_norm as closed_form_dq_norm
from qfb_drake.core.choices import FeedbackForm, Law, SignPolicy
from qfb_drake.run.config import explicit, from_dict, load_yaml, to_dict, to_yaml, validate
from qfb_drake.core.gains import gain_matrix
from qfb_drake.run.reference import fixed_axis_closed_form
from qfb_drake.output.run_folder import run_to_folder

REPO = Path(__file__).resolve().parents[1]


def _args(argv):
    return build_parser().parse_args(["run", *argv])


# ----------------------------------------------------------------------------- configuration


def test_friendly_forms_load_to_the_same_numbers_as_the_python_api(tmp_path):
    """Every documented gain form, read from YAML by Drake's loader, is the gain the Python API
    builds from the same numbers (gain_matrix of the literal); q0 as a list or by joint name."""
    forms = {"2.5": 2.5, "[1, 2, 3]": [1, 2, 3], "[2, 0, 0, 0, 3, 0, 0, 0, 4]": [2, 0, 0, 0, 3, 0, 0, 0, 4],
             "[[2, 1, 0], [1, 2, 0], [0, 0, 1]]": [[2, 1, 0], [1, 2, 0], [0, 0, 1]]}
    for text, literal in forms.items():
        path = tmp_path / "c.yaml"
        path.write_text(f"Kp: {text}\nK0: {text}\nq0: {{joint1: 0.25}}\nlaw: rate\n")
        loaded = load_yaml(path)
        for name in ("Kp", "K0"):
            np.testing.assert_array_equal(gain_matrix(getattr(loaded, name), name),
                                          gain_matrix(np.array(literal, float), name))
        assert loaded == SimulationConfig(Kp=literal, K0=literal, q0={"joint1": 0.25})
        assert load_yaml_text(tmp_path, to_yaml(loaded)) == loaded
    listed = from_dict({"q0": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]})
    assert listed.q0 == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    assert load_yaml_text(tmp_path, to_yaml(listed)) == listed


def load_yaml_text(tmp_path, text):
    path = tmp_path / "text.yaml"
    path.write_text(text)
    return load_yaml(path)


def test_a_config_made_in_python_holds_its_schema_types_and_validate_only_reads():
    """Choices are their value strings (equal to the StrEnum members), gains float arrays in
    the shape given (the typed step of the constructor); validate checks without changing."""
    config = SimulationConfig(law="acceleration", feedback=FeedbackForm.EULER_ROTATION, K0=3.0,
                              Kp=[1, 2, 3])
    assert config.law == Law.ACCELERATION and type(config.law) is str
    assert config.feedback == "euler" and config.sign_policy == SignPolicy.SHORTEST
    assert config.K0.shape == () and config.Kp.dtype == float and config.Kp.shape == (3,)
    before = to_yaml(config)
    validate(config)
    assert to_yaml(config) == before
    config.sign_policy = "sometimes"  # a plain dataclass: checked by validate (and build_diagram)
    with pytest.raises(ValueError, match="'sign_policy' must be one of shortest, continuous, hybrid"):
        validate(config)
    config.sign_policy, config.K0 = "continuous", np.array([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="acceleration law takes a scalar k0"):
        validate(config)
    with pytest.raises(ValueError, match="'duration' must be a finite number > 0"):
        validate(SimulationConfig(duration=-1.0))
    with pytest.raises(ValueError, match="gain 'Kp' must be a scalar"):
        SimulationConfig(Kp="stiff")


def test_pickle_and_copy_keep_the_config():
    config = SimulationConfig(law="acceleration", Kp=[1, 2, 3], q0={"joint2": 0.1},
                              simulator=SimulatorConfig(accuracy=1e-9))
    assert pickle.loads(pickle.dumps(config)) == config
    other = copy.deepcopy(config)  # (dataclasses.replace is shallow, as for any dataclass)
    other.simulator.accuracy = 1e-6  # the nested SimulatorConfig is not shared
    other.circle.radius = 0.5
    assert config.simulator.accuracy == 1e-9 and config.circle.radius == 0.2
    assert other == from_dict(to_dict(other)) and other != config


def test_simulator_config_defaults_are_drakes_with_the_old_accuracy():
    """The defaults keep the integration of before: Drake's Simulator default (RK3, error
    control, max step 0.1 s, real time off) with accuracy 1e-8."""
    drake, ours = SimulatorConfig(), SimulationConfig().simulator
    for f in SimulatorConfig.__fields__:
        expected = 1e-8 if f.name == "accuracy" else getattr(drake, f.name)
        assert getattr(ours, f.name) == expected, f.name


def test_default_simulator_config_integrates_exactly_as_the_simulator_defaults():
    """ApplySimulatorConfig replaces the integrator; with the default SimulatorConfig the run is
    bit-for-bit the one of a plain Simulator with set_target_accuracy(1e-8) (the setup before).
    Continuous control under computed torque, where the step sequence shows (without keeping
    the first step target, the logs differ by ~1e-9)."""
    from pydrake.systems.analysis import Simulator

    from qfb_drake.run.diagram import build_diagram
    from qfb_drake.run.simulate import initialize

    config = SimulationConfig(joint_level="computed_torque", control_period=0.0, duration=1.0)
    built = build_diagram(config)
    simulator = Simulator(built.diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    context = simulator.get_mutable_context()
    initialize(built, context)
    simulator.Initialize()
    simulator.AdvanceTo(config.duration)
    log = built.logger.FindLog(context)
    result = simulate(config)
    np.testing.assert_array_equal(result.t, log.sample_times())
    for name, row in zip(built.columns, log.data()):
        np.testing.assert_array_equal(result[name], row, err_msg=name)


def test_bad_simulator_fields_are_named():
    with pytest.raises(ValueError, match="'simulator.integration_scheme' must be one of"):
        from_dict({"simulator": {"integration_scheme": "leapfrog"}})
    with pytest.raises(ValueError, match="'simulator.accuracy'"):
        from_dict({"simulator": {"accuracy": -1.0}})
    with pytest.raises(ValueError, match="unknown config field.*simulator.accuracyy"):
        from_dict({"simulator": {"accuracyy": 1.0}})


# ----------------------------------------------------------------------------- issue 8 fixes


def test_run_yaml_loads_back_and_reruns_the_same_numbers(tmp_path, capsys):
    """(a) qfb --config run.yaml: before, `unknown config field(s) config, run` (exit 2)."""
    first, second = tmp_path / "first", tmp_path / "second"
    q0 = [f"joint{i + 1}={q + 0.01}" for i, q in enumerate(ARMS["t3_776"].q0)]
    assert main(["--out", str(first), "--duration", "1", "--law", "acceleration", "--Kw", "3",
                 "--q0", *q0, "--set", "circle.radius=0.25", "--no-replay", "--quiet"]) == 0
    assert main(["--config", str(first / "run.yaml"), "--out", str(second), "--no-replay", "--quiet"]) == 0
    a, b = np.load(first / "run.npz"), np.load(second / "run.npz")
    numeric = [k for k in a.files if a[k].dtype.kind == "f"]
    assert len(numeric) > 50 and len(a["t"]) == 101
    for k in numeric:
        np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-12, err_msg=k)
    record = yaml_load(filename=str(first / "run.yaml"))
    assert load_yaml(first / "run.yaml") == load_yaml(second / "run.yaml")
    assert record["run"]["completed"] is True and record["run"]["message"] == "completed"
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert record["versions"]["qfb_drake"] == pyproject
    assert record["versions"]["drake"] == importlib.metadata.version("drake")
    assert record["config"]["circle"]["radius"] == 0.25 and record["config"]["Kw"] == 3.0


def test_free_hand_from_the_cli_runs_without_meshcat(tmp_path, capsys):
    """(b) before: `the free hand has no geometry to show in meshcat` (exit 2)."""
    out = tmp_path / "free"
    assert main(["--arm", "free_hand", "--duration", "0.5", "--out", str(out), "--quiet"]) == 0
    assert (out / "run.csv").is_file() and not (out / "run_replay.html").exists()
    assert main(["--arm", "free_hand", "--duration", "0.2", "--out", str(out), "--quiet", "--meshcat"]) == 0
    assert "no geometry" in capsys.readouterr().err


@pytest.mark.parametrize("feedback", ["quaternion", "euler"])
def test_V_eq37_with_k0_not_one_never_rises(feedback):
    """(c) Eq. 37, V = k0 V25 + ½‖Δω‖²: d/dt = −Δωᵀ Kω Δω ≤ 0 when K0 e0 = k0 δq, i.e. eq. 40
    (δq) and eq. 44 (2δη δq, here |δη| ≥ 0.5 > δη_min throughout). The free hand (J = I),
    continuous control: the sampled V may rise only by the integration error, ≲ 10× the
    accuracy (1e-8) on O(1) states. The k0 = 1 weighting leaves (1 − k0) Δωᵀ δq, which is
    positive at the start here (Δω(0) = 0, Δω̇ = −k0 δq), so the old column rose."""
    k0 = 3.0
    result = simulate(SimulationConfig(
        arm="free_hand", law="acceleration", feedback=feedback, K0=k0, Kw=2.0, control_period=0.0,
        duration=4.0, offset_angle_deg=120.0, log_period=0.01))
    assert result.completed and np.min(result["deta"]) >= 0.5 - 1e-12
    dw = result.vectors("w_WE_W") - result.vectors("w_WD_W")
    expected = k0 * 2.0 * (1.0 - result["deta"]) + 0.5 * np.sum(dw**2, axis=1)  # eqs. 25, 37
    np.testing.assert_allclose(result["V_eq37"], expected, rtol=0, atol=1e-12)
    assert np.max(np.diff(result["V_eq37"])) <= 1e-7
    unweighted = result["V"] + 0.5 * np.sum(dw**2, axis=1)
    assert np.max(np.diff(unweighted)) > 1e-4  # what the old formula logged: it rises


@pytest.mark.parametrize("feedback", ["quaternion", "euler"])
def test_closed_form_overlay_under_continuous_with_flipped_desired(feedback):
    """(d) Flipping q_WD negates the error pair: δη(0) = −cos(φ0/2). Under `continuous` the δq
    law keeps it, i.e. the error (φ0' = 2π − φ0 about −r), and φ̇ = −k sin(φ/2) takes φ0' down
    through π to 0, the long way: ‖δq‖ = sin(φ/2) first rises to 1. The Euler form
    2δη δq is the same for both signs of the pair: the short-way closed form from φ0.
    Free hand, continuous control: eq. 22 holds exactly, the simulated ‖δq‖ agrees to the
    integration accuracy (1e-6 allowed)."""
    config = SimulationConfig(arm="free_hand", feedback=feedback, sign_policy="continuous",
                              flip_desired_quaternion=True, K0=1.0, control_period=0.0,
                              duration=6.0, offset_angle_deg=90.0, log_period=0.01)
    result = simulate(config)
    assert result.completed
    t, overlay = fixed_axis_closed_form(config, result.t)
    phi0 = 1.5 * np.pi if feedback == "quaternion" else 0.5 * np.pi
    np.testing.assert_allclose(overlay, closed_form_dq_norm(t, phi0, 1.0, feedback), atol=1e-15)
    np.testing.assert_allclose(result["dq_norm"], overlay, rtol=0, atol=1e-6)
    short = closed_form_dq_norm(t, 0.5 * np.pi, 1.0, feedback)  # what the overlay drew before
    gap = np.max(np.abs(result["dq_norm"] - short))
    assert (gap > 0.2) if feedback == "quaternion" else (gap < 1e-6)


def test_a_run_that_stops_at_t0_saves_what_it_has(tmp_path, capsys):
    """(e) A singular start (all joints 0 on the T3-776: wrist axes aligned): before, a KeyError
    'dq_norm' traceback from output.py."""
    out = tmp_path / "singular"
    assert main(["--q0", "0", "0", "0", "0", "0", "0", "--out", str(out), "--no-replay", "--quiet"]) == 1
    captured = capsys.readouterr()
    assert "stopped at t = 0 s" in captured.out and "singular" in captured.out
    assert "Traceback" not in captured.err + captured.out
    record = yaml_load(filename=str(out / "run.yaml"))
    assert record["run"]["completed"] is False and "stopped at t = 0" in record["run"]["message"]
    assert (out / "run.csv").read_text().startswith("t,")  # the header, no rows
    assert load_yaml(out / "run.yaml").q0 == [0.0] * 6


# ----------------------------------------------------------------------------- meshcat


def test_replay_only_runs_in_parallel_use_their_own_loopback_servers(tmp_path):
    """Two replay-only runs at once: each records in its own Meshcat on 127.0.0.1 at an
    ephemeral port (not 7000, where a live view goes) and writes its own replay; later runs in
    one thread reuse its idle recorder instead of starting more servers."""
    results = {}
    barrier = threading.Barrier(2)

    def one(name, offset_angle):
        config = SimulationConfig(duration=0.3, log_period=0.05, offset_angle_deg=offset_angle)
        barrier.wait()
        results[name] = run_to_folder(config, tmp_path / name, "run", name, progress=False)

    threads = [threading.Thread(target=one, args=a) for a in (("a", 30.0), ("b", 60.0))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    urls = {n: r.extras["replay_meshcat_url"] for n, r in results.items()}
    assert all(r.completed for r in results.values())
    assert urls["a"] != urls["b"] and all(u.startswith("http://127.0.0.1:") for u in urls.values())
    assert not any(u.endswith(":7000") for u in urls.values())
    pages = {n: (tmp_path / n / "run_replay.html").read_text() for n in results}
    for html in pages.values():
        assert "<html" in html[:2000].lower() and len(html) > 100_000
    assert pages["a"] != pages["b"]  # each page holds its own run's animation
    later = [run_to_folder(SimulationConfig(duration=0.1, log_period=0.05), tmp_path / f"c{i}", "run",
                           "c", progress=False).extras["replay_meshcat_url"] for i in range(2)]
    assert later[0] == later[1]


def test_a_live_run_without_replay_and_a_free_hand_start_no_meshcat(tmp_path, monkeypatch):
    import qfb_drake.output.replay as visualization

    started = []
    monkeypatch.setattr(visualization, "_new_recorder", lambda: started.append(1) or 1 / 0)
    run_to_folder(SimulationConfig(duration=0.1), tmp_path / "n", "run", "n", replay=False, progress=False)
    run_to_folder(SimulationConfig(arm="free_hand", duration=0.1), tmp_path / "f", "run", "f",
                  progress=False)
    assert started == []


# ----------------------------------------------------------------------------- the CLI


def test_every_field_is_reachable_and_print_config_round_trips(tmp_path, capsys):
    """One flag per top-level field (generated), dotted --set for the nested ones."""
    help_text = build_parser()._subparsers._group_actions[0].choices["run"].format_help()
    for f in dataclasses.fields(SimulationConfig):
        if f.name in ("circle", "simulator", "health", "visual", "limits"):
            continue
        flag = "--package" if f.name == "packages" else (
            f"--{f.name}" if f.name[0] == "K" and f.name != "Kv_joint" else "--" + f.name.replace("_", "-"))
        assert flag in help_text, f.name
    args = _args(["--q0", "joint1=0.3", "joint2=-0.1", "--package", "tools=/opt/tools", "--K0", "1", "2", "3",
                  "--set", "circle.centre=[1.5, 0.3, 0.4]", "--set", "simulator.accuracy=1e-10",
                  "--set", "health.max_position_error=0.02", "--set", "visual.show_trail=false",
                  "--no-start-at-rest", "--offset-angle", "45", "--locked-joints", "joint6"])
    config = config_from_args(args)
    assert config.q0 == {"joint1": 0.3, "joint2": -0.1} and config.packages == {"tools": "/opt/tools"}
    assert config.K0.tolist() == [1.0, 2.0, 3.0] and config.circle.centre == [1.5, 0.3, 0.4]
    assert config.simulator.accuracy == 1e-10 and config.health.max_position_error == 0.02
    assert config.visual.show_trail is False and config.offset_angle_deg == 45.0
    assert config.locked_joints == ["joint6"] and config.circle.radius == 0.2  # merged, not replaced
    assert main(["--q0", "joint1=0.3", "joint2=-0.1", "--set", "circle.centre=[1.5, 0.3, 0.4]",
                 "--print-config"]) == 0
    printed = capsys.readouterr().out  # what a run.yaml holds: K0 written out (rate law: 0.2)
    assert "\nK0: 0.2\n" in printed and load_yaml_text(tmp_path, printed) == explicit(config_from_args(
        _args(["--q0", "joint1=0.3", "joint2=-0.1", "--set", "circle.centre=[1.5, 0.3, 0.4]"])))


@pytest.mark.parametrize("argv,message", [
    (["--set", "circle.colour=red"], "unknown config field(s) circle.colour"),
    (["--set", "radius"], "expected name=value"),
    (["--q0", "0.1", "joint2=0.2"], "all angles in plant order or all as name=value"),
    (["--q0", "a", "b"], "angles must be numbers"),
    (["--config", "/nonexistent/x.yaml"], "does not exist"),
    (["experiment", "no_such_experiment"], "no experiment named 'no_such_experiment'"),
])
def test_cli_errors_are_one_line(tmp_path, capsys, argv, message):
    assert main(argv + (["--out", str(tmp_path / "x")] if argv[0] != "experiment" else [])) == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("qfb: invalid configuration:") and "Traceback" not in err


def test_version_arms_and_experiments(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"] in capsys.readouterr().out
    assert main(["arms", "t3_776"]) == 0
    listing = capsys.readouterr().out
    # the limits printed are the URDF's own, read here with an XML parser
    for joint in ET.parse(REPO / "models" / "t3_776.urdf").getroot().iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") == "revolute" and limit is not None and limit.get("lower"):
            line = next(x for x in listing.splitlines() if x.strip().startswith(joint.get("name") + " "))
            assert f"{np.degrees(float(limit.get('lower'))):8.1f}" in line
            assert f"{np.degrees(float(limit.get('upper'))):8.1f}" in line
    assert "hand frame: hand" in listing
    assert main(["experiment", "--list"]) == 0
    listed = {line.split()[0] for line in capsys.readouterr().out.splitlines()}
    on_disk = {p.stem for p in (REPO / "experiments").glob("*.py") if not p.stem.startswith("_")}
    assert listed == on_disk == set(experiments())


def test_plugin_subcommands_get_the_config_flags(tmp_path, monkeypatch, capsys):
    """A subcommand module (configure_parser, run) is found, imported only when asked for, and
    reads the same configuration flags; a missing module is no subcommand at all."""
    from qfb_drake.apps import cli

    (tmp_path / "qfb_demo_plugin.py").write_text(
        "from qfb_drake.apps.cli import add_config_arguments, config_from_args\n"
        "def configure_parser(parser):\n"
        "    add_config_arguments(parser)\n"
        "def run(args):\n"
        "    print('demo', config_from_args(args).circle.radius)\n"
        "    return 0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.PLUGIN_COMMANDS, "demo", ("qfb_demo_plugin", "a demo"))
    monkeypatch.setitem(cli.PLUGIN_COMMANDS, "ghost", ("qfb_drake.no_such_module", "absent"))
    assert main(["demo", "--set", "circle.radius=0.3"]) == 0
    assert capsys.readouterr().out.strip() == "demo 0.3"
    assert "ghost" not in cli._plugins()
    with pytest.raises(SystemExit):
        main(["--help"])
    listing = capsys.readouterr().out
    assert "demo" in listing and "ghost" not in listing
