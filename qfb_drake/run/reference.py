"""The closed form of eq. 22 for a configuration: where it applies, and φ(t) from its start.

Used by the run-health record (rule 2, :mod:`qfb_drake.run.health`) and by the figures
(the dashed closed-form curve of :func:`qfb_drake.output.plots.plot_orientation_response`).
"""

import numpy as np

from qfb_drake.core.choices import FeedbackForm, Law, SignPolicy
from qfb_drake.core.closed_form import error_angle as closed_form_error_angle, sampled_error_angle


def initial_error_angle(config) -> float:
    r"""φ(0) ∈ [0, 2π] of the error pair the rate law feeds back, from the configured start.

    The hand starts rotated by θ = ``offset_angle_deg`` about the offset axis from the desired
    orientation, so ``q_WD(0)* ⊗ q_WE(0)`` has δη = cos(θ/2), or −cos(θ/2) with
    ``flip_desired_quaternion`` (q_WD → −q_WD negates the pair), and ‖δq‖ = |sin(θ/2)|:
    ``φ = 2 atan2(|sin(θ/2)|, ±cos(θ/2))``. A pair with δη < 0 is (φ' = 2π − φ_short about −r).

    * ``shortest`` negates such a pair, and ``hybrid`` starts with h(0) = sign δη(0): both feed
      back the short-way angle ``min(φ, 2π − φ)``.
    * ``continuous`` keeps the pair: e0 = δq then drives φ' through π to 0, the long way
      (φ̇ = −k sin(φ/2) holds on all of [0, 2π), see :mod:`qfb_drake.core.closed_form`), so the
      closed form starts from φ' itself.
    * The Euler form e0 = 2 δη δq is the same for both signs of the pair, so under every
      policy the hand turns as from the short-way angle.
    """
    half = 0.5 * np.radians(config.offset_angle_deg)
    deta = -np.cos(half) if config.flip_desired_quaternion else np.cos(half)
    phi = 2.0 * np.arctan2(abs(np.sin(half)), deta)
    if config.sign_policy == SignPolicy.CONTINUOUS and config.feedback == FeedbackForm.QUATERNION:
        return float(phi)
    return float(min(phi, 2.0 * np.pi - phi))


def fixed_axis_angle(config, t: np.ndarray, sampled: bool = False):
    """φ(t) of eq. 22's fixed-axis solution when it applies to ``config``, else None.

    It applies to the rate law with a constant desired orientation and an isotropic K0,
    starting from :func:`initial_error_angle`. ``sampled``: the solution under the
    configuration's zero-order hold (:func:`qfb_drake.core.closed_form.sampled_error_angle`) instead
    of in continuous time.
    """
    K0 = config.resolved_K0()
    if config.law != Law.RATE or np.size(K0) != 1 or any(config.desired_angular_velocity):
        return None
    phi0, k = initial_error_angle(config), float(np.ravel(K0)[0])
    if sampled and config.control_period > 0.0:
        return sampled_error_angle(t, phi0, k, config.feedback, config.control_period)
    return closed_form_error_angle(t, phi0, k, config.feedback)


def fixed_axis_closed_form(config, t: np.ndarray):
    """``(t, ‖δq‖)`` of eq. 22's closed form (continuous time) when it applies, else None."""
    phi = fixed_axis_angle(config, t)
    return None if phi is None else (t, np.sin(0.5 * phi))
