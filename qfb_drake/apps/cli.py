"""``qfb`` / ``python -m qfb_drake``: run any configuration from flags or a YAML file.

Subcommands (``run`` is the default, so ``qfb --config x.yaml`` runs it)::

    qfb run [config flags] [--out DIR] [--meshcat] [--strict] [--print-config]
    qfb experiment --list | qfb experiment NAME [its flags]
    qfb arms [NAME|PATH ...] [--package NAME=PATH] [--trust-xacro]
    qfb pose | sweep | live ...     (when those modules are installed)
    qfb --version

Configuration: defaults (the section V run, Fig. 4) < ``--config`` file (a bare configuration
or a run's ``run.yaml``) < flags < ``--set field=value``. Every top-level field of
:class:`~qfb_drake.run.config.SimulationConfig` has a flag generated from the schema
(``offset_angle_deg`` → ``--offset-angle-deg``); nested ones (``circle.radius``,
``simulator.accuracy``, ``health.*``, ``visual.*``) and any other are reachable with
``--set name=value`` (the value is read as YAML: ``0.3``, ``[1, 0, 0]``, ``true``).
A run writes ``run.npz``, ``run.csv``, ``run.yaml``, ``run.png`` and ``run_replay.html`` into
``--out``, all at once when it ends (:mod:`qfb_drake.output.publish`: checked and locked before
the run, staged, the record last). A ``--host`` other than loopback prints who can reach the
live page. Errors are one line: a bad flag or choice, a bad configuration or an unusable folder
exit 2.

Examples::

    qfb --out results/fig5 --feedback euler
    qfb --config my_run.yaml --law acceleration --joint-level computed_torque --meshcat
    qfb --config results/run/run.yaml --set circle.radius=0.3 --print-config
"""

import argparse
import dataclasses
import importlib
import importlib.util
import os
import pkgutil
import sys
import typing
from pathlib import Path

import numpy as np

from qfb_drake.run import config as cfg
from qfb_drake.run.config_checks import GAINS, bounds_text
from qfb_drake.run.yaml_input import read_yaml_text

#: Subcommands other modules provide: name → module exposing configure_parser(parser), run(args).
PLUGIN_COMMANDS = {
    "pose": ("qfb_drake.apps.pose", "find a start pose for an arm and a task"),
    "sweep": ("qfb_drake.apps.sweep", "run a sweep of configurations"),
    "live": ("qfb_drake.apps.live", "run in meshcat and steer it while it runs"),
}
#: Older flag names kept working.
ALIASES = {"offset_angle_deg": ["--offset-angle"]}


# ----------------------------------------------------------------------------- config flags


def _flag(name: str) -> str:
    return "--" + name if name in GAINS else "--" + name.replace("_", "-")


def _q0_tokens(tokens: list[str]):
    """``--q0 0.1 0.2 …`` (plant order) or ``--q0 joint1=0.1 joint3=-0.4`` (by name)."""
    named = [t for t in tokens if "=" in t]
    if named and len(named) != len(tokens):
        raise ValueError(f"flag --q0: give all angles in plant order or all as name=value; got {tokens}")
    try:
        if named:
            return {k: float(v) for k, v in (t.split("=", 1) for t in tokens)}
        return [float(t) for t in tokens]
    except ValueError:
        raise ValueError(f"flag --q0: angles must be numbers (rad); got {tokens}") from None


def _dotted(assignments: list[str], flag: str) -> dict:
    """``["circle.radius=0.3", "Kp=[1, 2, 3]"]`` → nested mapping, values read as YAML (with
    the limits of :mod:`qfb_drake.run.yaml_input`)."""
    data: dict = {}
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"flag {flag}: expected name=value; got {item!r}")
        value = read_yaml_text(text, f"flag {flag} {key}")
        *parents, leaf = key.split(".")
        node = data
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"flag {flag}: {key} sets a field inside a value")
        node[leaf] = value
    return data


def _default_text(f: dataclasses.Field) -> str:
    value = f.default_factory() if f.default is dataclasses.MISSING else f.default
    if isinstance(value, np.ndarray):
        value = value.tolist()
    return "none" if value is None or value == [] else str(value)


