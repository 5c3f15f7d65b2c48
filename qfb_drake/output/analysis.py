r"""Measurements on logged runs, shared by the 180°, unwinding, noise and Lyapunov experiments.

Post-processing of a :class:`~qfb_drake.run.simulate.SimulationResult` (or of plain arrays), the
fixed-axis reference solutions the experiments compare with, and the experiments' table and
npz writers (:func:`write_table`, :func:`read_table`, :func:`save_runs`).

Fixed-axis references (constant desired orientation, ω_d = 0, K0 = k I). The three feedback
forms give a command parallel to the error axis r_W, so r_W stays fixed and only the error angle φ
changes, with ``φ̇ = r_W · ω`` (:mod:`qfb_drake.core.closed_form`):

* resolved rate (eq. 22): ``φ̇ = −k sin(φ/2)`` for e0 = δq (eq. 28) and ``φ̇ = −k sin φ`` for
  e0 = 2 δη δq (eq. 30). Separating variables, the time to go from φ1 to φ2 is
  ``(2/k) ln(tan(φ1/4) / tan(φ2/4))`` and ``(1/k) ln(tan(φ1/2) / tan(φ2/2))``
  (:func:`qfb_drake.core.closed_form.travel_time`). The δq form holds on the whole of (0, 2π), so it also gives
  the unwinding run (φ0 > π, δη < 0); the Euler form is singular at φ = π (an equilibrium).
* resolved acceleration (eq. 36): ``φ̈ = −Kω φ̇ − K0 |e0|``, with ``K0 |e0| = k0 sin(φ/2)``
  for eq. 40, and ``k0 (2 δη)⁻¹ sin φ`` for eq. 44, which with the bound ``|δη| ≥ δη_min`` of
  :func:`qfb_drake.core.formulas.k0_used` is ``k0 sin(φ/2) min(1, |δη|/δη_min)``
  (:func:`acceleration_law_angle`, integrated by RK4).
* the log form e0 = φ r: ``φ̇ = −k φ`` and ``φ̈ = −Kω φ̇ − k0 φ``, both linear, in closed form
  (:func:`qfb_drake.core.closed_form.error_angle`, :func:`~qfb_drake.core.closed_form.acceleration_log_angle`).

Lyapunov rates. :func:`lyapunov_rates` evaluates, on the logged samples, the paper's
expressions for V̇: eqs. 29 and 32 (resolved rate, V of eq. 25) and eqs. 38 and 41 (resolved
acceleration, V of eq. 37); :func:`central_difference` gives V̇ from the logged V, and
:func:`derivative_tolerance` bounds their difference (its docstring derives the bound).
"""

from __future__ import annotations

import math

import numpy as np

from qfb_drake.core import quaternion as quat
from qfb_drake.core import formulas
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.core.closed_form import acceleration_log_angle, rate_function
from qfb_drake.core.gains import gain_matrix

EPS = np.finfo(float).eps


# ----------------------------------------------------------------------------- rotation travelled


def quaternion_columns(result, prefix: str = "q_WE") -> np.ndarray:
    """The logged quaternion ``prefix_w, _x, _y, _z`` as an (N, 4) array."""
    return np.stack([result[f"{prefix}_{c}"] for c in "wxyz"], axis=1)


def rotation_steps(q: np.ndarray) -> np.ndarray:
    """Angle of the rotation between consecutive unit quaternions, ``2 acos(|q_k · q_{k+1}|)``.

    Computed as ``2 atan2(‖vec(q_k* ⊗ q_{k+1})‖, |q_k · q_{k+1}|)``, the same number but exact
    for small steps, where acos of a number near 1 loses half the digits. The ``|·|`` makes the
    result independent of the sign of each sample (q ≡ −q): it is the physical rotation.
    """
    q = np.asarray(q, dtype=float)
    a, b = q[:-1], q[1:]
    dot = np.abs(np.sum(a * b, axis=1))
    # vec(a* ⊗ b) = a_w b_v − b_w a_v − a_v × b_v
    vec = a[:, :1] * b[:, 1:] - b[:, :1] * a[:, 1:] - np.cross(a[:, 1:], b[:, 1:])
    return 2.0 * np.arctan2(np.linalg.norm(vec, axis=1), dot)


