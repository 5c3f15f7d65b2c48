"""The pre-run check of the discrete gains (qfb_drake.run.config_checks.discrete_gain_problems),
against the free hand's own sampled run (it steps exactly over a held command, so the held
error maps are exact there), and the refusal, override and stop message it drives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qfb_drake.apps.cli import main
from qfb_drake.core.gains import held_first_order_radius, held_second_order_radius
from qfb_drake.run.config import CircleConfig, SimulationConfig, from_dict
from qfb_drake.run.config_checks import discrete_gain_problems
from qfb_drake.run.simulate import simulate

H = 0.01  # s: a coarse hold, so that the boundaries sit at modest gains


def free_hand(**fields) -> SimulationConfig:
    """A free hand at rest on a resting path (speed 0), started off it."""
    base = dict(arm="free_hand", control_period=H, log_period=H, duration=0.2,
                circle=CircleConfig(speed=0.0), offset_angle_deg=0.0, position_offset=[0.1, 0.0, 0.0],
                allow_unstable_gains=True)
    return SimulationConfig(**{**base, **fields})


@pytest.mark.parametrize("kp", [50.0, 150.0, 199.0, 201.0, 250.0])
def test_rate_law_position_error_follows_the_held_map(kp):
    """e_(k+1) = (1 − h Kp) e_k tick by tick; it diverges exactly when the check says so."""
    result = simulate(free_hand(Kp=kp, duration=0.1))
    e = result["e_p_x"]
    assert np.allclose(e[1:], (1.0 - H * kp) * e[:-1], rtol=1e-9, atol=1e-15)
    radius = held_first_order_radius(kp, H)
    assert radius == pytest.approx(abs(1.0 - H * kp), rel=1e-12)
    assert bool(discrete_gain_problems(free_hand(Kp=kp))) == (abs(e[-1]) > abs(e[0])) == (radius >= 1.0)


@pytest.mark.parametrize("feedback, scale", [("quaternion", 0.5), ("euler", 1.0)])
def test_rate_law_small_orientation_error_follows_the_held_map(feedback, scale):
    """Small angles: φ_(k+1) ≈ (1 − h K0/2) φ_k (δq) or (1 − h K0) φ_k (Euler form), to O(φ³);
    just inside the boundary φ shrinks, just outside it grows."""
    boundary = 2.0 / (scale * H)
    for k0, grows in ((0.95 * boundary, False), (1.05 * boundary, True)):
        result = simulate(free_hand(K0=k0, feedback=feedback, offset_angle_deg=0.5,
                                    position_offset=[0.0, 0.0, 0.0]))
        phi = result["phi"]
        assert phi[1] == pytest.approx(abs(1.0 - scale * H * k0) * phi[0], rel=1e-4)
        assert (phi[-1] > phi[0]) == grows
        assert bool(discrete_gain_problems(free_hand(K0=k0, feedback=feedback))) == grows


def test_acceleration_law_error_follows_the_held_second_order_map():
    """[e; ė]_(k+1) = A [e; ė]_k with the map of held_second_order_radius, tick by tick; on each
    side of Jury's boundary h·kp = 2 kv the run decays or grows as the spectral radius says."""
    kv = 50.0  # h kv = 0.5 < 2: the boundary is kp = 2 kv / h = 10 000
    for kp in (0.9 * 2 * kv / H, 1.1 * 2 * kv / H):
        result = simulate(free_hand(law="acceleration", Kp=kp, Kv=kv, Kw=2.0, duration=0.5))
        e, v = result["e_p_x"], result["hand_v_x"]  # e = p − p_d, ė = v on a resting path
        A = np.array([[1.0 - 0.5 * H * H * kp, H - 0.5 * H * H * kv], [-H * kp, 1.0 - H * kv]])
        predicted = A @ np.stack((e[:-1], v[:-1]))
        assert np.allclose(predicted, np.stack((e[1:], v[1:])), rtol=1e-9, atol=1e-12)
        radius = held_second_order_radius(kp, kv, H)
        assert radius == pytest.approx(np.abs(np.linalg.eigvals(A)).max(), rel=1e-12)
        grows = math.hypot(e[-1], v[-1] * H) > math.hypot(e[0], v[0] * H)
        assert grows == (radius >= 1.0) == bool(discrete_gain_problems(
            free_hand(law="acceleration", Kp=kp, Kv=kv)))


