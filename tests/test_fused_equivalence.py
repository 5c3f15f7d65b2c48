"""``implementation: fused`` (the default) against ``modular``: the same logs to 1e-9.

Both implementations call the same functions (:mod:`qfb_drake.core.formulas`, :mod:`qfb_drake.core.laws`,
:mod:`qfb_drake.core.inverse`, :mod:`qfb_drake.robot.hand_models`), each tested alone in
tests/test_formulas.py and tests/test_inverse.py. What is left to guard here is the wiring:
which inputs reach which function, the sign memory's events, the held command, the free
hand's state and the noise sequence inside the fused tick. So the closed loop is compared column
by column for both laws and joint levels, the sign policies with memory, continuous-time
control, a rotating desired orientation, each kinematics backend, orientation noise, the free
hand, the damped inverse and a run that stops on a singular Jacobian. Tests never assert speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake import SimulationConfig, simulate

TOLERANCE = 1e-9


# -- the closed loop ----------------------------------------------------------------------------


def assert_same_logs(config: SimulationConfig) -> None:
    results = {impl: simulate(SimulationConfig(**{**config.__dict__, "implementation": impl}))
               for impl in ("modular", "fused")}
    modular, fused = results["modular"], results["fused"]
    assert fused.completed == modular.completed, (modular.message, fused.message)
    assert fused.message == modular.message
    assert set(fused.columns) == set(modular.columns)
    assert len(fused.t) == len(modular.t) > 10
    for name, values in modular.columns.items():
        np.testing.assert_allclose(fused[name], values, rtol=0, atol=TOLERANCE, err_msg=name)


@pytest.mark.parametrize("joint_level,feedback", [("kinematic", "quaternion"),
                                                  ("computed_torque", "euler")])
@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_section_v_fused_equals_modular(law, feedback, joint_level):
    assert_same_logs(SimulationConfig(arm="t3_776", law=law, feedback=feedback,
                                      joint_level=joint_level, duration=1.5))


@pytest.mark.parametrize("law,joint_level", [("rate", "kinematic"), ("rate", "computed_torque"),
                                             ("acceleration", "computed_torque")])
def test_redundant_arm_fused_equals_modular(law, joint_level):
    assert_same_logs(SimulationConfig(arm="srs7", law=law, joint_level=joint_level, duration=1.5))


@pytest.mark.parametrize("policy,law", [("continuous", "rate"), ("hybrid", "acceleration")])
def test_sign_policies_with_memory_fused_equals_modular(policy, law):
    # q_WD in the other hemisphere, 160° off: δη(0) < 0, so hybrid starts at h = −1 and
    # continuous unwinds; the memory (q_WE sign, h, switch count) is exercised every tick.
    assert_same_logs(SimulationConfig(
        arm="t3_776", law=law, feedback="euler" if law == "acceleration" else "quaternion",
        sign_policy=policy, flip_desired_quaternion=True, offset_angle_deg=160.0,
        offset_axis=[0.3, 0.2, 1.0], K0=1.0, duration=1.5, joint_level="kinematic"))


@pytest.mark.parametrize("joint_level", ["kinematic", "computed_torque"])
def test_continuous_time_control_fused_equals_modular(joint_level):
    assert_same_logs(SimulationConfig(arm="t3_776", joint_level=joint_level, control_period=0.0,
                                      sign_policy="hybrid", duration=1.0))


def test_rotating_desired_orientation_through_the_ports():
    assert_same_logs(SimulationConfig(arm="t3_776", desired_angular_velocity=[0.0, 0.0, 0.3],
                                      law="acceleration", joint_level="computed_torque",
                                      duration=1.5))


def test_a_stop_on_a_singular_jacobian_is_the_same():
    # σ_min/σ_max of the section-V start is ~0.2: a tolerance of 0.25 stops the run at once.
    config = SimulationConfig(arm="t3_776", singular_tolerance=0.25, duration=1.0)
    results = {impl: simulate(SimulationConfig(**{**config.__dict__, "implementation": impl}))
               for impl in ("modular", "fused")}
    assert not results["modular"].completed and not results["fused"].completed
    assert results["fused"].message == results["modular"].message


@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_zero_reference_kinematics_fused_equals_modular(law):
    assert_same_logs(SimulationConfig(arm="t3_776_offset", kinematics="zero_reference", law=law,
                                      duration=1.0))


@pytest.mark.parametrize("policy", ["shortest", "hybrid"])
def test_orientation_noise_fused_equals_modular(policy):
    # The same NoiseSequence applied inside the fused tick and by OrientationNoise; under
    # noise the shortest policy tracks its sign switches (an event per tick) in both.
    assert_same_logs(SimulationConfig(arm="srs7", orientation_noise_deg=2.0, noise_seed=3,
                                      sign_policy=policy, offset_angle_deg=178.0, K0=0.5,
                                      duration=1.0))


@pytest.mark.parametrize("law", ["rate", "acceleration"])
@pytest.mark.parametrize("policy", ["shortest", "continuous"])
def test_free_hand_fused_equals_modular(law, policy):
    assert_same_logs(SimulationConfig(arm="free_hand", law=law, sign_policy=policy,
                                      flip_desired_quaternion=True, offset_angle_deg=150.0,
                                      offset_axis=[1.0, -2.0, 0.5], K0=1.0, duration=2.0,
                                      control_period=0.01))


def test_damped_inverse_fused_equals_modular():
    assert_same_logs(SimulationConfig(arm="t3_776", inverse="damped", damping_threshold=0.5,
                                      damping_max=0.1, duration=1.0))


def test_events_only_where_the_configuration_needs_them():
    """Under ``shortest`` with the damped inverse and computed torque the fused law declares no
    discrete state and no event (the tick enters Python only when a port is evaluated); the sign
    memory, the det J sign (exact inverse, n = 6) and the held command each add state, all
    updated by one periodic event."""
    from qfb_drake.run.diagram import build_diagram

    def law_of(**fields):
        built = build_diagram(SimulationConfig(**fields))
        context = built.law.CreateDefaultContext()
        return built.law, context

    law, context = law_of(joint_level="computed_torque", inverse="damped")
    assert context.num_discrete_state_groups() == 0
    assert law.GetUniquePeriodicDiscreteUpdateAttribute() is None
    law, context = law_of(joint_level="computed_torque")  # exact: det J memory
    assert context.num_discrete_state_groups() == 1
    assert law.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == 1e-3
    law, context = law_of(sign_policy="hybrid")  # memory + det + held command, one event
    assert context.num_discrete_state_groups() == 3
    assert law.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == 1e-3


def test_one_built_diagram_reruns_with_other_gains():
    """The gains live in the Context: a diagram built for K0 = 0.2 and re-run with K0 = 0.5 gives
    the logs of a diagram built for K0 = 0.5 (to rounding)."""
    from pydrake.systems.analysis import InitializeParams, Simulator

    from qfb_drake.run.diagram import build_diagram
    from qfb_drake.run.simulate import initialize

    def run(built, **gains):
        simulator = Simulator(built.diagram)
        simulator.get_mutable_integrator().set_target_accuracy(1e-8)
        context = simulator.get_mutable_context()
        if gains:
            built.set_gains(context, **gains)
        initialize(built, context)
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        simulator.AdvanceTo(1.0)
        return built.logger.FindLog(context).data()

    for implementation in ("fused", "modular"):
        config = dict(implementation=implementation, duration=1.0)
        reused = run(build_diagram(SimulationConfig(K0=0.2, **config)), K0=0.5)
        fresh = run(build_diagram(SimulationConfig(K0=0.5, **config)))
        np.testing.assert_allclose(reused, fresh, rtol=0, atol=1e-12)
        assert not np.allclose(reused, run(build_diagram(SimulationConfig(K0=0.2, **config))))


@pytest.mark.parametrize("implementation", ["fused", "modular"])
def test_reconfigure_a_built_diagram_equals_a_fresh_build(implementation):
    """Gains, the initial error (axis, angle, hemisphere) and the position offset live in the
    Context: a diagram built for one run and reconfigured for another logs what a fresh build
    of the other logs. Only the path's centre is reached another way (c_A + (c_B − c_A) instead
    of c_B: a rounding of ~1e-16 m), hence 1e-12 and not bit equality; re-running the first
    configuration is bit-identical."""
    from pydrake.systems.analysis import InitializeParams, Simulator

    from qfb_drake.run.diagram import build_diagram
    from qfb_drake.run.simulate import initialize

    def run(built, config=None):
        simulator = Simulator(built.diagram)
        simulator.get_mutable_integrator().set_target_accuracy(1e-8)
        context = simulator.get_mutable_context()
        if config is not None:
            built.reconfigure(context, config)
        initialize(built, context)
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        simulator.AdvanceTo(1.0)
        return built.logger.FindLog(context).data()

    base = dict(implementation=implementation, duration=1.0, sign_policy="hybrid")
    first = SimulationConfig(**base)
    other = SimulationConfig(K0=[0.5, 0.3, 0.4], Kp=2.0, offset_axis=[1.0, 2.0, 0.5],
                             offset_angle_deg=120.0, flip_desired_quaternion=True,
                             position_offset=[0.01, -0.02, 0.0], **base)
    built = build_diagram(first)
    np.testing.assert_allclose(run(built, other), run(build_diagram(other)), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run(built, first), run(build_diagram(first)))
    with pytest.raises(ValueError, match="'law'"):
        built.reconfigure(built.diagram.CreateDefaultContext(),
                          SimulationConfig(law="acceleration", **base))


@pytest.mark.parametrize("implementation", ["fused", "modular"])
def test_set_feedback_switches_the_form_everywhere(implementation):
    """BuiltDiagram.set_feedback (the live view's switch) on a diagram built for e0 = δq gives
    the logs of one built for e0 = 2 δη δq (the modular error and law both switch)."""
    from qfb_drake.run.diagram import build_diagram
    from qfb_drake.run.simulate import initialize, make_simulator
    from pydrake.systems.analysis import InitializeParams

    def run(config, switch=None):
        built = build_diagram(config)
        simulator = make_simulator(built.diagram, config)
        context = simulator.get_mutable_context()
        if switch:
            built.set_feedback(context, switch)
        initialize(built, context)
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        simulator.AdvanceTo(1.0)
        return built.logger.FindLog(context).data()

    base = dict(implementation=implementation, duration=1.0, law="acceleration",
                joint_level="computed_torque")
    np.testing.assert_array_equal(run(SimulationConfig(**base), "euler"),
                                  run(SimulationConfig(feedback="euler", **base)))