def total_rotation(q: np.ndarray) -> float:
    """Total rotation angle (rad) travelled along sampled orientations: Σ :func:`rotation_steps`.

    The samples must be dense enough that the hand turns less than π between two of them
    (otherwise the short way is counted); a log period ≤ 0.01 s is ample for the gains used here.
    """
    return float(np.sum(rotation_steps(q)))


def shortest_angle(q_WD: np.ndarray, q_WE: np.ndarray) -> np.ndarray:
    """Physical error angle in [0, π] between rows of q_WD and q_WE (sign of either ignored)."""
    q_WD, q_WE = np.atleast_2d(q_WD), np.atleast_2d(q_WE)
    deta, x, y, z = quat.relative_floats(tuple(q_WD.T), tuple(q_WE.T))  # eq. 13, per row
    return quat.error_angle(np.abs(deta), (x, y, z))


def true_hand_quaternions(result) -> np.ndarray:
    """q_WE from the logged joint positions through the arm's kinematics (no measurement noise).

    With ``orientation_noise_deg > 0`` the logged ``q_WE`` is the *measured* (noisy) hand
    orientation; this recomputes the true one from ``q_<joint>`` with a MultibodyPlant of the
    same arm. Returns an (N, 4) array with w ≥ 0.
    """
    from pydrake.multibody.plant import MultibodyPlant

    from qfb_drake.robot.arms import load_arm, resolve_arm

    config = result.config
    arm = resolve_arm(config.arm)
    plant = MultibodyPlant(0.0)
    loaded = load_arm(plant, arm.url, config)  # the run's cut: same joints, same EE frame
    plant.Finalize()
    model = loaded.model
    frame = plant.GetFrameByName(loaded.ee_frame, model)
    context = plant.CreateDefaultContext()
    starts = [plant.GetJointByName(n, model).position_start() for n in result.joint_names]
    positions = result.joint_positions()
    q = plant.GetPositions(context).copy()
    out = np.empty((len(positions), 4))
    for k, row in enumerate(positions):
        q[starts] = row
        plant.SetPositions(context, q)
        R = plant.CalcRelativeTransform(context, plant.world_frame(), frame).rotation().matrix()
        out[k] = quat.from_rotation_matrix(R)
    return out


# ----------------------------------------------------------------------------- times