def _flag_options(f: dataclasses.Field, annotation) -> dict | None:
    """argparse options of the flag of field ``f`` (type, nargs, choices), None for a nested one."""
    if f.name == "q0":
        return dict(nargs="+", metavar="ANGLE|JOINT=ANGLE")
    if f.name in GAINS:
        return dict(nargs="+", type=float, metavar="K", help="1, 3 (diagonal) or 9 (row-major) numbers")
    if "choices" in f.metadata:
        return dict(choices=[m.value for m in f.metadata["choices"]])
    if annotation is bool:
        return dict(action=argparse.BooleanOptionalAction)
    if annotation in (float, int):
        return dict(type=annotation, metavar="N" if annotation is int else "X")
    if annotation in (str, typing.Optional[str]):
        return dict(metavar="NAME")
    if annotation == list[float]:
        return dict(nargs=f.metadata.get("vector", "+"), type=float, metavar="X")
    if annotation == list[str]:
        return dict(nargs="*", metavar="NAME")
    return None


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--config``, one flag per top-level SimulationConfig field (generated from the
    schema: help text from the field's metadata, the default from the field), ``--package``,
    ``--set``, ``--realtime-rate`` and ``--print-config``. Read them back with
    :func:`config_from_args`."""
    group = parser.add_argument_group(
        "configuration", "defaults < --config file < flags < --set (nested fields: --set circle.radius=0.3)")
    group.add_argument("--config", metavar="YAML",
                       help="a configuration file, or a run.yaml a run wrote (its config: block)")
    hints = typing.get_type_hints(cfg.SimulationConfig)
    for f in dataclasses.fields(cfg.SimulationConfig):
        help_text = f.metadata.get("help", "")
        if f.name == "packages":
            group.add_argument("--package", action="append", metavar="NAME=PATH", dest="cfg_packages",
                               help="folder of package://NAME (repeatable); " + help_text)
            continue
        options = _flag_options(f, hints[f.name])
        if options is None:
            continue  # nested: --set name.field=value
        bounds = bounds_text(f.metadata)
        xacro = ("a .xacro file (or a .urdf using xacro) is a program: it is expanded only with "
                 "--trust-xacro") if f.name == "arm" else ""
        help_text = "; ".join(p for p in (help_text, options.pop("help", ""),
                                          bounds and "a number " + bounds, xacro) if p)
        group.add_argument(_flag(f.name), *ALIASES.get(f.name, []), dest=f"cfg_{f.name}", default=None,
                           help=f"{help_text} (default: {_default_text(f)})", **options)
    group.add_argument("--realtime-rate", type=float, metavar="RATE",
                       help="= --set simulator.target_realtime_rate=RATE (default: 1 with "
                            "--meshcat, else 0: as fast as possible)")
    group.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="cfg_set",
                       help="any field, nested ones by dotted name (circle.radius=0.3, "
                            "simulator.accuracy=1e-10); the value is read as YAML")
    group.add_argument("--print-config", action="store_true",
                       help="print the resolved configuration as YAML (what run.yaml holds) and exit")


def _flag_values(args) -> dict:
    """The configuration fields the flags set (``--realtime-rate`` included)."""
    values: dict = {}
    for f in dataclasses.fields(cfg.SimulationConfig):
        value = getattr(args, f"cfg_{f.name}", None)
        if value is None:
            continue
        if f.name == "q0":
            value = _q0_tokens(value)
        elif f.name == "packages":
            value = _dotted(value, "--package")
            if any(isinstance(v, dict) for v in value.values()):
                raise ValueError("flag --package: a package name has no dots")
            # absolute, so that the run.yaml reruns from any folder
            value = {k: str(Path(str(v)).expanduser().resolve()) for k, v in value.items()}
        elif f.name in GAINS and len(value) == 1:
            value = value[0]
        values[f.name] = value
    if getattr(args, "realtime_rate", None) is not None:
        values["simulator"] = {"target_realtime_rate": args.realtime_rate}
    return values


def config_layers(args) -> list[tuple[str, dict]]:
    """``(source, data)`` of the ``--config`` file, the flags and ``--set``, in that order:
    what the user gave (``qfb pose`` never changes a field named here)."""
    layers = []
    if getattr(args, "config", None):
        layers.append((f"configuration file {args.config}", cfg.read_config_file(args.config)))
    layers.append(("flags", _flag_values(args)))
    layers.append(("flag --set", _dotted(getattr(args, "cfg_set", []), "--set")))
    return layers


def config_from_args(args) -> cfg.SimulationConfig:
    """Defaults < ``--config`` file < flags < ``--set``, read in that order by Drake's loader and
    validated once (ValueError names the field)."""
    return cfg.from_layers(config_layers(args))


def print_config(config: cfg.SimulationConfig) -> None:
    print(cfg.to_yaml(cfg.explicit(config)), end="")


# ----------------------------------------------------------------------------- qfb run


def _configure_run(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    out = p.add_argument_group("output and view")
    out.add_argument("--out", default="results/run",
                     help="output folder, checked writable and locked before the run; the files "
                          "appear together when the run ends (default: results/run)")
    out.add_argument("--meshcat", action="store_true", help="watch live in meshcat (real time)")
    out.add_argument("--host", default="localhost",
                     help="live meshcat host (default: localhost; any other is reachable from the "
                          "network, with a warning)")
    out.add_argument("--port", type=int, help="live meshcat port (default: first free from 7000)")
    out.add_argument("--no-replay", action="store_true", help="do not write the meshcat replay")
    out.add_argument("--quiet", action="store_true", help="no progress output")
    out.add_argument("--strict", action="store_true",
                     help="exit 3 when the run completed with health warnings (a stopped run exits 1 anyway)")


def start_view(host: str, port: int | None, controls: bool = False):
    """A live Meshcat on ``host``:``port``; prints its address, and a warning when ``host`` is
    not loopback (:func:`qfb_drake.output.replay.exposure_warning`)."""
    from qfb_drake.output.replay import exposure_warning, start_meshcat

    meshcat = start_meshcat(host, port)
    warning = exposure_warning(host, meshcat.web_url(), controls)
    if warning:
        print(f"qfb: {warning}", file=sys.stderr)
    return meshcat


def _run(args) -> int:
    from qfb_drake.output.publish import OutputFolder
    from qfb_drake.output.replay import has_geometry
    from qfb_drake.output.run_folder import run_to_folder

    config = config_from_args(args)
    live = args.meshcat and has_geometry(config)
    if args.meshcat and not live:
        print(f"qfb: {config.arm} has no geometry to show; running without meshcat", file=sys.stderr)
    if live and args.realtime_rate is None and config.simulator.target_realtime_rate == 0.0:
        config.simulator.target_realtime_rate = 1.0  # a valid value: no second validation
    if args.print_config:
        print_config(config)
        return 0
    title = f"{config.arm}: {config.law} law, e0 = {config.feedback}, {config.joint_level}"
    with OutputFolder(args.out) as out:  # checked writable and locked before the run
        meshcat = start_view(args.host, args.port) if live else None
        if meshcat is not None:
            print(f"meshcat: open {meshcat.web_url()}", file=sys.stderr)
        result = run_to_folder(config, out, "run", title, meshcat=meshcat,
                               replay=not args.no_replay, progress=not args.quiet)
    health = result.health  # the final values are the last control tick's, not the log's
    status, final = (health.status, health.final_values()) if health is not None else (
        result.message, "no health record")
    print(f"{status}; simulated {result.simulated_time:g} s in {result.wall_time:.1f} s "
          f"wall; {final}")
    if "q0_found" in result.extras:
        print(f"  start pose found for {config.arm} (no q0 given): {result.extras['q0_found']}")
    if health is not None:
        print(f"health: {result.health.summary_line()}")
        for warning in result.health.warnings():
            print(f"  warning: {warning}")
    for kind, path in result.extras["files"].items():
        print(f"  {kind}: {path}")
    if "html" not in result.extras["files"] and not args.no_replay:
        print(f"  (no replay: {config.arm} has no geometry)")
    if result.health is not None:
        return result.health.exit_code(args.strict)
    return 0 if result.completed else 1


# ----------------------------------------------------------------------------- qfb experiment


def experiments() -> dict[str, object]:
    """Experiment name → a loader of its module (``qfb_drake.experiments`` when installed, the
    source tree's ``experiments/`` folder otherwise)."""
    try:
        package = importlib.import_module("qfb_drake.experiments")
        folders = list(package.__path__)
    except ImportError:
        folders = [str(Path(__file__).resolve().parents[2] / "experiments")]
    found = {}
    for folder in folders:
        for info in pkgutil.iter_modules([folder]):
            if not info.name.startswith("_"):
                found[info.name] = Path(folder) / f"{info.name}.py"
    return dict(sorted(found.items()))


def _load_experiment(path: Path):
    """The experiment script at ``path`` as a module, registered in ``sys.modules`` before it
    runs (as an import would: a dataclass defined in it looks its module up there)."""
    name = f"qfb_drake.experiments.{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _summary(path: Path) -> str:
    import ast

    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    return doc.strip().split("\n\n")[0].replace("\n", " ")


def _configure_experiment(p: argparse.ArgumentParser) -> None:
    p.add_argument("--list", action="store_true", help="list the experiments and exit")
    p.add_argument("name", nargs="?", help="the experiment to run")
    p.add_argument("args", nargs=argparse.REMAINDER, help="its flags (qfb experiment NAME --help)")


def _experiment(args) -> int:
    found = experiments()
    if args.list or not args.name:
        for name, path in found.items():
            print(f"{name:24s} {_summary(path)}")
        return 0 if args.list or found else 2
    if args.name not in found:
        raise ValueError(f"no experiment named {args.name!r}; known: {', '.join(found)}")
    return int(_load_experiment(found[args.name]).main(args.args) or 0)


# ----------------------------------------------------------------------------- qfb arms


def describe_arm(name: str, packages: dict | None = None, trust_xacro: bool = False) -> str:
    """Joints (type, position and velocity limits), frames and hand frame of a registered arm
    or of any model file (:func:`qfb_drake.robot.describe.describe`)."""
    from qfb_drake.robot.describe import describe

    return describe(name, packages, trust_xacro)


def _configure_arms(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", metavar="NAME|PATH",
                   help="registered arms or model files to describe (default: all registered)")
    p.add_argument("--package", action="append", default=[], metavar="NAME=PATH",
                   help="folder of package://NAME (repeatable), as for qfb run")
    p.add_argument("--trust-xacro", action="store_true",
                   help="expand xacro models (runs the Python in them), as for qfb run")


def _arms(args) -> int:
    from qfb_drake.robot.arms import ARMS

    packages = {k: str(Path(str(v)).expanduser().resolve()) for k, v in _dotted(args.package, "--package").items()}
    print("\n\n".join(describe_arm(n, packages, args.trust_xacro) for n in (args.names or [*ARMS, "free_hand"])))
    return 0


# ----------------------------------------------------------------------------- the parser


COMMANDS = {
    "run": (_configure_run, _run, "simulate one configuration (the default command)"),
    "experiment": (_configure_experiment, _experiment, "run or list the paper's experiments"),
    "arms": (_configure_arms, _arms, "describe the registered arms or any model file: joints, limits, frames, hand frame"),
}


def _plugins() -> dict:
    """The PLUGIN_COMMANDS whose module is installed, imported only when present."""
    found = {}
    for name, (module, summary) in PLUGIN_COMMANDS.items():
        try:
            present = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:  # its parent package is missing
            present = False
        if present:
            found[name] = module, summary
    return found


class OneLineErrors(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line naming the flag (for a bad choice,
    with the allowed values) and where the flags are listed, not the whole usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (`{self.prog} --help` lists the flags)\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``qfb`` parser. A plugin subcommand's module is imported only when ``command`` is it
    (its summary is listed without importing it)."""
    parser = OneLineErrors(
        prog="qfb", description="Yuan's quaternion-feedback control in Drake.",
        epilog="Without a subcommand, qfb runs `qfb run` (see `qfb run --help` for its flags).")
    parser.add_argument("--version", action="version",
                        version=f"qfb_drake {cfg.distribution_version('qfb_drake')} "
                                f"(drake {cfg.distribution_version('drake')})")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (configure, run, summary) in COMMANDS.items():
        sub = subparsers.add_parser(name, help=summary, description=summary)
        configure(sub)
        sub.set_defaults(handler=run)
    for name, (module_name, summary) in _plugins().items():
        sub = subparsers.add_parser(name, help=summary, description=summary)
        if name == command:
            module = importlib.import_module(module_name)
            module.configure_parser(sub)
            sub.set_defaults(handler=module.run)
    return parser


def _with_default_command(argv: list[str]) -> list[str]:
    commands = set(COMMANDS) | set(_plugins())
    if argv and (argv[0] in commands or argv[0] in ("-h", "--help", "--version")):
        return argv
    return ["run", *argv]


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PLUGIN_COMMANDS and argv[0] not in _plugins():
        print(f"qfb: `qfb {argv[0]}` needs {PLUGIN_COMMANDS[argv[0]][0]}, which is not installed",
              file=sys.stderr)
        return 2
    argv = _with_default_command(argv)
    args = build_parser(argv[0]).parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except ValueError as e:  # bad input: named, before any simulation step
        print(f"qfb: invalid configuration: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a folder or file that cannot be used: the message names it
        print(f"qfb: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qfb: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - a bug: say so, without a traceback
        if os.environ.get("QFB_DEBUG"):
            raise
        print(f"qfb: internal error ({type(e).__name__}: {e}); rerun with QFB_DEBUG=1 for the "
              "traceback and please report it", file=sys.stderr)
        return 4


if __name__ == "__main__":
    sys.exit(main())
