"""The ``qfb`` command and the section V experiment, in short runs."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from qfb_drake.apps.cli import main
from qfb_drake.core.closed_form import dq_norm
from qfb_drake.output.files import load_csv
from qfb_drake.run.simulate import LEADING_COLUMNS

REPO = Path(__file__).resolve().parents[1]


def test_cli_writes_the_log_columns(tmp_path):
    out = tmp_path / "run"
    code = main(["--out", str(out), "--duration", "1", "--feedback", "euler", "--K0", "0.3",
                 "--offset-angle", "45", "--no-replay", "--quiet"])
    assert code == 0
    log = load_csv(out / "run.csv")
    header = list(log)
    joints = [f"q_joint{i}" for i in range(1, 7)]
    assert header[: len(LEADING_COLUMNS) + 6] == list(LEADING_COLUMNS) + joints
    assert log["t"][0] == 0.0 and abs(log["t"][-1] - 1.0) < 1e-9
    # The flags reached the run: 45° start, Euler form, K0 = 0.3 (the logged gain).
    assert abs(log["phi"][0] - np.radians(45.0)) < 1e-9
    assert np.allclose(log["K0_used"], 0.3)
    np.testing.assert_allclose(log["dq_norm"], np.abs(np.sin(log["phi"] / 2)), atol=1e-9)
    npz = np.load(out / "run.npz")
    np.testing.assert_allclose(npz["dq_norm"], log["dq_norm"], rtol=1e-9)
    assert (out / "run.png").stat().st_size > 10_000


def test_cli_yaml_and_flags_compose(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text("law: acceleration\nduration: 0.5\nKp: 4.0\nKv: 4.0\n")
    out = tmp_path / "run"
    assert main(["--config", str(config), "--Kw", "3", "--out", str(out), "--no-replay", "--quiet"]) == 0
    text = (out / "run.yaml").read_text()
    assert "law: acceleration" in text and "Kw: 3.0" in text and "Kp: 4.0" in text


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--Kp", "-1"], "'Kp' must be positive definite"),
        (["--Kp", "1", "2"], "gain 'Kp' must be a scalar"),
        (["--offset-axis", "0", "0", "0"], "'offset_axis' must not be the zero vector"),
        (["--ee-frame", "nope"], "no frame named 'nope'"),
        (["--arm", "robot9000"], "config field 'arm'"),
    ],
)
def test_cli_rejects_bad_configuration(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path / "x"), "--no-replay", "--quiet"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x" / "run.csv").exists()  # nothing was simulated


def _load_section_v():
    spec = importlib.util.spec_from_file_location("section_v", REPO / "experiments" / "section_v.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_section_v_short_mode(tmp_path):
    """Short mode: 12 s of each form at the paper's 1 ms rate. A zero-order hold of period h
    makes eq. 22 a forward-Euler map with relative error O(k h) per unit k t, here
    ≤ 0.2·1e-3·(1 + 0.2·10) ≈ 6e-4: the table must agree with the closed form to 1e-3."""
    section_v = _load_section_v()
    out = tmp_path / "sv"
    assert section_v.main(["--short", "--out", str(out), "--quiet"]) == 0
    with open(out / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["feedback"] for r in rows} == {"quaternion", "euler"}
    for row in rows:
        expected = dq_norm(float(row["t_s"]), np.pi / 2, 0.2, row["feedback"])
        assert abs(float(row["dq_norm_closed_form"]) - expected) < 1e-12
        assert abs(float(row["dq_norm_sim"]) / expected - 1.0) < 1e-3
    for stem in ("fig4_quaternion", "fig5_euler"):
        for suffix in (".csv", ".npz", ".png", ".yaml", "_replay.html"):
            assert (out / f"{stem}{suffix}").stat().st_size > 0
        html = (out / f"{stem}_replay.html").read_text()
        assert "<html" in html.lower() and len(html) > 100_000
    # The two figures differ as eqs. 29 and 32 predict: Euler feedback converges faster near 0.
    fig4, fig5 = load_csv(out / "fig4_quaternion.csv"), load_csv(out / "fig5_euler.csv")
    assert fig5["dq_norm"][-1] < 0.6 * fig4["dq_norm"][-1]


def _experiment_names():
    from qfb_drake.apps.cli import experiments

    return sorted(experiments())


@pytest.mark.parametrize("name", _experiment_names())
def test_every_experiment_imports_and_answers_help(name, capsys):
    """`qfb experiment NAME --help` for every shipped experiment: its imports resolve (one of
    them imported a name that had moved) and its argument parser builds."""
    from qfb_drake.apps.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["experiment", name, "--help"])
    assert stop.value.code == 0
    assert "usage" in capsys.readouterr().out
