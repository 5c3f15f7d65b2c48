r"""SweepSpec: a base SimulationConfig and the fields that vary, read from YAML.

A spec file::

    name: monte_carlo
    seed: 0
    draws: 1000               # random draws per case (runs = cases × draws)
    base:                     # any SimulationConfig fields (qfb_drake.run.config)
      arm: free_hand
      duration: 30.0
      control_period: 0.01
    cases:                    # optional: explicit field sets, one case each
      - {law: rate, K0: 1.0}
      - {law: acceleration, Kw: 3.0}
    grid:                     # optional: every combination of these values (× the cases)
      feedback: [quaternion, euler]
      sign_policy: [continuous, shortest, hybrid]
    random:                   # optional: drawn anew for every draw
      initial_error: uniform_so3                # offset_axis, offset_angle_deg, flip_desired_quaternion
      K0: {log_uniform: [0.1, 10.0]}
      hysteresis: {uniform: [0.05, 0.5]}
      noise_seed: {integers: [0, 1000]}         # lo ≤ n < hi
      Kp: {choice: [0.5, 1.0, 2.0]}
    tolerance_deg: 1.0        # "converged": error angle below this at T
    executor: auto            # auto | diagram | batch (qfb_drake.sweep.execute)
    chunk: 0                  # runs per task; 0: 1 for the diagram, 200 for the batch stepper

Fields are SimulationConfig names; nested ones are dotted (``circle.radius``). A case is one
point of ``cases × grid`` (``grid`` alone, or ``cases`` alone, or a single case when neither is
given; ``cases: []`` is refused). A spec holds at most :data:`MAX_VALUES` values once its YAML
aliases are expanded. Run ``index`` is ``draw × n_cases + case``, and everything about a run is a pure function
of ``(seed, index)``: the case by ``index mod n_cases``, the random values by the draw
``index div n_cases`` — the same draw for every case (common random numbers: the cases are
compared on the same initial errors). So results do not depend on the order, the number of
workers or interruptions, and raising ``draws`` only appends runs.

The random draw of field ``name`` for draw j uses ``numpy.random.default_rng([seed, j,
crc32(name)])``; ``initial_error`` uses ``default_rng([seed, j])`` and
:func:`uniform_initial_error` (the Monte Carlo's draws since its first version).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qfb_drake.run import config as cfg
from qfb_drake.run.yaml_input import read_yaml_file

EXECUTORS = ("auto", "diagram", "batch")
DISTRIBUTIONS = ("uniform", "log_uniform", "integers", "choice")
INITIAL_ERROR = "initial_error"
INITIAL_ERROR_COLUMNS = ("axis_x", "axis_y", "axis_z", "angle_deg", "opposite")
_KEYS = ("name", "seed", "draws", "base", "cases", "grid", "random", "tolerance_deg", "executor", "chunk")


def uniform_initial_error(seed: int, draw: int) -> tuple[np.ndarray, float, bool]:
    """Draw ``draw``: (axis, angle in [0, 180] deg, desired in the opposite hemisphere?).

    Uniform on the unit quaternions S³ (a normalised 4-D Gaussian), which is uniform on SO(3)
    *and* on the two hemispheres: for half of the draws the desired quaternion starts in the
    hemisphere opposite to the measured one (δη(0) < 0), which the CONTINUOUS policy must cope
    with.
    """
    q = np.random.default_rng([seed, draw]).normal(size=4)
    q /= np.linalg.norm(q)
    opposite = bool(q[0] < 0.0)
    if opposite:
        q = -q
    angle = 2.0 * np.arccos(min(q[0], 1.0))
    axis = q[1:] if np.linalg.norm(q[1:]) > 0 else np.array([0.0, 0.0, 1.0])
    return axis / np.linalg.norm(axis), float(np.degrees(angle)), opposite


def _fail(message: str):
    raise ValueError(f"sweep spec: {message}")


#: The most values a spec may hold once its YAML aliases are expanded, the deepest nesting, and
#: the most cases (cases × grid, each kept as a mapping).
MAX_VALUES, MAX_DEPTH, MAX_CASES = 1_000_000, 64, 100_000
#: The most runs (cases × draws): 1e7 runs are ~2 days at 50 runs/s and a store of a few GB.
MAX_RUNS = 10_000_000


def _check_size(data) -> None:
    """Refuse a spec that is too large once expanded (a chain of YAML aliases, each repeating
    the one before, is small as text and exponential as data: the hash would never finish), too
    deeply nested, or that contains itself (an alias inside its own anchor)."""
    count = 0
    path: set[int] = set()

    def visit(node, depth: int) -> None:
        nonlocal count
        count += 1
        if count > MAX_VALUES:
            _fail(f"more than {MAX_VALUES:,} values once its YAML aliases are expanded")
        if not isinstance(node, (dict, list)):
            return
        if depth > MAX_DEPTH:
            _fail(f"nested deeper than {MAX_DEPTH} levels")
        if id(node) in path:
            _fail("contains itself (a YAML alias inside its own anchor)")
        path.add(id(node))
        for child in (node.values() if isinstance(node, dict) else node):
            visit(child, depth + 1)
        path.discard(id(node))

    visit(data, 0)


def _set_field(data: dict, name: str, value) -> None:
    """``data[name] = value`` for a dotted ``name`` (nested mappings are created)."""
    *parents, last = name.split(".")
    for p in parents:
        data = data.setdefault(p, {})
        if not isinstance(data, dict):
            _fail(f"field '{name}': '{p}' is not a mapping")
    data[last] = value


def column_name(field_name: str) -> str:
    """The store column of a varied field (dots become double underscores)."""
    return field_name.replace(".", "__")


@dataclass(frozen=True)
class Distribution:
    """One random field: ``kind`` of DISTRIBUTIONS with its ``args``."""

    name: str
    kind: str
    args: tuple

    def draw(self, seed: int, draw: int):
        rng = np.random.default_rng([seed, draw, zlib.crc32(self.name.encode())])
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "log_uniform":
            return float(math.exp(rng.uniform(math.log(self.args[0]), math.log(self.args[1]))))
        if self.kind == "integers":
            return int(rng.integers(self.args[0], self.args[1]))
        return self.args[int(rng.integers(len(self.args)))]  # choice

    def extremes(self) -> list:
        """Values that bound what the distribution can produce (checked up front)."""
        if self.kind == "choice":
            return list(self.args)
        if self.kind == "integers":
            return [self.args[0], self.args[1] - 1]
        return [self.args[0], self.args[1]]


def _distribution(name: str, value) -> Distribution:
    where = f"random field '{name}'"
    if not isinstance(value, dict) or len(value) != 1:
        _fail(f"{where} must be one of {{{', '.join(k + ': [...]' for k in DISTRIBUTIONS)}}}; got {value!r}")
    (kind, args), = value.items()
    if kind not in DISTRIBUTIONS:
        _fail(f"{where}: unknown distribution '{kind}'; known: {', '.join(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        _fail(f"{where}: {kind} takes a list; got {args!r}")
    if kind == "choice":
        return Distribution(name, kind, tuple(args))
    if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args):
        _fail(f"{where}: {kind} takes [low, high] numbers; got {args!r}")
    lo, hi = args
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        _fail(f"{where}: {kind} needs finite low < high; got {args!r}")
    if kind == "log_uniform" and lo <= 0.0:
        _fail(f"{where}: log_uniform needs low > 0; got {args!r}")
    if kind == "integers" and not all(isinstance(a, int) for a in args):
        _fail(f"{where}: integers takes integer bounds; got {args!r}")
    return Distribution(name, kind, (lo, hi))


@dataclass
class SweepSpec:
    """A parsed, checked sweep (module docstring). Build with :func:`load` or :func:`from_dict`."""

    name: str
    seed: int
    draws: int
    base: dict
    cases: list  # one dict of field overrides per case (cases × grid, expanded)
    varied: tuple  # the field names that the cases set, in order
    random: tuple  # Distribution per random field (initial_error excluded)
    initial_error: bool
    tolerance_deg: float = 1.0
    executor: str = "auto"
    chunk: int = 0
    source: dict = field(default_factory=dict)  # the mapping the spec came from

    @property
    def n_cases(self) -> int:
        return len(self.cases)

    @property
    def n_runs(self) -> int:
        return self.n_cases * self.draws

    def canonical(self) -> dict:
        """The spec without ``draws`` (which may grow) and ``chunk`` (which does not change the
        numbers), as plain data: what the store's hash covers. (The executor is covered: the
        diagram and the batch stepper agree to ~1e-12, not to the bit.)"""
        data = {k: v for k, v in self.source.items() if k not in ("draws", "chunk")}
        data.setdefault("tolerance_deg", 1.0)
        if "grid" in data:  # its order numbers the cases: keep it through the key sorting
            data["grid"] = [[k, v] for k, v in (data["grid"] or {}).items()]
        return data

    def digest(self) -> str:
        """SHA-256 of the canonical spec as sorted, compact JSON."""
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()

    def locate(self, index: int) -> tuple[int, int]:
        """``(case, draw)`` of run ``index``."""
        if not 0 <= index < self.n_runs:
            raise ValueError(f"run index {index} outside 0..{self.n_runs - 1}")
        return index % self.n_cases, index // self.n_cases

    def varied_values(self, index: int) -> dict:
        """The values run ``index`` varies, by store column (the initial error as its axis,
        angle and hemisphere)."""
        case, draw = self.locate(index)
        values = {column_name(k): self.cases[case][k] for k in self.varied}
        if self.initial_error:
            axis, angle, opposite = uniform_initial_error(self.seed, draw)
            values.update(axis_x=float(axis[0]), axis_y=float(axis[1]), axis_z=float(axis[2]),
                          angle_deg=angle, opposite=opposite)
        for d in self.random:
            values[column_name(d.name)] = d.draw(self.seed, draw)
        return values

    def config_data(self, index: int) -> dict:
        """The SimulationConfig mapping of run ``index`` (base, then the case, then the draws)."""
        case, draw = self.locate(index)
        data = copy.deepcopy(self.base)
        for k, v in self.cases[case].items():
            _set_field(data, k, copy.deepcopy(v))
        if self.initial_error:
            axis, angle, opposite = uniform_initial_error(self.seed, draw)
            data.update(offset_axis=[float(a) for a in axis], offset_angle_deg=angle,
                        flip_desired_quaternion=opposite)
        for d in self.random:
            _set_field(data, d.name, d.draw(self.seed, draw))
        return data

    def config(self, index: int) -> cfg.SimulationConfig:
        """The validated SimulationConfig of run ``index``."""
        return cfg.from_dict(self.config_data(index))

    def case_label(self, case: int) -> str:
        """``law=rate, feedback=euler`` for a case (its varied fields)."""
        return ", ".join(f"{k}={_short(self.cases[case][k])}" for k in self.varied) or "all runs"


def _short(value) -> str:
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


def _cases_and_grid(data: dict) -> tuple[list, dict]:
    """The spec's ``cases`` (one empty case when left out; ``[]`` refused) and ``grid``, checked,
    with at most :data:`MAX_CASES` points in their product."""
    cases = data.get("cases")
    if cases is None:
        cases = [{}]
    if not isinstance(cases, list) or not all(isinstance(c, dict) for c in cases):
        _fail(f"'cases' must be a list of mappings of fields; got {cases!r}")
    if not cases:
        _fail("'cases' is empty: list at least one case, or leave 'cases' out for a single case")
    grid = data.get("grid") or {}
    if not isinstance(grid, dict):
        _fail(f"'grid' must map fields to lists of values; got {grid!r}")
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            _fail(f"grid field '{k}' must have a non-empty list of values; got {values!r}")
    n_cases = len(cases) * math.prod(len(v) for v in grid.values())
    if n_cases > MAX_CASES:
        _fail(f"{n_cases:,} cases (cases × grid) is more than {MAX_CASES:,}; draw the field at "
              "random instead, or split the sweep")
    return cases, grid


def _expand(cases: list, grid: dict, base: dict) -> tuple[list, tuple]:
    """The points of ``cases × grid`` (each with every varied field, in column order) and the
    varied field names."""
    case_fields = list(dict.fromkeys(k for c in cases for k in c))
    varied = tuple(case_fields + [k for k in grid if k not in case_fields])
    expanded = []
    for c, values in itertools.product(cases, itertools.product(*grid.values())):
        point = {**c, **dict(zip(grid, values))}
        expanded.append({k: point[k] for k in varied if k in point})  # in column order
    for point in expanded:  # a field some cases set and others do not: the base's value
        for k in varied:
            if k not in point:
                point[k] = _base_value(base, k)
    return expanded, varied


def from_dict(data: dict, progress=None) -> SweepSpec:
    """A checked SweepSpec from plain data (ValueError naming the key on bad input).
    ``progress(done, total)``: called every :data:`PROGRESS_SECONDS` while the configurations
    are checked (a large grid takes minutes: ~4 ms a configuration)."""
    if not isinstance(data, dict):
        _fail(f"must be a mapping; got {type(data).__name__}")
    _check_size(data)
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        _fail(f"unknown key(s) {', '.join(unknown)}; known: {', '.join(_KEYS)}")
    data = copy.deepcopy(data)
    name = data.get("name", "sweep")
    if not isinstance(name, str) or not name:
        _fail(f"'name' must be a non-empty string; got {name!r}")
    seed, draws, chunk = data.get("seed", 0), data.get("draws", 1), data.get("chunk", 0)
    for key, value, low in (("seed", seed, 0), ("draws", draws, 1), ("chunk", chunk, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            _fail(f"'{key}' must be an integer >= {low}; got {value!r}")
    base = data.get("base", {}) or {}
    if not isinstance(base, dict):
        _fail(f"'base' must be a mapping of SimulationConfig fields; got {base!r}")
    cases, grid = _cases_and_grid(data)
    random = data.get("random") or {}
    if not isinstance(random, dict):
        _fail(f"'random' must map fields to distributions; got {random!r}")
    initial_error = False
    distributions = []
    for k, v in random.items():
        if k == INITIAL_ERROR:
            if v != "uniform_so3":
                _fail(f"random field 'initial_error' takes 'uniform_so3'; got {v!r}")
            initial_error = True
        else:
            distributions.append(_distribution(k, v))
    expanded, varied = _expand(cases, grid, base)
    overlap = {d.name for d in distributions} & set(varied)
    if initial_error:
        overlap |= {"offset_axis", "offset_angle_deg", "flip_desired_quaternion"} & (set(varied) | {d.name for d in distributions})
    if overlap:
        _fail(f"field(s) {', '.join(sorted(overlap))} both in the cases/grid and drawn at random")
    tolerance = data.get("tolerance_deg", 1.0)
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not 0.0 < tolerance < 180.0:
        _fail(f"'tolerance_deg' must be a number in (0, 180); got {tolerance!r}")
    executor = data.get("executor", "auto")
    if executor not in EXECUTORS:
        _fail(f"'executor' must be one of {', '.join(EXECUTORS)}; got {executor!r}")
    spec = SweepSpec(name=name, seed=seed, draws=draws, base=base, cases=expanded, varied=varied,
                     random=tuple(distributions), initial_error=initial_error,
                     tolerance_deg=float(tolerance), executor=executor, chunk=chunk, source=data)
    if spec.n_runs > MAX_RUNS:
        _fail(f"{spec.n_cases} case(s) × {draws} draws = {spec.n_runs:,} runs; the limit is "
              f"{MAX_RUNS:,} (qfb_drake.sweep.spec.MAX_RUNS)")
    _check_configs(spec, progress)
    return spec


def _base_value(base: dict, name: str):
    """Field ``name`` (dotted) of the base, else of SimulationConfig's defaults."""
    for data in (base, cfg.to_dict(cfg.SimulationConfig())):
        for part in name.split("."):
            if not isinstance(data, dict) or part not in data:
                break
            data = data[part]
        else:
            return copy.deepcopy(data)
    _fail(f"unknown config field '{name}'")


