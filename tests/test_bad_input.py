"""Bad input is rejected before any simulation step, with a message naming the problem; a run
that goes wrong stops with a message and keeps what was logged."""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake import SimulationConfig, simulate
from qfb_drake.run.config import from_dict, load_yaml
from qfb_drake.run.diagram import build_diagram
from qfb_drake.output.files import load_csv
from qfb_drake.task.paths import Circle


@pytest.mark.parametrize(
    "fields,message",
    [
        ({"Kp": -1.0}, "'Kp' must be positive definite"),
        ({"K0": [[1, 0, 0], [0, 1, 0]]}, "gain 'K0' must be a scalar, 3 diagonal entries or a 3x3"),
        ({"Kv": [[1, 2, 0], [0, 1, 0], [0, 0, 1]], "law": "acceleration"}, "'Kv' must be symmetric"),
        ({"Kw": [1.0, float("nan"), 1.0]}, "'Kw' has a non-finite entry"),
        ({"K0": [0.2, 0.2, 0.2], "law": "acceleration"}, "acceleration law takes a scalar k0"),
        ({"arm": "no_such_arm"}, "config field 'arm'"),
        ({"law": "torque"}, "config field 'law' must be one of rate, acceleration"),
        ({"feedback": "euler_angles"}, "config field 'feedback'"),
        ({"joint_level": "magic"}, "config field 'joint_level'"),
        ({"offset_axis": [0, 0, 0]}, "'offset_axis' must not be the zero vector"),
        ({"offset_axis": [1, 0]}, "'offset_axis' must have 3 entries"),
        ({"offset_angle_deg": float("nan")}, "'offset_angle_deg' must be finite"),
        ({"duration": -1.0}, "'duration' must be a finite number > 0"),
        ({"control_period": -1e-3}, "'control_period' must be a finite number >= 0"),
        ({"q0": [0.1, float("nan"), 0, 0, 0, 0]}, "'q0' must hold finite numbers"),
        ({"circle": {"radius": 0.0}}, "'circle.radius'"),
        ({"circle": {"centre": [1.0, "a", 0.0]}}, "circle.centre"),
        ({"Kp_typo": 1.0}, "unknown config field(s) Kp_typo"),
        ({"circle": {"radius": 0.2, "colour": "red"}}, "unknown config field(s) circle.colour"),
        ({"start_at_rest": "yes"}, "config field 'start_at_rest': Expected a <class 'bool'>"),
        # sizes that would overflow or run for days, refused up front (a hostile-input audit)
        ({"duration": 1.0, "log_period": 1e-320}, "s over a duration of 1 s is inf log samples, inf PB per logged column"),
        ({"duration": 0.05, "simulator": {"target_realtime_rate": 1e-9}},
         "'simulator.target_realtime_rate': 1e-09 paces a 0.05 s run to 5e+07 s of wall time; the limit is 86400 s"),
        ({"simulator": {"accuracy": 1e-300}}, "'simulator.accuracy' (1e-300) is below 1e-12"),
        ({"health": {"max_position_error": -1.0}}, "'health.max_position_error' must be"),
        ({"noise_seed": -1}, "config field 'noise_seed' must be a finite number >= 0; got -1"),
        ({"circle": {"speed": 1e300}}, "config field 'circle.speed': 1e+300 m/s on a 0.2 m circle turns 5e+297 rad"),
        ({"health": {"velocity_limit_fraction": 0.0}}, "'health.velocity_limit_fraction' must be"),
    ],
)
def test_bad_configuration_is_rejected_naming_the_field(fields, message):
    with pytest.raises(ValueError) as info:
        from_dict(fields)
    assert message in str(info.value)


@pytest.mark.parametrize(
    "fields,message",
    [
        ({"ee_frame": "gripper"}, "config field 'ee_frame': no frame named 'gripper'"),
        ({"q0": {"joint9": 0.1}}, "config field 'q0': no joint named 'joint9'"),
        ({"q0": [0.1, 0.2]}, "config field 'q0' has 2 entries but the arm"),
    ],
)
def test_model_dependent_fields_are_rejected_at_build_time(fields, message):
    with pytest.raises(ValueError) as info:
        build_diagram(from_dict(fields))
    assert message in str(info.value)


