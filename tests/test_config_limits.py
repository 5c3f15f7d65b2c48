"""Input that would not fit is refused before anything is built (issues 14, 15 and 19): a run
whose ticks or log samples exceed the documented limits, periods longer than the run, and YAML
(run configurations and sweep specs alike) with alias bombs, self-referencing aliases,
duplicate keys, deep nesting or too many bytes."""

import pytest

from qfb_drake.apps.cli import build_parser, config_from_args, main
from qfb_drake.run import yaml_input
from qfb_drake.run.config import from_dict, load_yaml
from qfb_drake.run.config_checks import MAX_LOG_SAMPLES, MAX_STEPS
from qfb_drake.sweep import spec as sweep_spec


@pytest.mark.parametrize("argv,field,size", [
    (["--duration", "1e9"], "'duration'", "1e+12 control ticks; the limit is 1e+07"),  # was MemoryError
    (["--duration", "1e6"], "'duration'", "1e+09 control ticks"),  # before: > 15 GB before step 1
    (["--log-period", "1e-9"], "'log_period'", "4e+10 log samples, 320 GB per logged column"),
    (["--control-period", "0", "--duration", "1e7"], "'duration'", "at least 1e+08 integration steps"),
    (["--control-period", "5", "--duration", "1"], "'control_period' (5 s)", "longer than the duration (1 s)"),
    (["--log-period", "5", "--duration", "1"], "'log_period' (5 s)", "longer than the duration (1 s)"),
])
def test_a_run_too_big_for_memory_or_time_is_refused_before_it_starts(tmp_path, capsys, argv, field, size):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out), "--no-replay", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qfb: invalid configuration: config field " + field) and size in err
    assert "Traceback" not in err and not out.exists()  # nothing was built or written


def test_the_limits_are_where_the_module_says():
    """The numbers of the refusals follow from duration / period (+ 1 log sample at t = 0)."""
    from_dict({"duration": MAX_STEPS * 1e-3, "log_period": 1e-3 * MAX_STEPS / (MAX_LOG_SAMPLES - 1)})
    with pytest.raises(ValueError, match="control ticks"):
        from_dict({"duration": MAX_STEPS * 1e-3 * 1.001, "log_period": 100.0})
    with pytest.raises(ValueError, match="log samples"):
        from_dict({"duration": 10.0, "log_period": 10.0 / (MAX_LOG_SAMPLES + 1)})


def _bomb(levels: int) -> str:
    """``levels`` anchors of ten aliases each: 10^levels nodes once expanded."""
    lines = ["_l0: &l0 [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]"]
    for i in range(1, levels + 1):
        lines.append(f"_l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("text,message", [
    (_bomb(6) + "circle: {normal: *l6}\n", "more than 100000 nodes once its aliases are expanded"),
    ("circle: &c {normal: [0, 1, *c]}\n", "a YAML alias refers to its own anchor"),
    ("duration: 1.0\nlaw: rate\nduration: 2.0\n", r"key 'duration' appears twice in one mapping \(line [35]\)"),
    ("circle: {radius: 0.1, radius: 0.2}\n", "key 'radius' appears twice"),
    ("locked_joints: " + "[" * 40 + "]" * 40 + "\n", "nested more than 32 deep"),
])
def test_yaml_that_expands_repeats_or_nests_too_far_is_refused(tmp_path, text, message):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_yaml(path)
    spec = tmp_path / "spec.yaml"
    spec.write_text("name: s\nbase:\n" + "".join(f"  {line}\n" for line in text.splitlines()))
    with pytest.raises(ValueError, match=message):  # a spec's base: the same reader
        sweep_spec.load(spec)


def test_an_alias_chain_in_a_spec_base_is_refused_instead_of_hanging_the_digest(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(_bomb(9) + "name: bomb\nbase: {arm: free_hand, locked_joints: *l9}\n")
    with pytest.raises(ValueError, match=r"sweep spec .*bomb.yaml: the YAML is more than 100000 nodes"):
        sweep_spec.load(path)


def test_duplicate_top_level_keys_of_a_spec_are_refused(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("name: a\ndraws: 2\nname: b\n")
    with pytest.raises(ValueError, match="key 'name' appears twice"):
        sweep_spec.load(path)


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    path = tmp_path / "big.yaml"
    path.write_text("duration: 1.0\n" + "# padding\n" * 200)
    monkeypatch.setattr(yaml_input, "MAX_BYTES", 1000)
    with pytest.raises(ValueError, match=r"big.yaml: 2014 bytes of YAML; the limit is 1000"):
        load_yaml(path)
    args = build_parser().parse_args(["run", "--set", "circle.normal=[" + "0, " * 400 + "1]"])
    with pytest.raises(ValueError, match="flag --set circle.normal: 1203 bytes of YAML; the limit is 1000"):
        config_from_args(args)  # --set values are YAML from outside too


@pytest.mark.parametrize("fields,message", [
    ({"duration": "abc"}, "config field 'duration': could not convert string to float"),
    ({"ee_offset": 3}, "config field 'ee_offset'"),
    ({"packages": ["a"]}, "config field 'packages'"),
    ({"circle": 3}, "config field 'circle' must be a mapping of its fields"),
    ({"K0": "soft"}, "config field 'K0'"),
    ({"q0": {"joint1": "up"}}, "config field 'q0'"),
    ({"simulator": {"accuracy": [1]}}, "config field 'simulator.accuracy'"),
])
def test_a_value_drakes_loader_rejects_is_named_by_its_field(fields, message):
    with pytest.raises(ValueError) as info:
        from_dict(fields)
    assert message in str(info.value)
