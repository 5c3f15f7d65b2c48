"""The configuration schema (issue 14 point 3): every field round-trips through Drake's YAML,
run.yaml writes K0, the flags' help comes from field metadata, a configuration is validated
once however many layers it is read from, q0 by name fills from the registered start."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load
from pydrake.systems.analysis import SimulatorConfig

import qfb_drake.run.config as config_module
from qfb_drake import SimulationConfig
from qfb_drake.apps.cli import build_parser, config_from_args
from qfb_drake.robot.arms import ARMS
from qfb_drake.run.config import (
    RunStatus, explicit, from_dict, load_yaml, save_run_yaml, to_dict, to_yaml,
)
from qfb_drake.run.diagram import build_diagram

REPO = Path(__file__).resolve().parents[1]
#: A value different from the default for every field (nested ones dotted).
EVERY_FIELD = {
    "arm": "srs7", "ee_frame": "tcp", "ee_parent": "link7", "ee_offset": [0.0, 0.0, 0.05],
    "ee_rpy_deg": [0.0, 0.0, 30.0], "packages": {"tools": "/opt/tools"}, "base_frame": "base",
    "base_position": [0.1, 0.2, 0.3], "base_rpy_deg": [0.0, 0.0, 45.0], "locked_joints": ["joint7"],
    "q0": {"joint1": 0.3, "joint4": 1.2}, "law": "acceleration", "feedback": "euler",
    "sign_policy": "hybrid", "hysteresis": 0.3, "flip_desired_quaternion": True,
    "orientation_noise_deg": 0.5, "noise_seed": 7, "joint_level": "computed_torque",
    "kinematics": "zero_reference", "implementation": "modular", "Kp": [1.0, 2.0, 3.0], "K0": 0.7,
    "Kv": [[2.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]], "Kw": [2, 0, 0, 0, 3, 0, 0, 0, 4],
    "allow_unstable_gains": True, "Kv_joint": 50.0, "deta_min": 0.01, "control_period": 0.002, "offset_axis": [1.0, 1.0, 0.0],
    "offset_angle_deg": 170.0, "position_offset": [0.01, 0.0, -0.02],
    "desired_angular_velocity": [0.0, 0.1, 0.0], "circle.radius": 0.25, "circle.speed": 0.05,
    "circle.normal": [0.0, 0.0, 1.0], "circle.first_direction": [0.0, 1.0, 0.0],
    "circle.start_phase_deg": 30.0, "circle.centre": [1.5, 0.3, 0.4], "start_at_rest": True, "trust_xacro": True,
    "duration": 12.5, "log_period": 0.02, "simulator.integration_scheme": "runge_kutta2",
    "simulator.max_step_size": 0.05, "simulator.accuracy": 1e-9, "simulator.use_error_control": False,
    "simulator.target_realtime_rate": 0.5, "simulator.publish_every_time_step": True,
    "singular_tolerance": 1e-4, "inverse": "damped", "damping_threshold": 0.1, "damping_max": 0.2,
    "nullspace_gain": 0.5, "nullspace_damping": 1.5, "task_frame": "hand",
    "computed_torque_hold": "acceleration", "health.max_position_error": 0.02,
    "health.max_orientation_gap": 0.03, "health.final_angle_tolerance_deg": 2.0,
    "health.velocity_limit_fraction": 0.8, "health.min_sigma_ratio": 1e-2,
    "health.joint_limit_margin": 0.01, "visual.show_path": False, "visual.show_frames": False,
    "visual.show_error_axis": False, "visual.show_trail": False,
    "limits.enabled": True, "limits.velocity": [1.0], "limits.acceleration": [5.0, 6.0],
    "limits.position_margin": 0.05, "limits.torque": [100.0], "limits.steering_distance": 0.3,
    "limits.steering_gain": 2.0,
}
NOT_SET = {"simulator.start_time"}  # must stay 0 (runs start at t = 0)


def _nested(flat: dict) -> dict:
    data: dict = {}
    for name, value in flat.items():
        *parents, leaf = name.split(".")
        node = data
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return data


def _values(obj, prefix="") -> dict:
    """Every field's value by dotted name, read with getattr (not through YAML): gains as
    float arrays, Drake's SimulatorConfig by its ``__fields__``."""
    names = ([f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj)
             else [f.name for f in type(obj).__fields__])
    out = {}
    for name in names:
        value = getattr(obj, name)
        if dataclasses.is_dataclass(value) or isinstance(value, SimulatorConfig):
            out.update(_values(value, f"{prefix}{name}."))
        else:
            out[prefix + name] = np.asarray(value, float).tolist() if name[0] == "K" and name != "Kv_joint" else value
    return out