#: Seconds between two ``progress`` calls of :func:`from_dict`'s checks.
PROGRESS_SECONDS = 2.0


def _check_configs(spec: SweepSpec, progress=None) -> None:
    """Every case, with each random field at its extremes, must be a valid SimulationConfig."""
    total = spec.n_cases * (1 + sum(len(d.extremes()) for d in spec.random))
    done, last, reported = 0, time.monotonic(), False
    for case in range(spec.n_cases):
        data = spec.config_data(case)  # draw 0 of the case
        trials = [data]
        for d in spec.random:
            for value in d.extremes():
                trial = copy.deepcopy(data)
                _set_field(trial, d.name, value)
                trials.append(trial)
        for trial in trials:
            try:
                cfg.from_dict(trial)
            except ValueError as e:
                _fail(f"case {case} ({spec.case_label(case)}): {e}")
            done += 1
            now = time.monotonic()  # reported every PROGRESS_SECONDS, and at the end if it was
            if progress is not None and (now - last >= PROGRESS_SECONDS or (reported and done == total)):
                progress(done, total)
                last, reported = now, True


def load(path, progress=None, draws: int | None = None) -> SweepSpec:
    """A checked SweepSpec from a YAML file, read with the size, alias and duplicate-key limits
    of run configurations (:mod:`qfb_drake.run.yaml_input`); ``draws`` replaces the file's
    (checked once, with it); ``progress`` as for :func:`from_dict`."""
    data = read_yaml_file(path, f"sweep spec {Path(path)}")
    if draws is not None and isinstance(data, dict):
        data["draws"] = draws
    return from_dict(data, progress)


def with_changes(spec: SweepSpec, **changes) -> SweepSpec:
    """The spec with top-level keys replaced (``draws=3``) or base fields set (``base={...}``
    is merged into the base)."""
    data = copy.deepcopy(spec.source)
    base = changes.pop("base", None)
    if base:
        data["base"] = {**(data.get("base") or {}), **base}
    data.update(changes)
    return from_dict(data)