def first_time_below(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """First time x(t) ≤ level, linearly interpolated between samples; ``inf`` if never."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    below = np.flatnonzero(x <= level)
    if below.size == 0:
        return float("inf")
    k = below[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * (x[k - 1] - level) / (x[k - 1] - x[k]))


def settled_time(t: np.ndarray, ok: np.ndarray) -> float:
    """The first logged time from which ``ok`` holds to the end of the log: the sample after
    the last one where it fails, ``t[0]`` if it never fails, NaN if it fails at the last sample
    (not settled). On samples, no interpolation (:func:`time_to_leave` interpolates)."""
    ok = np.asarray(ok, dtype=bool)
    if not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1]) if len(bad) else float(t[0])


def time_to_leave(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """Time after which x(t) stays ≤ level for the rest of the log (the last exit from
    ``x > level``), linearly interpolated; ``t[0]`` if x never exceeds it, ``inf`` if the log
    ends above it."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    above = np.flatnonzero(x > level)
    if above.size == 0:
        return float(t[0])
    k = above[-1]
    if k == len(x) - 1:
        return float("inf")
    return float(t[k] + (t[k + 1] - t[k]) * (x[k] - level) / (x[k] - x[k + 1]))


# ----------------------------------------------------------------------------- references


def acceleration_feedback_magnitude(phi, k0: float, form: FeedbackForm, deta_min: float,
                                    sin=np.sin, cos=np.cos):
    """``|K0 e0|`` of eq. 36 for an error angle φ ∈ [0, π] (module docstring): eq. 40/44's gain
    (:func:`qfb_drake.core.formulas.k0_used`) times ‖e0‖ (:func:`qfb_drake.core.closed_form.rate_function`).
    ``sin``, ``cos``: ``math``'s for a float."""
    form = FeedbackForm(form)
    if sin is np.sin:
        phi = np.asarray(phi, dtype=float)
    return formulas.k0_used(form, k0, cos(0.5 * phi), deta_min) * rate_function(phi, form, sin)


def acceleration_law_angle(t, phi0: float, k0: float, Kw: float, form: FeedbackForm,
                           deta_min: float = 1e-3, step: float = 1e-3) -> np.ndarray:
    """φ(t) of the fixed-axis resolved-acceleration law from rest (φ̇(0) = 0).

    ``φ̈ = −Kω φ̇ − |K0 e0|(φ)`` (module docstring). The log form's is linear and solved in closed
    form (:func:`qfb_drake.core.closed_form.acceleration_log_angle`); the others by RK4 with
    ``step``, a global error O(step⁴) ≈ 1e-12 here, φ at the times ``t`` by linear
    interpolation of the steps.
    """
    t = np.asarray(t, dtype=float)
    form = FeedbackForm(form)
    if form == FeedbackForm.LOGARITHM:
        return acceleration_log_angle(t, phi0, k0, Kw)
    n = int(np.ceil(t.max() / step)) + 1
    grid = np.arange(n + 1) * step

    def f(x):
        feedback = acceleration_feedback_magnitude(float(x[0]), k0, form, deta_min, math.sin, math.cos)
        return np.array([x[1], -Kw * x[1] - feedback])

    xs = np.empty((n + 1, 2))
    xs[0] = (phi0, 0.0)
    for i in range(n):
        x = xs[i]
        a = f(x)
        b = f(x + 0.5 * step * a)
        c = f(x + 0.5 * step * b)
        d = f(x + step * c)
        xs[i + 1] = x + step / 6.0 * (a + 2 * b + 2 * c + d)
    return np.interp(t, grid, xs[:, 0])


# ----------------------------------------------------------------------------- Lyapunov rates


def central_difference(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(y[k+1] − y[k−1]) / (t[k+1] − t[k−1])`` at the interior samples k = 1 … N−2."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    return (y[2:] - y[:-2]) / (t[2:] - t[:-2])


def lyapunov_rates(result) -> dict[str, np.ndarray]:
    """The paper's V̇ on every logged sample, for the run's law and feedback form.

    Resolved rate (V of eq. 25, logged as ``V``):
    ``eq29 = −δqᵀ K0 δq`` (e0 = δq), ``eq32 = −2 δη δqᵀ K0 δq`` (e0 = 2 δη δq).
    Resolved acceleration (V of eq. 37, logged as ``V_eq37``), Δω = ω − ω_d:
    ``eq38 = −Δωᵀ Kω Δω + Δωᵀ (k0 δq − K0 e0)`` (always), ``eq41 = −Δωᵀ Kω Δω`` (when
    K0 e0 = k0 δq, i.e. eq. 40, or eq. 44 while |δη| ≥ δη_min; not for the log form, whose
    Lyapunov function is another, docs/error_forms.md). The log form's rate law gets
    ``eq26 = −δqᵀ K0 e0`` (eq. 26 with e0 = φ r).
    Returns ``{"V": the logged V, name: V̇}`` with the names that apply.
    """
    from qfb_drake.core.choices import Law

    config = result.config
    n = len(result.t)
    dq = result.vectors("dq_W")
    deta = result["deta"]
    K0 = np.stack([result[f"K0_{i}"] for i in range(9)], axis=1).reshape(n, 3, 3)
    K0dq = np.einsum("nij,nj->ni", K0, dq)
    if Law(config.law) is Law.RATE:
        quadratic = np.sum(dq * K0dq, axis=1)
        if FeedbackForm(config.feedback) is FeedbackForm.QUATERNION:
            return {"V": result["V"], "eq29": -quadratic}
        if FeedbackForm(config.feedback) is FeedbackForm.LOGARITHM:  # eq. 26 with e0 = φ r
            K0e0 = np.einsum("nij,nj->ni", K0, result.vectors("e0_W"))
            return {"V": result["V"], "eq26": -np.sum(dq * K0e0, axis=1)}
        return {"V": result["V"], "eq32": -2.0 * deta * quadratic}
    Kw = gain_matrix(config.Kw, "Kw")
    dw = result.vectors("w_WE_W") - result.vectors("w_WD_W")
    damping = -np.einsum("ni,ij,nj->n", dw, Kw, dw)
    e0 = result.vectors("e0_W")
    K0e0 = np.einsum("nij,nj->ni", K0, e0)
    k0 = float(np.ravel(config.resolved_K0())[0])  # V_eq37 = k0 V + ½‖Δω‖²
    rates = {"V": result["V_eq37"], "eq38": damping + np.sum(dw * (k0 * dq - K0e0), axis=1)}
    if FeedbackForm(config.feedback) is not FeedbackForm.LOGARITHM:  # eq. 41 needs K0 e0 = k0 δq
        rates["eq41"] = damping
    return rates


def third_derivative_bound(t: np.ndarray, y: np.ndarray) -> float:
    """max |y'''| estimated from the samples by a third difference on the same grid
    (``(y[k+2] − 2y[k+1] + 2y[k−1] − y[k−2]) / (2h³)``, error O(h²))."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    h = float(np.median(np.diff(t)))
    if len(y) < 5:
        return 0.0
    d3 = (y[4:] - 2 * y[3:-1] + 2 * y[1:-3] - y[:-4]) / (2.0 * h**3)
    return float(np.max(np.abs(d3)))


def derivative_tolerance(t: np.ndarray, V: np.ndarray, integration: float = 0.0) -> dict:
    r"""Bound on ``|central_difference(V) − V̇|`` when V̇ is V's exact derivative along the run.

    With samples of spacing h (the log period) of a V computed from the integrated state:

    * truncation of the central difference: ``h²/6 · max|V'''|`` (Taylor with remainder);
      ``max|V'''|`` is estimated from the same samples (:func:`third_derivative_bound`) and
      taken with a 25 % margin for the O(h²) error of that estimate and for V''' peaking
      between samples;
    * rounding: V is O(1) and is rounded to ~2 eps |V| in each sample, so ≤ 2 eps max|V| / h;
    * integration: the logged states carry the error-controlled integrator's error, which
      enters both the difference quotient and the formula. ``integration`` is that
      contribution as measured by :func:`integration_contribution` (the same run at a 100×
      tighter accuracy); it is doubled here, being an estimate from a single refinement.

    Returns the three terms and their sum ``total``.
    """
    t = np.asarray(t, float)
    h = float(np.median(np.diff(t)))
    truncation = 1.25 * h * h / 6.0 * third_derivative_bound(t, V)
    rounding = 2.0 * EPS * float(np.max(np.abs(V))) / h
    return {"h": h, "truncation": truncation, "rounding": rounding,
            "integration": 2.0 * integration, "total": truncation + rounding + 2.0 * integration}


def _residual(result, formula: str, stride: int = 1):
    """(t, V, predicted V̇, central difference of V − predicted V̇), V̇ at the interior samples."""
    rates = lyapunov_rates(result)
    t = result.t[::stride]
    V = rates["V"][::stride]
    predicted = rates[formula][::stride][1:-1]
    return t, V, predicted, central_difference(t, V) - predicted


def integration_contribution(result, refined, formula: str, stride: int = 1) -> float:
    """The integrator error's share of the V̇ discrepancy of ``result``.

    ``refined`` is the same configuration run at a (much) tighter ``simulator.accuracy``.
    The residual (central difference − formula) of both runs has the same truncation and
    rounding parts, which cancel in the difference; what is left is the integration error of
    ``result`` (that of ``refined`` being much smaller). Returns its maximum over the samples.
    """
    r1 = _residual(result, formula, stride)[3]
    r2 = _residual(refined, formula, stride)[3]
    n = min(len(r1), len(r2))
    return float(np.max(np.abs(r1[:n] - r2[:n])))


def lyapunov_discrepancy(result, formula: str, stride: int = 1, integration: float = 0.0) -> dict:
    """Max over the interior samples of |central difference of V − the paper's V̇ (``formula``)|.

    ``stride`` uses every stride-th sample (spacing stride·h): with the O(h²) truncation
    dominating, the discrepancy grows by ≈ stride². Also returns the bound of
    :func:`derivative_tolerance` for that spacing (``integration`` as measured by
    :func:`integration_contribution`), the time of the maximum and max |V̇|.
    """
    t, V, predicted, residual = _residual(result, formula, stride)
    difference = np.abs(residual)
    k = int(np.argmax(difference))
    return {"max": float(difference[k]), "t_max": float(t[1:-1][k]),
            "max_abs_rate": float(np.max(np.abs(predicted))),
            "bound": derivative_tolerance(t, V, integration)}


# ----------------------------------------------------------------------------- experiment output


def format_value(value, spec: str = ".4g") -> str:
    """A table cell: numbers with ``spec`` (integers whole under a ``g`` spec), ±inf as
    '∞'/'−∞', NaN as '—', others as str."""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)) and spec.endswith("g"):
        return str(int(value))
    if isinstance(value, (int, float, np.integer, np.floating)):
        x = float(value)
        if math.isnan(x):
            return "—"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        return format(x, spec)
    return str(value)


def write_table(rows: list[dict], folder, stem: str, formats: dict | None = None) -> str:
    """Write ``stem.csv`` (full precision) and ``stem.md`` (formatted) into ``folder``.

    The columns are every key of any row, in order of appearance (a row without one leaves
    its cell empty). ``formats`` maps a column to a format spec for the markdown (default
    ``.4g``). Returns the markdown text, which the experiment scripts also print.
    """
    import csv
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    formats = formats or {}
    names = list(dict.fromkeys(name for row in rows for name in row))
    with open(folder / f"{stem}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for row in rows:
        lines.append("| " + " | ".join(format_value(row.get(n, ""), formats.get(n, ".4g")) for n in names) + " |")
    text = "\n".join(lines) + "\n"
    (folder / f"{stem}.md").write_text(text)
    return text


def read_table(path) -> list[dict]:
    """Rows of a CSV written by :func:`write_table`, numbers parsed as float where possible."""
    import csv

    def parse(x: str):
        try:
            return float(x)
        except ValueError:
            return x

    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(f)]


def save_runs(runs: dict, path, columns=("t", "phi", "deta", "V", "K0_used", "switch_count", "h")) -> None:
    """One npz with the chosen columns of several runs, keys ``<run name>/<column>``.

    ``runs`` maps a run name to a SimulationResult; columns a run did not log are skipped.
    Also stores ``<run name>/q_WE`` (N×4) and ``<run name>/completed``.
    """
    from pathlib import Path

    arrays = {}
    for name, result in runs.items():
        for column in columns:
            if column in result.columns:
                arrays[f"{name}/{column}"] = result[column]
        arrays[f"{name}/q_WE"] = quaternion_columns(result)
        arrays[f"{name}/completed"] = np.array(result.completed)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
