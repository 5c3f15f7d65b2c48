"""OrientationNoise: measurement noise on the hand orientation (for the 180° robustness study).

.. pydrake_system::

    name: OrientationNoise
    input_ports:
    - X_WE  (RigidTransform, true hand pose)
    output_ports:
    - X_WE_measured  (RigidTransform: R = Exp(n_k) R_WE, same position)

``n_k`` is a rotation vector drawn once per ``period`` (held in between), with independent
normal components of standard deviation σ/√3, so the rms rotation angle is σ. The draws are a
pure function of ``seed`` and the sample index k = floor(t / period): the same seed gives the
same noise whatever the order of evaluation, and the system has no state.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from qfb_drake.core import quaternion as quat

_CHUNK = 4096


class NoiseSequence:
    """The noise rotations ``Exp(n_k)`` as a pure function of ``(seed, k)`` (module docstring);
    the fused laws apply the same sequence inside their tick."""

    def __init__(self, sigma: float, period: float, seed: int = 0):
        if not (np.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"orientation noise rms must be >= 0; got {sigma}")
        if not (np.isfinite(period) and period > 0.0):
            raise ValueError(f"orientation noise period must be > 0; got {period}")
        self.sigma, self.period, self.seed = float(sigma), float(period), int(seed)
        self._chunks: dict[int, np.ndarray] = {}  # a memo of a pure function of (seed, chunk)

    def sample(self, k: int) -> np.ndarray:
        """The rotation-vector noise n_k (rad) of sample index k."""
        chunk, offset = divmod(int(k), _CHUNK)
        if chunk not in self._chunks:
            rng = np.random.default_rng([self.seed, chunk])
            self._chunks[chunk] = rng.normal(scale=self.sigma / np.sqrt(3.0), size=(_CHUNK, 3))
        return self._chunks[chunk][offset]

    def rotation(self, t: float) -> np.ndarray:
        """``R = Exp(n_k)`` held over ``[k period, (k + 1) period)``."""
        k = int(np.floor(t / self.period + 1e-9))
        return quat.to_rotation_matrix(quat.exp_map(self.sample(k)))

    def apply(self, t: float, X_WE: RigidTransform) -> RigidTransform:
        """The measured pose: ``Exp(n_k) R_WE``, the same position."""
        return RigidTransform(RotationMatrix(self.rotation(t) @ X_WE.rotation().matrix()),
                              X_WE.translation())


class OrientationNoise(LeafSystem):
    """Rotation noise of rms angle ``sigma`` (rad), redrawn every ``period`` s (module docstring)."""

    def __init__(self, sigma: float, period: float, seed: int = 0):
        LeafSystem.__init__(self)
        self._noise = NoiseSequence(sigma, period, seed)
        self._X_WE = self.DeclareAbstractInputPort("X_WE", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractOutputPort(
            "X_WE_measured", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, out: out.set_value(self._noise.apply(c.get_time(), self._X_WE.Eval(c))),
            prerequisites_of_calc={self._X_WE.ticket(), self.time_ticket()},
        )

    def sample(self, k: int) -> np.ndarray:
        """The rotation-vector noise n_k (rad) of sample index k."""
        return self._noise.sample(k)