@pytest.mark.parametrize("feedback, stiffness", [("quaternion", 0.5), ("euler", 0.5), ("log", 1.0)])
def test_acceleration_law_orientation_boundary_depends_on_the_form(feedback, stiffness):
    """Eq. 34 at small angles: K0 e0 ≈ (k0/2) φ r for δq (eq. 40) and for 2 δη δq (eq. 44), but
    k0 φ r for the log form, so the held map's boundary h·(that stiffness) = 2 Kω sits at k0 =
    2 Kω/h for the log form and at twice that for the other two; the check and the run agree on
    each side of it."""
    kw = 5.0
    boundary = 2.0 * kw / (stiffness * H)
    for k0, grows in ((0.9 * boundary, False), (1.1 * boundary, True)):
        config = free_hand(law="acceleration", feedback=feedback, K0=k0, Kw=kw, offset_angle_deg=0.5,
                           position_offset=[0.0, 0.0, 0.0], duration=0.5)
        phi = simulate(config)["phi"]
        assert (phi[-5:].max() > phi[0]) == grows, (feedback, k0)
        assert bool(discrete_gain_problems(config)) == grows, (feedback, k0)


def test_jury_region_of_the_held_second_order_map():
    """Scalar gains: spectral radius < 1 exactly when h kv < 2 and h kp < 2 kv (Jury's test on
    z² − (2 − h kv − h² kp/2) z + 1 − h kv + h² kp/2)."""
    rng = np.random.default_rng(3)
    for _ in range(400):
        kp, kv = 10.0 ** rng.uniform(-1, 5, size=2)
        a, b = H * kv, H * kp
        if min(abs(a - 2.0), abs(b - 2.0 * kv)) < 1e-3 * max(1.0, b):
            continue  # on the boundary itself the radius is 1 to rounding
        assert (held_second_order_radius(kp, kv, H) < 1.0) == (a < 2.0 and b < 2.0 * kv), (kp, kv)


def test_unstable_gains_are_refused_before_the_run_and_named(tmp_path, capsys):
    """Kp·h = 1000 at the default 1 ms: exit 2 naming the gain and the bound, no folder written;
    K0 the same; continuous control is not checked."""
    out = tmp_path / "kp"
    assert main(["--Kp", "1e6", "--duration", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "qfb: invalid configuration: unstable discrete gain Kp" in err
    assert "(I − h Kp) = 999 ≥ 1" in err and "here 1000" in err and "--allow-unstable-gains" in err
    assert not out.exists()
    with pytest.raises(ValueError, match=r"unstable discrete gain K0: spectral radius \(I − h K0/2\) = 499"):
        from_dict({"K0": 1e6})
    with pytest.raises(ValueError, match=r"unstable discrete gain K0, Kw"):
        from_dict({"K0": 1e6, "law": "acceleration"})
    with pytest.raises(ValueError, match=r"unstable discrete gain Kv_joint"):
        from_dict({"Kv_joint": 2500.0, "joint_level": "computed_torque"})
    assert from_dict({"Kp": 1e6, "control_period": 0.0}).Kp == 1e6  # continuous: no hold


def test_an_allowed_unstable_gain_is_the_named_cause_of_the_stop(tmp_path, capsys):
    """Overridden, the Kp·h = 1000 run stops within a few ticks; the stop names the gain first,
    then what the law met; the health record carries it as a warning."""
    code = main(["--Kp", "1e6", "--duration", "1", "--out", str(tmp_path / "run"), "--quiet",
                 "--no-replay", "--allow-unstable-gains"])
    out = capsys.readouterr().out
    assert code == 1
    first = out.splitlines()[0]
    assert first.startswith("stopped at t = ") and ": unstable discrete gain Kp: " in first
    assert first.index("unstable discrete gain") < first.index("what stopped it:")
    assert "  warning: unstable discrete gain Kp" in out
