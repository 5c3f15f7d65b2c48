"""Telemetry: which signals are logged, under which column names, and what is derived from them.

One Multiplexer gathers the logged output ports into one VectorLogSink, so the column layout is
defined once, here. :func:`derived_columns` adds what is computed from the raw log: ‖δq‖, the
roll/pitch/yaw of the error rotation, the scalar K0_used and eq. 37's V.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.primitives import Multiplexer, VectorLogSink

from qfb_drake.core import quaternion as quat
from qfb_drake.core.choices import Law
from qfb_drake.core.inverse import TELEMETRY
from qfb_drake.core.limits import LIMIT_TELEMETRY
from qfb_drake.systems.quaternion_error import ERROR_TELEMETRY

XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")


@dataclass
class Signal:
    """A logged output port and the column names of its entries."""

    port: object
    columns: tuple[str, ...]


def named(prefix: str, suffixes) -> tuple[str, ...]:
    """Column names ``prefix_suffix`` for each suffix."""
    return tuple(f"{prefix}_{s}" for s in suffixes)


def signal(port, columns) -> Signal:
    """A Signal; ``columns`` is one name (size-1 port) or one name per entry."""
    columns = (columns,) if isinstance(columns, str) else tuple(columns)
    if len(columns) != port.size():
        raise ValueError(f"{len(columns)} column names for a port of size {port.size()}: {columns}")
    return Signal(port, columns)


def add_logger(builder, signals: list[Signal], period: float):
    """Connect ``signals`` through one Multiplexer into a VectorLogSink publishing every ``period``.

    Returns ``(logger, column_names)``.
    """
    mux = builder.AddSystem(Multiplexer([s.port.size() for s in signals]))
    mux.set_name("telemetry_mux")
    for i, s in enumerate(signals):
        builder.Connect(s.port, mux.get_input_port(i))
    logger = builder.AddSystem(VectorLogSink(mux.get_output_port().size(), period))
    logger.set_name("telemetry_logger")
    builder.Connect(mux.get_output_port(), logger.get_input_port())
    columns = tuple(c for s in signals for c in s.columns)
    return logger, columns


#: The columns of the error's ``error_telemetry`` port, read off its layout
#: (:data:`qfb_drake.systems.quaternion_error.ERROR_TELEMETRY`): a scalar keeps its name, a
#: 3-vector gets _x, _y, _z, the measured quaternion is logged as q_WE_w … q_WE_z.
ERROR_COLUMNS = tuple(
    column for name, size in ERROR_TELEMETRY
    for column in ((name,) if size == 1 else named(name, XYZ) if size == 3 else named("q_WE", WXYZ)))


def run_signals(error, law, kinematics, trajectory, q_WD_source, state_port, state_columns,
                needs_velocity: bool, limit_port=None) -> list[Signal]:
    """The signals a run logs (column names in :data:`ERROR_COLUMNS` and below): the error's
    ``error_telemetry``, q_WD, e_p, the K0 applied, the inverse's telemetry, p_WE, the desired
    twist, the joint (or free-hand) state, the measured twist when the law reads it, and the
    law's ``limit_telemetry`` (:data:`qfb_drake.core.limits.LIMIT_TELEMETRY`) when it keeps limits."""
    twist = lambda frame: named(f"w_W{frame}_W", XYZ) + named(f"v_W{frame}_W", XYZ)  # noqa: E731
    signals = [
        signal(error.GetOutputPort("error_telemetry"), ERROR_COLUMNS),
        signal(q_WD_source, named("q_WD", WXYZ)),
        signal(law.GetOutputPort("e_p_W"), named("e_p", XYZ)),
        signal(law.GetOutputPort("K0_used"), named("K0", range(9))),
        signal(law.GetOutputPort("inverse_telemetry"), TELEMETRY),
        signal(kinematics.GetOutputPort("p_WE_W"), named("p_WE", XYZ)),
        signal(trajectory.GetOutputPort("V_WE_desired"), twist("D")),
        signal(state_port, state_columns),
    ]
    if needs_velocity:
        signals.append(signal(kinematics.GetOutputPort("V_WE_W"), twist("E")))
    if limit_port is not None:
        signals.append(signal(limit_port, LIMIT_TELEMETRY))
    return signals


def largest_gain(K0) -> np.ndarray:
    """λ_max of the symmetric part of 3×3 gains given by their row-major entries (..., 9): the
    ``K0_used`` column (the gain itself for the paper's isotropic gains)."""
    K = np.asarray(K0, dtype=float)
    K = K.reshape(*K.shape[:-1], 3, 3)
    return np.linalg.eigvalsh(0.5 * (K + np.swapaxes(K, -1, -2)))[..., -1]


def derived_columns(columns: dict[str, np.ndarray], config) -> dict[str, np.ndarray]:
    """Columns computed from the raw log of a run of ``config`` (all in W; angles in rad).

    * ``dq_norm`` = ‖δq‖; ``roll_err, pitch_err, yaw_err``: roll/pitch/yaw of the error
      rotation expressed in W, ``R_WE R_WDᵀ`` (a yaw error is about the world vertical);
    * ``K0_used``: the largest eigenvalue of the 3×3 gain applied to e0 (= the gain itself for
      the isotropic gains of the paper);
    * ``V_eq37`` (acceleration law): eq. 37's Lyapunov function ``k0 V + ½‖ω − ω_d‖²`` with
      V of eq. 25 and the configured k0. Along the error dynamics of eq. 34,
      ``Δω̇ = −Kω Δω − K0 e0``, with ``V̇ = δqᵀ Δω`` (eq. 26),
      ``d/dt V_eq37 = −Δωᵀ Kω Δω + Δωᵀ (k0 δq − K0 e0)``, which is ``−Δωᵀ Kω Δω ≤ 0`` when
      K0 e0 = k0 δq: eq. 40 (K0 = k0 I, e0 = δq) and eq. 44 (K0 = k0 (2δη)⁻¹ I, e0 = 2δη δq)
      while |δη| ≥ δη_min. Weighting V by 1 instead of k0 leaves ``(1 − k0) Δωᵀ δq``, which
      takes either sign.
    """
    n = len(columns["t"])
    q_WE = np.stack([columns[f"q_WE_{c}"] for c in WXYZ], axis=1)
    q_WD = np.stack([columns[f"q_WD_{c}"] for c in WXYZ], axis=1)
    rpy = np.empty((n, 3))
    for k in range(n):
        R_err_W = quat.to_rotation_matrix(q_WE[k]) @ quat.to_rotation_matrix(q_WD[k]).T
        rpy[k] = quat.roll_pitch_yaw(R_err_W)
    dq = np.stack([columns[f"dq_W_{c}"] for c in XYZ], axis=1)
    K0 = np.stack([columns[f"K0_{i}"] for i in range(9)], axis=1)
    derived = {
        "dq_norm": np.linalg.norm(dq, axis=1),
        "roll_err": rpy[:, 0],
        "pitch_err": rpy[:, 1],
        "yaw_err": rpy[:, 2],
        "K0_used": largest_gain(K0),
    }
    if config.law == Law.ACCELERATION:  # the measured twist is logged: the law reads it
        k0 = float(np.ravel(config.resolved_K0())[0])  # a scalar for this law (config.validate)
        w = np.stack([columns[f"w_WE_W_{c}"] for c in XYZ], axis=1)
        w_d = np.stack([columns[f"w_WD_W_{c}"] for c in XYZ], axis=1)
        derived["V_eq37"] = k0 * columns["V"] + 0.5 * np.sum((w - w_d) ** 2, axis=1)
    return derived
