"""``qfb pose``: check or search a start pose q0 for an arm and a task, and save it.

The search is :func:`qfb_drake.task.fit.fit_task`: the task as asked, then (when it does not
fit) other placements within what the user left free (the start position, the tool direction,
the circle's plane; a field or flag the user gave is never changed). Each feasible candidate is
then run (the same simulation as ``qfb --config start_pose.yaml``, unless ``--no-verify``) and
kept only if its run is healthy. This module prints the table and what was changed, and writes
``<out>/start_pose.yaml`` (a configuration with ``q0`` by joint name for ``qfb --config``)
only for a start that passed; otherwise it lists what was tried and writes nothing.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from qfb_drake.robot.arms import resolve_arm
from qfb_drake.apps.cli import add_config_arguments, config_layers
from qfb_drake.run import config as cfg
from qfb_drake.task.fit import DEFAULT_JOINT_MARGIN, Fit, fit_task
from qfb_drake.task.start_pose import (
    DEFAULT_COND_BOUND, DEFAULT_REACH_FRACTION, DEFAULT_RNG_SEED, DEFAULT_SEEDS, DEFAULT_TOOL_AXIS,
    DEFAULT_TOOL_DIRECTION, StartPose, check_start_pose,
)


def start_pose_yaml(found: StartPose, fit: Fit | None = None) -> str:
    """A configuration file: the given fields with ``q0`` by joint name (``qfb --config``);
    its header says what the search changed (``fit``)."""
    data = cfg.to_dict(found.config)
    data["q0"] = found.q0_by_name()
    arm = Path(str(data["arm"])).expanduser()
    if "://" not in str(data["arm"]) and arm.is_file():  # a file path: valid from any folder
        data["arm"] = str(arm.resolve())
    first = [k for k in ("arm", "ee_frame", "q0") if k in data]  # ee_frame: absent when the arm's own
    data = {k: data[k] for k in first} | {k: v for k, v in data.items() if k not in first}
    c = found.check
    header = [
        f"# qfb pose: q0 ({found.source}) for {found.config.arm}; start {found.start}",
        f"# along the task: {'feasible' if c.feasible else 'NOT feasible: ' + c.reason}; "
        f"{c.samples} poses; max cond(J) {c.max_cond:.4g} (bound {found.cond_bound:g}), "
        f"at q0 {c.cond_at_q0:.4g}",
    ]
    if fit is not None:
        header.append(f"# {fit.summary()}")
    if c.min_margin is not None:
        header.append("# min joint margin (rad): " + ", ".join(
            f"{n} {m:.4g}" if np.isfinite(m) else f"{n} continuous"
            for n, m in zip(found.joint_names, c.min_margin)))
    return "\n".join(header) + "\n" + yaml.safe_dump(data, sort_keys=False)

def save_start_pose(found: StartPose, path, fit: Fit | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(start_pose_yaml(found, fit))
    return path


WONT_CONVERGE = ("whatever the placement; give a longer duration or a larger gain, or "
                 "--set health.final_angle_tolerance_deg=180 for a study that is not to converge")


def check_convergence(config) -> None:
    """Refuse a task that cannot converge in its duration whatever its placement, where eq.
    22's closed form tells (rate law, constant desired orientation, isotropic K0)."""
    from qfb_drake.core.quaternion import physical_angle
    from qfb_drake.run.reference import fixed_axis_angle

    T, tolerance = config.duration, config.health.final_angle_tolerance_deg
    phi = fixed_axis_angle(config, np.array([0.0, T]), sampled=True)
    if phi is not None and np.degrees(physical_angle(phi[-1])) > tolerance:
        raise ValueError(f"the task does not converge in its duration: eq. 22 gives φ "
                         f"{np.degrees(phi[-1]):.3g}° at {T:g} s (allowed {tolerance:g}°) "
                         + WONT_CONVERGE)


def verify_run(config, found: StartPose) -> tuple[bool, str]:
    """Run the candidate (``config`` from ``found.q0``) as ``qfb --config start_pose.yaml``
    would: ``(healthy, its health status)``; healthy is completed with no warning. A run whose
    only fault is not converging is the task's, not the placement's: ValueError."""
    from qfb_drake.run.simulate import simulate

    health = simulate(replace(config, q0=found.q0_by_name())).health
    warnings = health.warnings()
    if health.completed and warnings and all(w.startswith("not converged") for w in warnings):
        raise ValueError(f"the task does not converge in its duration ({warnings[0]}) " + WONT_CONVERGE)
    return health.completed and not warnings, health.status


