"""The closed form of eq. 22 for a configuration: where it applies, and φ(t) from its start.

Used by the run-health record (rule 2, :mod:`qfb_drake.run.health`) and by the figures
(the dashed closed-form curve of :func:`qfb_drake.output.plots.plot_orientation_response`).
"""


import numpy as np

from qfb_drake.core.choices import FeedbackForm, JointLevel, Law, SignPolicy
from qfb_drake.core.closed_form import error_angle as closed_form_error_angle
from qfb_drake.core.closed_form import sampled_error_angle, sampled_steps
from qfb_drake.core.quaternion import physical_angle


def initial_error_angle(config) -> float:
    r"""φ(0) ∈ [0, 2π] of the error pair the rate law feeds back, from the configured start.

    The hand starts rotated by θ = ``offset_angle_deg`` about the offset axis from the desired
    orientation, so ``q_WD(0)* ⊗ q_WE(0)`` has δη = cos(θ/2), or −cos(θ/2) with
    ``flip_desired_quaternion`` (q_WD → −q_WD negates the pair), and ‖δq‖ = |sin(θ/2)|:
    ``φ = 2 atan2(|sin(θ/2)|, ±cos(θ/2))``. A pair with δη < 0 is (φ' = 2π − φ_short about −r).

    * ``shortest`` negates such a pair, and ``hybrid`` starts with h(0) = sign δη(0): both feed
      back the short-way angle ``min(φ, 2π − φ)``.
    * ``continuous`` keeps the pair: e0 = δq (or φ r) then drives φ' through π to 0, the long
      way (φ̇ = −k sin(φ/2), or −k φ, holds on all of [0, 2π), see
      :mod:`qfb_drake.core.closed_form`), so the closed form starts from φ' itself.
    * The Euler form e0 = 2 δη δq is the same for both signs of the pair, so under every
      policy the hand turns as from the short-way angle.
    """
    half = 0.5 * np.radians(config.offset_angle_deg)
    deta = -np.cos(half) if config.flip_desired_quaternion else np.cos(half)
    phi = 2.0 * np.arctan2(abs(np.sin(half)), deta)
    if config.sign_policy == SignPolicy.CONTINUOUS and config.feedback != FeedbackForm.EULER_ROTATION:
        return float(phi)
    return float(physical_angle(phi))


def fixed_axis_parameters(config):
    """``(φ0, k)`` of eq. 22's fixed-axis solution when it applies to ``config``, else None: the
    rate law with a constant desired orientation, an isotropic K0 = k I and no orientation
    noise (a noisy measurement steers the hand off the fixed axis: the closed form is not the
    noisy loop's), starting from :func:`initial_error_angle`."""
    K0 = config.resolved_K0()
    if (config.law != Law.RATE or np.size(K0) != 1 or any(config.desired_angular_velocity)
            or config.orientation_noise_deg != 0.0):
        return None
    return initial_error_angle(config), float(np.ravel(K0)[0])


def fixed_axis_angle(config, t: np.ndarray, sampled: bool = False):
    """φ(t) of eq. 22's fixed-axis solution when it applies to ``config``, else None.
    ``sampled``: the solution under the configuration's zero-order hold
    (:func:`qfb_drake.core.closed_form.sampled_error_angle`) instead of in continuous time."""
    parameters = fixed_axis_parameters(config)
    if parameters is None:
        return None
    phi0, k = parameters
    if sampled and config.control_period > 0.0:
        return sampled_error_angle(t, phi0, k, config.feedback, config.control_period)
    return closed_form_error_angle(t, phi0, k, config.feedback)


def fixed_axis_closed_form(config, t: np.ndarray):
    """``(t, ‖δq‖)`` of eq. 22's closed form (continuous time) when it applies, else None."""
    phi = fixed_axis_angle(config, t)
    return None if phi is None else (t, np.sin(0.5 * phi))


class ClosedFormReference:
    """Rule 2's reference: the physical error angle of eq. 22's fixed-axis solution, read at
    the control ticks of a run in increasing time, chunk by chunk, in O(1) memory.

    The solution lives on the tick grid ``j · step`` (``step`` = the control period, 1 ms when
    continuous) and is interpolated linearly in between (with step ≤ 1 ms and |φ̈| ≤ k² φ0 the
    interpolation error is below 1e-7 rad, far under any gap threshold). With ideal servos
    under a hold (``sampled``) the grid values are the sampled solution
    (:func:`qfb_drake.core.closed_form.sampled_steps`: the held command turns the hand about the
    fixed axis), which a correct run follows to the O(h²)-per-tick effect of J changing within
    a period (measured: 3.9e-6 rad on section V at 1 ms, 1e-15 on the free hand), where the
    continuous closed form is off by O(K0 h); otherwise the continuous-time solution. ``phi0``
    and ``k`` may be arrays over the runs of a batch (one column each).
    """

    def __init__(self, phi0, k, form, step: float, sampled: bool):
        self.phi0, self.k = np.asarray(phi0, dtype=float), np.asarray(k, dtype=float)
        self.form, self.step, self.sampled = FeedbackForm(form), float(step), bool(sampled)

    def start(self):
        """The carry of a run that has read nothing yet: (grid index, φ there)."""
        return 0, self.phi0

    def _grid(self, j0: int, j1: int, carry):
        """The raw φ at grid indices j0 … j1 (rows, j1 > j0) and the carry for the next read
        (which starts at or after tick j1 − 1)."""
        if not self.sampled:
            t = np.arange(j0, j1 + 1) * self.step
            return closed_form_error_angle(t.reshape((-1,) + (1,) * self.phi0.ndim), self.phi0,
                                           self.k, self.form), carry
        j, phi = carry
        if j0 < j:
            raise ValueError(f"reference read back in time (tick {j0} after tick {j})")
        if j0 > j:
            phi = sampled_steps(phi, self.k, self.form, self.step, j0 - j)[-1]
        rows = sampled_steps(phi, self.k, self.form, self.step, j1 - j0)
        return rows, (j1 - 1, rows[-2])

    def angles(self, t: np.ndarray, carry):
        """``(angles, carry)``: the reference's physical angle at the non-decreasing times ``t``
        (rows = times), read on from ``carry`` (:meth:`start`, then what the last read gave)."""
        x = np.asarray(t, dtype=float) / self.step
        k = np.maximum(np.floor(x).astype(int), 0)
        j0 = int(k[0])
        raw, carry = self._grid(j0, int(k[-1]) + 1, carry)
        grid = physical_angle(raw)
        a = np.clip(x - k, 0.0, 1.0).reshape((-1,) + (1,) * self.phi0.ndim)
        i = k - j0
        return grid[i] * (1.0 - a) + grid[i + 1] * a, carry


def closed_form_reference(config) -> ClosedFormReference | None:
    """The :class:`ClosedFormReference` of ``config`` where eq. 22's closed form applies to it
    (:func:`fixed_axis_parameters`), else None."""
    parameters = fixed_axis_parameters(config)
    if parameters is None:
        return None
    phi0, k = parameters
    sampled = config.joint_level == JointLevel.KINEMATIC and config.control_period > 0.0
    return ClosedFormReference(phi0, k, config.feedback, config.control_period or 1e-3, sampled)
