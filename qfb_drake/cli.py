"""``qfb`` / ``python -m qfb_drake``: run any configuration from flags or a YAML file.

Flags override the YAML file's fields, which override the defaults (the section V run, Fig. 4).
Writes ``run.npz``, ``run.csv``, ``run.yaml``, ``run.png`` and ``run_replay.html`` into ``--out``.

Examples::

    qfb --out results/fig5 --feedback euler
    qfb --config my_run.yaml --law acceleration --joint-level computed_torque --meshcat
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from qfb_drake import config as cfg
from qfb_drake.runner import run_to_folder
from qfb_drake.visualization import start_meshcat


def _gain(values: list[float]):
    return values[0] if len(values) == 1 else values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="qfb", description="Yuan's quaternion-feedback control in Drake.")
    p.add_argument("--config", help="YAML file with SimulationConfig fields")
    p.add_argument("--out", default="results/run", help="output folder (default results/run)")
    p.add_argument("--law", choices=[m.value for m in cfg.Law])
    p.add_argument("--feedback", choices=[m.value for m in cfg.FeedbackForm])
    p.add_argument("--sign-policy", choices=[m.value for m in cfg.SignPolicy])
    p.add_argument("--joint-level", choices=[m.value for m in cfg.JointLevel])
    p.add_argument("--kinematics", choices=[m.value for m in cfg.KinematicsBackend],
                   help="hand kinematics from the plant (default) or the zero-reference model")
    p.add_argument("--arm", help="registered arm name or a package:// URL / file path")
    p.add_argument("--ee-frame", help="end-effector frame name")
    p.add_argument("--q0", type=float, nargs="+", help="initial joint positions, rad")
    p.add_argument("--offset-axis", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.add_argument("--offset-angle", type=float, help="initial orientation offset, degrees")
    p.add_argument("--position-offset", type=float, nargs=3, metavar=("X", "Y", "Z"), help="m")
    p.add_argument("--desired-angular-velocity", type=float, nargs=3, metavar=("X", "Y", "Z"), help="rad/s, in W")
    for name in ("Kp", "K0", "Kv", "Kw"):
        p.add_argument(f"--{name}", type=float, nargs="+", help="scalar, 3 diagonal entries or 9 (row-major)")
    p.add_argument("--Kv-joint", type=float, help="joint velocity servo gain, 1/s")
    p.add_argument("--duration", type=float, help="simulated seconds")
    p.add_argument("--control-period", type=float, help="s; 0 = continuous-time control")
    p.add_argument("--log-period", type=float, help="s")
    p.add_argument("--meshcat", action="store_true", help="watch live in meshcat (real time)")
    p.add_argument("--host", default="localhost", help="meshcat host (default localhost)")
    p.add_argument("--port", type=int, help="meshcat port (default: first free from 7000)")
    p.add_argument("--realtime-rate", type=float, default=None,
                   help="target real-time rate (default 1 with --meshcat, else as fast as possible)")
    p.add_argument("--no-replay", action="store_true", help="do not write the meshcat replay")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


FLAG_FIELDS = {
    "law": "law", "feedback": "feedback", "sign_policy": "sign_policy",
    "joint_level": "joint_level", "kinematics": "kinematics", "arm": "arm", "ee_frame": "ee_frame", "q0": "q0",
    "offset_axis": "offset_axis", "offset_angle": "offset_angle_deg",
    "position_offset": "position_offset", "desired_angular_velocity": "desired_angular_velocity",
    "Kv_joint": "Kv_joint", "duration": "duration", "control_period": "control_period",
    "log_period": "log_period",
}


def config_from_args(args) -> cfg.SimulationConfig:
    """Defaults < YAML file < flags; validated."""
    data = {}
    if args.config:
        data = cfg.to_dict(cfg.load_yaml(args.config))
    for flag, field in FLAG_FIELDS.items():
        value = getattr(args, flag)
        if value is not None:
            data[field] = value
    for name in ("Kp", "K0", "Kv", "Kw"):
        value = getattr(args, name)
        if value is not None:
            data[name] = _gain(value)
    return cfg.from_dict(data)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = config_from_args(args)
    except ValueError as e:
        print(f"qfb: invalid configuration: {e}", file=sys.stderr)
        return 2
    meshcat = None
    if args.meshcat or not args.no_replay:
        meshcat = start_meshcat(args.host, args.port)
        if args.meshcat:
            print(f"meshcat: open {meshcat.web_url()}", file=sys.stderr)
    realtime = args.realtime_rate if args.realtime_rate is not None else (1.0 if args.meshcat else 0.0)
    title = f"{config.arm}: {config.law.value} law, e0 = {config.feedback.value}, {config.joint_level.value}"
    try:
        result = run_to_folder(config, args.out, "run", title, meshcat=meshcat,
                               replay=not args.no_replay, progress=not args.quiet,
                               realtime_rate=realtime)
    except ValueError as e:  # model-dependent fields (frame, joints) are checked at build time
        print(f"qfb: invalid configuration: {e}", file=sys.stderr)
        return 2
    e_p = np.linalg.norm(result.vectors("e_p")[-1]) if len(result.t) else float("nan")
    dq = result["dq_norm"][-1] if len(result.t) else float("nan")
    print(f"{result.message}; simulated {result.simulated_time:g} s in {result.wall_time:.1f} s "
          f"wall; final ‖δq‖ = {dq:.3g}, ‖e_p‖ = {e_p:.3g} m")
    for kind, path in result.extras["files"].items():
        print(f"  {kind}: {path}")
    return 0 if result.completed else 1


if __name__ == "__main__":
    sys.exit(main())
