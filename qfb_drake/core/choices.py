"""The named choices of a run: which law, which feedback form, which sign policy, ...

Every choice is a :class:`~enum.StrEnum`, so a member equals its value string
(``Law.RATE == "rate"``) and a configuration read from YAML can hold the plain string.
"""

from enum import StrEnum


class Law(StrEnum):
    """Which resolved-motion law closes the loop."""

    RATE = "rate"  # eq. 20
    ACCELERATION = "acceleration"  # eq. 34


class FeedbackForm(StrEnum):
    """Which orientation feedback ``e0`` the laws use (section III, and the logarithm that
    Drake's DiffIK, pink and mink use; docs/error_forms.md compares the three)."""

    QUATERNION = "quaternion"  # eq. 28: e0 = δq = sin(φ/2) r
    EULER_ROTATION = "euler"  # eq. 30: e0 = 2 δη δq = sin φ r
    LOGARITHM = "log"  # e0 = φ r = 2 atan2(‖δq‖, δη) δq/‖δq‖, the rotation vector of the error


#: The feedback forms in the order their index is stored in a numeric parameter (new forms go
#: at the end, so a stored index keeps its meaning).
FEEDBACK_FORMS = (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION, FeedbackForm.LOGARITHM)


class SignPolicy(StrEnum):
    """How the double cover q ≡ −q is resolved in the error
    (:mod:`qfb_drake.systems.quaternion_error`)."""

    SHORTEST = "shortest"
    CONTINUOUS = "continuous"
    HYBRID = "hybrid"


class JointLevel(StrEnum):
    KINEMATIC = "kinematic"  # ideal servos: θ̇ = θ̇_C (rate) or θ̈ = θ̈_C (acceleration)
    COMPUTED_TORQUE = "computed_torque"  # MultibodyPlant dynamics + Drake's InverseDynamics


class KinematicsBackend(StrEnum):
    """Where the laws' X_WE, J, V_WE and J̇θ̇ come from (both give the same numbers to ~1e-15)."""

    PLANT = "plant"  # HandKinematics: the MultibodyPlant's kinematics
    ZERO_REFERENCE = "zero_reference"  # ZeroReferenceKinematics: axes at q = 0 (Gupta 1986)


class Implementation(StrEnum):
    """How the controller is built (both give the same logs to 1e-9, tests/test_fused_equivalence.py)."""

    MODULAR = "modular"  # HandKinematics → QuaternionError → law: one system per equation
    FUSED = "fused"  # FusedResolvedRate / FusedResolvedAcceleration: one evaluation per tick


class InverseKind(StrEnum):
    """How J⁺ of eqs. 20/34 is formed."""

    EXACT = "exact"  # the paper's inverse / Moore–Penrose inverse; stops at a singularity
    DAMPED = "damped"  # damped least squares, damping grows as σ_min falls (qfb_drake.core.inverse)


class TaskFrame(StrEnum):
    """The frame the task vectors (offset axis, ω_d, circle normal and direction, position
    offset) are written in: the world W, or the hand frame E at t = 0."""

    WORLD = "world"
    HAND = "hand"


class HeldSignal(StrEnum):
    """What a digital computed-torque loop samples and holds over each control period."""

    TORQUE = "torque"  # the torque (realistic digital torque loop): O(h) error under gravity
    ACCELERATION = "acceleration"  # θ̈_C held, inverse dynamics on the current state (idealised)
