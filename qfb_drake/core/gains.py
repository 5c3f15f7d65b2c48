"""The laws' gains: the checks of gains and arguments, and :class:`LawGains`, the numbers a law
keeps in its Context.

The formulas are in :mod:`qfb_drake.core.formulas` (component-wise), J⁺ in :mod:`qfb_drake.core.inverse`
and the laws in :mod:`qfb_drake.core.laws`. Spatial vectors are in Drake's order
``[rotation; translation]``, so Yuan's ``[ṗ; ω] = J θ̇`` (eq. 18) is written
``V_WE_W = [w_WE_W; v_WE_W] = Jv_V_WE_W θ̇``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qfb_drake.core.choices import FEEDBACK_FORMS, FeedbackForm


def gain_matrix(value, name: str) -> np.ndarray:
    """A 3×3 symmetric positive-definite gain from a scalar, a 3-vector (diagonal) or a 3×3.

    Raises ValueError naming ``name`` for a wrong shape, a non-finite entry, an asymmetric
    matrix or one that is not positive definite.
    """
    K = np.asarray(value, dtype=float)
    if K.ndim == 0:
        K = float(K) * np.eye(3)
    elif K.shape == (3,):
        K = np.diag(K)
    elif K.shape == (9,):
        K = K.reshape(3, 3)
    if K.shape != (3, 3):
        raise ValueError(
            f"gain {name} must be a scalar, 3 diagonal entries or a 3x3 matrix; got shape "
            f"{np.shape(value)}"
        )
    if not np.all(np.isfinite(K)):
        raise ValueError(f"gain {name} has a non-finite entry: {K.tolist()}")
    if not np.allclose(K, K.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(K).max())):
        raise ValueError(f"gain {name} must be symmetric; got {K.tolist()}")
    eigenvalues = np.linalg.eigvalsh(K)
    if eigenvalues.min() <= 0.0:
        raise ValueError(
            f"gain {name} must be positive definite; its eigenvalues are {eigenvalues.tolist()}"
        )
    return K


def held_first_order_radius(K, h: float) -> float:
    """Spectral radius of ``I − h K``: the map of an error whose rate ``−K e`` is held over a
    control period h, ``e_(k+1) = (I − h K) e_k``.

    The rate law's position error under ideal servos (eq. 21 sampled: the hand's twist is the
    held command, exactly so for a free hand on a straight or resting path), and its
    orientation error for small angles with K = K0/2 (δq ≈ φ r/2, eq. 28) or K = K0 (the Euler
    form, 2 δη δq ≈ φ r, eq. 30). It diverges at a radius ≥ 1; for a scalar gain k that is
    ``h k ≥ 2``.
    """
    K = gain_matrix(K, "K")
    return float(np.abs(np.linalg.eigvals(np.eye(3) - h * K)).max())


def held_second_order_radius(Kp, Kv, h: float) -> float:
    """Spectral radius of the map of ``[e; ė]`` under eq. 34's error dynamics ë = −Kv ė − Kp e
    with the acceleration held over h (ideal acceleration servos, eqs. 35–36)::

        e_(k+1) = (I − h²/2 Kp) e_k + (h I − h²/2 Kv) ė_k,   ė_(k+1) = −h Kp e_k + (I − h Kv) ė_k

    For scalar (or commuting) gains each axis has ``z² − (2 − h kv − h² kp/2) z + 1 − h kv +
    h² kp/2``; Jury's test gives the stability region ``h kv < 2`` and ``h kp < 2 kv``. The
    orientation part is the same with kp = k0/2 (small angles, eqs. 40 and 44 alike) and kv = Kw.
    """
    Kp, Kv = gain_matrix(Kp, "Kp"), gain_matrix(Kv, "Kv")
    eye = np.eye(3)
    A = np.block([[eye - 0.5 * h * h * Kp, h * eye - 0.5 * h * h * Kv], [-h * Kp, eye - h * Kv]])
    return float(np.abs(np.linalg.eigvals(A)).max())


def check_law_arguments(num_velocities: int, singular_tolerance: float) -> None:
    """The checks every resolved-motion law makes: n ≥ 6 joints, 0 ≤ tolerance < 1."""
    if num_velocities < 6:
        raise ValueError(
            f"resolved motion control needs at least 6 joints for a 6-D hand motion; "
            f"the arm has {num_velocities}"
        )
    if not 0.0 <= singular_tolerance < 1.0:
        raise ValueError(f"singular_tolerance must be in [0, 1); got {singular_tolerance}")


def positive_scalar(value, name: str) -> float:
    """A finite scalar > 0, or ValueError naming ``name``."""
    if np.ndim(value) != 0:
        raise ValueError(f"{name} must be a scalar; got shape {np.shape(value)}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {value!r}") from None
    if not np.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
    return x


@dataclass(frozen=True)
class LawGains:
    """The law's numbers, in W: 3×3 gains as 9-tuples (rows), scalars as floats.

    ``K0`` is the rate law's gain (eq. 20); the acceleration law uses ``k0 = K0[0]`` with
    K0 = k0 I (eq. 40, and the log form) or k0 (2 δη)⁻¹ I (eq. 44), as a scalar. ``feedback``
    is stored as its index in :data:`~qfb_drake.core.choices.FEEDBACK_FORMS`.
    """

    Kp: tuple = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    K0: tuple = (0.2, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.2)
    Kv: tuple = (2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0)
    Kw: tuple = (2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0)
    feedback: FeedbackForm = FeedbackForm.QUATERNION
    deta_min: float = 1e-3  # eq. 44's bound on |δη|
    nullspace_gain: float = 0.0  # k of Liégeois's term (rate law)
    nullspace_damping: float = 0.0  # K_n (acceleration law)

    @staticmethod
    def make(Kp=1.0, K0=0.2, Kv=2.0, Kw=2.0, feedback=FeedbackForm.QUATERNION, deta_min=1e-3,
             nullspace_gain=0.0, nullspace_damping=0.0, scalar_K0: bool = False) -> "LawGains":
        """Checked gains from the friendly forms (scalar, 3 diagonal entries, 3×3); ValueError
        names the gain. ``scalar_K0``: the acceleration law's K0 must be a scalar k0."""
        if scalar_K0:
            K0 = positive_scalar(K0, "K0 (the scalar k0 of eq. 40/44)")
        as_tuple = lambda K, name: tuple(gain_matrix(K, name).ravel().tolist())  # noqa: E731
        for name, value in (("nullspace_gain", nullspace_gain), ("nullspace_damping", nullspace_damping)):
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0; got {value}")
        return LawGains(as_tuple(Kp, "Kp"), as_tuple(K0, "K0"), as_tuple(Kv, "Kv"),
                        as_tuple(Kw, "Kw"), FeedbackForm(feedback),
                        positive_scalar(deta_min, "deta_min"), float(nullspace_gain),
                        float(nullspace_damping))

    def changed(self, scalar_K0: bool, **changes) -> "LawGains":
        """These gains with some replaced, given in the friendly forms of :meth:`make`
        (checked; ValueError names an unknown or bad one)."""
        merged = dict(Kp=np.reshape(self.Kp, (3, 3)), K0=np.reshape(self.K0, (3, 3)),
                      Kv=np.reshape(self.Kv, (3, 3)), Kw=np.reshape(self.Kw, (3, 3)),
                      feedback=self.feedback, deta_min=self.deta_min,
                      nullspace_gain=self.nullspace_gain, nullspace_damping=self.nullspace_damping)
        unknown = set(changes) - set(merged)
        if unknown:
            raise ValueError(f"unknown gain(s) {sorted(unknown)}; known: {sorted(merged)}")
        merged.update(changes)
        if scalar_K0 and np.ndim(merged["K0"]) == 2:
            merged["K0"] = merged["K0"][0, 0]
        return LawGains.make(**merged, scalar_K0=scalar_K0)

    @property
    def k0(self) -> float:
        return self.K0[0]

    def to_vector(self) -> np.ndarray:
        return np.array((*self.Kp, *self.K0, *self.Kv, *self.Kw, float(FEEDBACK_FORMS.index(self.feedback)),
                         self.deta_min, self.nullspace_gain, self.nullspace_damping))

    @staticmethod
    def from_vector(v) -> "LawGains":
        x = v.tolist() if hasattr(v, "tolist") else list(v)
        return LawGains(tuple(x[0:9]), tuple(x[9:18]), tuple(x[18:27]), tuple(x[27:36]),
                        FEEDBACK_FORMS[int(x[36])], x[37], x[38], x[39])