def test_q0_by_joint_name_sets_only_those_joints():
    from qfb_drake.robot.arms import resolve_arm

    q0 = list(resolve_arm("t3_776").q0)
    built = build_diagram(from_dict({"q0": {f"joint{i + 1}": v for i, v in enumerate(q0)}}))
    np.testing.assert_array_equal(built.q0, q0)


def test_a_model_that_does_not_parse_is_rejected(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='broken'><link name='base'></robot>")
    with pytest.raises(ValueError) as info:
        build_diagram(from_dict({"arm": str(bad), "q0": [0.0] * 6}))
    assert "broken.urdf" in str(info.value)


def test_yaml_file_errors(tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(ValueError, match="does not exist"):
        load_yaml(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("law: [rate\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_yaml(broken)
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="must be a mapping"):
        load_yaml(listing)
    good = tmp_path / "good.yaml"
    good.write_text("law: acceleration\nKp: [1, 2, 3]\nK0: 1.0\ncircle: {radius: 0.1}\n")
    config = load_yaml(good)
    assert config.law == "acceleration" and config.Kp.tolist() == [1, 2, 3] and config.circle.radius == 0.1


def test_log_file_with_nan_is_rejected(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,dq_norm\n0,0.7\n0.01,nan\n")
    with pytest.raises(ValueError, match="non-finite value in column 'dq_norm' at data row 2"):
        load_csv(path)


def test_singular_jacobian_stops_the_run_and_keeps_the_log():
    """A desired point 2 m beyond the hand's start is out of reach: the arm stretches until the
    elbow is singular; the run stops with a message and the samples before it are kept. At the
    1 ms hold the elbow steps through straight between two ticks (σ_min/σ_max ≈ 2.5e-3 at both,
    above the tolerance): det J changes sign and that stops the run too."""
    config = SimulationConfig(position_offset=[-2.0, 0.0, 0.0], duration=20.0, Kp=1.0,
                              singular_tolerance=1e-3, log_period=0.01)
    result = simulate(config)
    assert not result.completed
    assert ("hand Jacobian is singular" in result.message
            or "det J changed sign between the last control update" in result.message)
    assert 0.1 < result.t[-1] < 20.0 and len(result.t) > 10
    assert np.all(np.isfinite(result["dq_norm"]))


def test_nan_in_the_trajectory_stops_the_run_and_keeps_the_log():
    circle = Circle(np.array([1.4, 0.3, 0.4]), 0.2, np.array([0.0, 1.0, 0.0]), 0.1)

    def path(t):
        p, v, a = circle(t)
        return (p, v * np.nan, a) if t > 0.5 else (p, v, a)

    result = simulate(SimulationConfig(duration=2.0, log_period=0.01), path=path)
    assert not result.completed
    assert "non-finite value" in result.message
    assert 0.4 < result.t[-1] <= 0.51


def test_non_unit_quaternion_is_rejected():
    from qfb_drake.systems import DesiredTrajectory

    with pytest.raises(ValueError, match="unit quaternion"):
        DesiredTrajectory(lambda t: (np.zeros(3),) * 3, [1.0, 0.1, 0.0, 0.0])


def test_a_max_step_size_below_the_first_step_runs():
    """simulator.max_step_size under the 1e-4 s first step the run requests used to stop the run
    at t = 0 ("initial step size is larger than the maximum step size"): the first step is capped."""
    from pydrake.systems.analysis import SimulatorConfig

    config = SimulationConfig(control_period=0.0, duration=0.002, log_period=0.001,
                              simulator=SimulatorConfig(max_step_size=1e-5))
    result = simulate(config)
    assert result.completed, result.message
    assert result.t[-1] == pytest.approx(0.002)


def test_a_number_python_will_not_read_names_where_it_came_from():
    """A 5000-digit integer in YAML: Python's int conversion refuses it; the error names the source."""
    from qfb_drake.run.yaml_input import read_yaml_text

    with pytest.raises(ValueError, match=r"^flag --set noise_seed: Exceeds the limit \(4300 digits\)"):
        read_yaml_text("1" + "0" * 5000, "flag --set noise_seed")