def fixed_by_user(args, layers=None) -> set[str]:
    """The placement choices (:data:`qfb_drake.task.fit.FREE`) the user gave: a start
    position or reach fraction, a tool direction, the circle's plane (in any of ``layers``,
    :func:`~qfb_drake.apps.cli.config_layers` of ``args`` if None)."""
    fixed = set()
    if args.start_position is not None or args.reach_fraction is not None:
        fixed.add("start_position")
    if args.tool_direction is not None:
        fixed.add("tool_direction")
    circles = [data.get("circle") or {} for _, data in (layers if layers is not None else config_layers(args))]
    if any(isinstance(c, dict) and ({"normal", "first_direction"} & set(c)) for c in circles):
        fixed.add("circle.normal")
    return fixed


# --------------------------------------------------------------------------------------------
# qfb pose
# --------------------------------------------------------------------------------------------


def _has_flag(parser: argparse.ArgumentParser, flag: str) -> bool:
    return any(flag in action.option_strings for action in parser._actions)


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Flags of ``qfb pose``: the configuration flags, then the search's own."""
    add_config_arguments(parser)
    if not _has_flag(parser, "--out"):
        parser.add_argument("--out", default="results/pose", help="output folder (default results/pose)")
    parser.add_argument("--cond-bound", type=float, default=DEFAULT_COND_BOUND,
                        help=f"largest cond(J) allowed along the task (default {DEFAULT_COND_BOUND:g})")
    parser.add_argument("--seeds", type=int, default=DEFAULT_SEEDS,
                        help=f"IK seeds tried (default {DEFAULT_SEEDS})")
    parser.add_argument("--rng-seed", type=int, default=DEFAULT_RNG_SEED,
                        help=f"seed of the seeds' random generator (default {DEFAULT_RNG_SEED})")
    parser.add_argument("--tool-axis", type=float, nargs=3, default=list(DEFAULT_TOOL_AXIS),
                        metavar=("X", "Y", "Z"), help="tool axis in the hand frame (default 0 0 1)")
    parser.add_argument("--tool-direction", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="where the tool axis points at the start, in W (default 0 0 -1: "
                        "down; given, the search never tilts it)")
    parser.add_argument("--start-position", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="the hand's start position in W, m (default: see docs/own_arm_task.md; "
                        "given, the search never moves it)")
    parser.add_argument("--reach-fraction", type=float,
                        help=f"default start: this fraction of the reach in front of the base "
                        f"(default {DEFAULT_REACH_FRACTION:g}; given, the search never moves it)")
    parser.add_argument("--joint-margin", type=float, default=DEFAULT_JOINT_MARGIN,
                        help=f"rad (m) kept from every joint limit along the task, at most a tenth "
                        f"of the range (default {DEFAULT_JOINT_MARGIN:g})")
    parser.add_argument("--no-verify", action="store_true",
                        help="do not run a candidate before saving it (IK check only)")
    parser.add_argument("--search", action="store_true",
                        help="search even if q0 is given or registered (the registry is not changed)")


def _search(config, args, layers) -> Fit:
    return fit_task(
        replace(config, q0=[]), fixed=fixed_by_user(args, layers),
        verify=None if args.no_verify else verify_run, joint_margin=args.joint_margin,
        tool_axis=args.tool_axis, tool_direction=args.tool_direction or DEFAULT_TOOL_DIRECTION,
        start_position_W=args.start_position,
        reach_fraction=args.reach_fraction or DEFAULT_REACH_FRACTION,
        cond_bound=args.cond_bound, seeds=args.seeds, rng_seed=args.rng_seed)


def run(args) -> int:
    """``qfb pose``: print the table, write ``<out>/start_pose.yaml`` for a start that passed;
    0 if one did, 1 if none (nothing written), 2 for bad input."""
    fit = None
    try:
        layers = config_layers(args)  # the --config file read once
        config = cfg.from_layers(layers)
        has_q0 = bool(len(config.q0)) or bool(resolve_arm(config.arm).q0)
        if has_q0 and not args.search:
            found = check_start_pose(config, cond_bound=args.cond_bound)
        else:
            check_convergence(config)
            fit = _search(config, args, layers)
            found = fit.found
    except ValueError as e:
        print(f"qfb pose: {e}", file=sys.stderr)
        return 2
    if found is None:
        print(f"arm {config.arm}: {fit.summary()}\n  no start_pose.yaml written")
        return 1
    print(found.table())
    if fit is not None:
        print(f"  {fit.summary()}")
    if not found.feasible:
        print("  not saved: this start does not pass along the task (no start_pose.yaml written)")
        return 1
    path = save_start_pose(found, Path(args.out) / "start_pose.yaml", fit)
    print(f"  saved: {path}")
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="qfb pose", description=__doc__.splitlines()[0])
    configure_parser(_parser)
    sys.exit(run(_parser.parse_args()))
