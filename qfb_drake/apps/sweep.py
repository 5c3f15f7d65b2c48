"""``qfb sweep``: run a sweep spec into a store, and read the store.

    qfb sweep run SPEC.yaml --store runs.sqlite [--workers N | --scheduler tcp://HOST:PORT]
    qfb sweep status runs.sqlite [--spec]
    qfb sweep export runs.sqlite [--out runs.csv] [--status done|failed|all]
    qfb sweep report runs.sqlite [--out folder]       (default folder: runs_report/)

``run`` resumes: rerun the same command after an interruption (Ctrl-C, a kill, a lost node)
and only the runs not yet done are run. ``--workers N`` starts a local Dask cluster of N
processes (default: the number of CPUs); ``--workers 0`` runs in this process;
``--scheduler`` uses a running Dask cluster (docs/sweeps.md). A store has one writer at a
time: a second ``run`` on a store in use is refused. A damaged or foreign store, a file or
folder that cannot be used, is an error naming it (exit 2).

Subcommand module API (``qfb_drake.apps.cli`` wires it): :func:`configure_parser`, :func:`run`.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
from pathlib import Path


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the ``run``/``status``/``export``/``report`` actions to ``parser``."""
    actions = parser.add_subparsers(dest="sweep_action", metavar="ACTION", required=True)
    p = actions.add_parser("run", help="run a sweep spec (resumes an existing store)")
    p.add_argument("spec", help="sweep spec YAML (see qfb_drake/sweep/spec.py)")
    p.add_argument("--store", required=True, help="SQLite store to write (created if absent)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local Dask worker processes (default: the CPUs this process may use; 0: in this process)")
    where.add_argument("--scheduler", help="address of a running Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--draws", type=int, help="override the spec's draws per case")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p = actions.add_parser("status", help="planned, done, failed and running runs of a store")
    p.add_argument("store")
    p.add_argument("--spec", action="store_true", help="also print the spec the store was made with")
    p.add_argument("--json", action="store_true", help="print the status as JSON")
    p = actions.add_parser("export", help="write a store's runs as CSV")
    p.add_argument("store")
    p.add_argument("--out", help="CSV file (default: the store's name with .csv)")
    p.add_argument("--status", choices=("done", "failed", "all"), default="all")
    p = actions.add_parser("report", help="per-case summary tables and figures from a store")
    p.add_argument("store")
    p.add_argument("--out", help="folder (default: <store name>_report beside the store)")


def run(args) -> int:
    """Execute the parsed ``qfb sweep`` action; returns the exit code."""
    try:
        return _ACTIONS[args.sweep_action](args)
    except ValueError as e:
        print(f"qfb sweep: {e}", file=sys.stderr)
        return 2
    except sqlite3.Error as e:  # a store damaged, or a disk that filled, while in use
        print(f"qfb sweep: store {getattr(args, 'store', '')}: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    except (OSError, TimeoutError) as e:  # a folder or file that cannot be used, a scheduler not reached
        print(f"qfb sweep: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qfb sweep: interrupted; the store keeps every finished run, rerun to resume",
              file=sys.stderr)
        return 130


def _checking(done: int, total: int) -> None:
    end = "\r" if sys.stderr.isatty() and done < total else "\n"
    sys.stderr.write(f"sweep: checked {done}/{total} configurations of the spec{end}")
    sys.stderr.flush()


def _run(args) -> int:
    from qfb_drake.sweep.execute import run_sweep, usable_cpus
    from qfb_drake.sweep.spec import load

    if args.draws is not None and args.draws < 1:
        raise ValueError(f"--draws must be >= 1; got {args.draws}")
    spec = load(args.spec, progress=None if args.quiet else _checking, draws=args.draws)
    workers = args.workers if args.workers is not None else usable_cpus()
    state = run_sweep(spec, args.store, workers=workers, scheduler=args.scheduler,
                      progress=not args.quiet)
    _print_status(state)
    return 0 if state["failed"] == 0 and state["pending"] == 0 else 1


def _print_status(state: dict) -> None:
    print(f"{state['name']}: planned {state['planned']}, done {state['done']}, failed "
          f"{state['failed']}, running {state['running']}, not done {state['pending']}")
    for reason, count in state["failure_reasons"]:
        print(f"  failed ×{count}: {reason}")
    for case, why in state.get("diagram_cases", {}).items():
        print(f"  through the diagram: {case}: {why}")
    if state["writer"] and state["writer_alive"] is False:
        print(f"  (the last writer, pid {state['writer']['pid']}, is gone: rerun `qfb sweep run` to resume)")
    for model in state.get("xacro_models", ()):
        print(f"  note: runs load xacro file {model}: expanding xacro runs the Python in its "
              "${...} expressions; sweep only files you trust")


def _status(args) -> int:
    from qfb_drake.sweep.identity import xacro_models
    from qfb_drake.sweep.store import read_spec, status

    state = status(args.store)
    state["xacro_models"] = xacro_models(read_spec(args.store))
    if args.json:
        print(json.dumps(state, indent=2, default=str))
    else:
        _print_status(state)
    if args.spec:
        import yaml

        print(yaml.safe_dump(read_spec(args.store).source, sort_keys=False), end="")
    return 0


def _export(args) -> int:
    from qfb_drake.sweep.store import export_csv, read_spec

    read_spec(args.store)  # a clear message for a missing or foreign file
    out = Path(args.out) if args.out else Path(args.store).with_suffix(".csv")
    n = export_csv(args.store, out, None if args.status == "all" else args.status)
    print(f"{n} runs written to {out}")
    return 0


def _report(args) -> int:
    from qfb_drake.sweep.report import default_folder, write_report
    from qfb_drake.sweep.store import read_spec

    read_spec(args.store)
    out = Path(args.out) if args.out else default_folder(args.store)
    print(write_report(args.store, out), end="")
    print(f"tables and figures in {out.resolve()}")
    return 0


_ACTIONS = {"run": _run, "status": _status, "export": _export, "report": _report}


def main(argv=None) -> int:
    """``python -m qfb_drake.apps.sweep ...`` (the same as ``qfb sweep ...``)."""
    from qfb_drake.apps.cli import OneLineErrors

    parser = OneLineErrors(prog="qfb sweep", description=__doc__.split("\n\n")[0])
    configure_parser(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