def test_every_field_round_trips_through_yaml_and_plain_data(tmp_path):
    """Each field set away from its default survives to_yaml → load_yaml and to_dict →
    from_dict, compared field by field with getattr (the YAML-based == would be circular)."""
    config = from_dict(_nested(EVERY_FIELD))
    values, defaults = _values(config), _values(SimulationConfig())
    assert set(values) == set(EVERY_FIELD) | NOT_SET  # the table covers every field
    for name, value in EVERY_FIELD.items():
        expected = np.asarray(value, float).tolist() if name[0] == "K" and name != "Kv_joint" else value
        assert values[name] == expected and values[name] != defaults[name], name
    path = tmp_path / "every.yaml"
    path.write_text(to_yaml(config))
    assert _values(load_yaml(path)) == values
    assert _values(from_dict(to_dict(config))) == values


def test_run_yaml_writes_every_field_K0_included_and_loads_back(tmp_path):
    """K0 None is the law's default (0.2 rate, section V; 1 for eqs. 40/44): the run.yaml
    writes the value used, and reads back to a configuration whose K0 is that value."""
    for law, k0 in (("rate", 0.2), ("acceleration", 1.0)):
        config = SimulationConfig(law=law)
        assert config.K0 is None
        path = save_run_yaml(tmp_path / f"{law}.yaml", config, RunStatus(True, "completed"))
        record = yaml_load(filename=str(path))
        assert record["config"]["K0"] == k0 and set(record) == {"config", "run", "versions"}
        written = {f.name for f in dataclasses.fields(SimulationConfig)}
        assert written - set(record["config"]) == {"ee_frame", "ee_parent", "base_frame"}  # None
        loaded = load_yaml(path)
        assert float(loaded.K0) == k0 and loaded == explicit(config)
        assert np.array_equal(loaded.resolved_K0(), config.resolved_K0())


def _squeezed(text: str) -> str:
    return "".join(text.split())  # argparse wraps lines at spaces and hyphens


def test_every_flag_shows_its_fields_metadata_help():
    help_text = _squeezed(build_parser()._subparsers._group_actions[0].choices["run"].format_help())
    for f in dataclasses.fields(SimulationConfig):
        if f.name in ("circle", "simulator", "health", "visual", "limits"):
            continue
        assert f.metadata["help"] and _squeezed(f.metadata["help"]) in help_text, f.name
    assert _squeezed("δ of the hybrid sign policy; a number > 0 and < 1 (default: 0.2)") in help_text


def test_a_configuration_read_from_file_flags_and_set_is_validated_once(tmp_path, monkeypatch):
    calls = []
    original = config_module.validate
    monkeypatch.setattr(config_module, "validate", lambda c: calls.append(1) or original(c))
    path = tmp_path / "c.yaml"
    path.write_text("law: acceleration\ncircle: {radius: 0.3}\nq0: {joint1: 0.2}\n")
    args = build_parser().parse_args(["run", "--config", str(path), "--Kw", "3", "--q0", "joint2=0.1",
                                      "--set", "circle.speed=0.05", "--realtime-rate", "2"])
    config = config_from_args(args)
    assert calls == [1]
    assert config.law == "acceleration" and config.Kw.tolist() == 3.0 and config.q0 == {"joint1": 0.2, "joint2": 0.1}
    assert (config.circle.radius, config.circle.speed, config.simulator.target_realtime_rate) == (0.3, 0.05, 2.0)


@pytest.mark.parametrize("text", ["q0: {joint1: 0.2, joint2: 0.5}\n", "q0: !dict {joint1: 0.2, joint2: 0.5}\n"])
def test_a_partial_q0_by_name_starts_the_other_joints_at_the_registered_pose(tmp_path, text):
    """Before, the joints not named started at 0: on the T3-776 the wrist axes align there
    (singular at t = 0)."""
    path = tmp_path / "partial.yaml"
    path.write_text(text)
    built = build_diagram(load_yaml(path))
    expected = np.array(ARMS["t3_776"].q0)
    expected[:2] = [0.2, 0.5]
    np.testing.assert_array_equal(built.q0, expected)


def test_a_partial_q0_is_refused_for_a_model_without_a_registered_start():
    model = str(REPO / "models" / "t3_776.urdf")  # the registered model, by path: no start pose
    with pytest.raises(ValueError, match=r"'q0' does not name joint3, joint4, joint5, joint6, and the arm .* "
                                         r"has no registered start pose"):
        build_diagram(from_dict({"arm": model, "ee_frame": "hand", "q0": {"joint1": 0.2, "joint2": 0.5}}))
    q0 = dict(zip([f"joint{i + 1}" for i in range(6)], ARMS["t3_776"].q0, strict=True))
    np.testing.assert_array_equal(build_diagram(from_dict({"arm": model, "ee_frame": "hand", "q0": q0})).q0,
                                  ARMS["t3_776"].q0)


def test_choices_hold_their_strings_and_gains_keep_their_shape():
    config = from_dict({"law": "acceleration", "K0": 2, "Kp": 2.5, "Kv": [1, 2, 3]})
    assert type(config.law) is str and config.K0.shape == () and float(config.K0) == 2.0
    assert config.Kp.shape == () and float(config.Kp) == 2.5 and config.Kv.shape == (3,)
    assert "law: acceleration\n" in to_yaml(config) and "\nK0: 2.0\n" in to_yaml(config)
