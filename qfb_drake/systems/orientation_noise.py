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

from qfb_drake import quaternion as quat

_CHUNK = 4096


class OrientationNoise(LeafSystem):
    """Rotation noise of rms angle ``sigma`` (rad), redrawn every ``period`` s (module docstring)."""

    def __init__(self, sigma: float, period: float, seed: int = 0):
        LeafSystem.__init__(self)
        if not (np.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"orientation noise rms must be >= 0; got {sigma}")
        if not (np.isfinite(period) and period > 0.0):
            raise ValueError(f"orientation noise period must be > 0; got {period}")
        self._sigma, self._period, self._seed = float(sigma), float(period), int(seed)
        self._chunks: dict[int, np.ndarray] = {}  # a memo of a pure function of (seed, chunk)
        self._X_WE = self.DeclareAbstractInputPort("X_WE", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractOutputPort(
            "X_WE_measured", lambda: AbstractValue.Make(RigidTransform()), self._calc,
            prerequisites_of_calc={self._X_WE.ticket(), self.time_ticket()},
        )

    def sample(self, k: int) -> np.ndarray:
        """The rotation-vector noise n_k (rad) of sample index k."""
        chunk, offset = divmod(int(k), _CHUNK)
        if chunk not in self._chunks:
            rng = np.random.default_rng([self._seed, chunk])
            self._chunks[chunk] = rng.normal(scale=self._sigma / np.sqrt(3.0), size=(_CHUNK, 3))
        return self._chunks[chunk][offset]

    def _calc(self, context, out) -> None:
        X_WE = self._X_WE.Eval(context)
        k = int(np.floor(context.get_time() / self._period + 1e-9))
        R_noise = quat.to_rotation_matrix(quat.exp_map(self.sample(k)))
        out.set_value(RigidTransform(RotationMatrix(R_noise @ X_WE.rotation().matrix()),
                                     X_WE.translation()))
