"""Monte Carlo over SO(3): law × feedback form × sign policy from uniformly random initial errors.

The study is the sweep spec ``experiments/monte_carlo.yaml`` (12 cases: rate / acceleration ×
e0 = δq / 2δη·δq × continuous / shortest / hybrid, N initial errors drawn uniformly on S³, so
uniform on SO(3), half of them with the desired quaternion in the opposite hemisphere, on the
free hand: J = I, eqs. 21–24 and 35–36 exactly, advanced by the batch stepper). This script runs
it with :func:`qfb_drake.sweep.run_sweep` (``qfb sweep run experiments/monte_carlo.yaml`` does
the same) and writes into ``--out``: ``runs.sqlite`` (the store: one record per run; a rerun
resumes), ``summary.csv``/``summary.md`` (fraction converged by T, convergence-time
percentiles, rotation travelled), ``convergence_times.png``, ``rotation.png`` and ``basin.png``.

    python experiments/monte_carlo.py --n 1000 --workers 2 --out results/monte_carlo
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from qfb_drake.sweep import load, run_sweep
from qfb_drake.sweep.report import write_report
from qfb_drake.sweep.spec import with_changes

SPEC = Path(__file__).with_name("monte_carlo.yaml")


def study(n: int | None = None, short: bool = False, executor: str | None = None):
    """The shipped spec; ``short``: 3 draws per case and T = 20 s; ``n``: draws per case."""
    spec = load(SPEC)
    changes = {}
    if short:
        changes.update(draws=3, base={"duration": 20.0})
    if n is not None:
        changes["draws"] = n
    if executor is not None:
        changes["executor"] = executor
    return with_changes(spec, **changes) if changes else spec


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, help="draws per case (default: the spec's, 1000)")
    parser.add_argument("--workers", type=int, default=2, help="local Dask worker processes (0: this process)")
    parser.add_argument("--scheduler", help="a running Dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--executor", choices=("auto", "diagram", "batch"),
                        help="override the spec's executor (diagram: one Drake simulation per run)")
    parser.add_argument("--short", action="store_true", help="3 draws per case, T = 20 s")
    parser.add_argument("--out", default="results/monte_carlo")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    out = Path(args.out)
    try:
        spec = study(args.n, args.short, args.executor)
        state = run_sweep(spec, out / "runs.sqlite", workers=args.workers, scheduler=args.scheduler,
                          progress=not args.quiet)
    except ValueError as e:
        print(f"monte_carlo: {e}", file=sys.stderr)
        return 2
    print(write_report(out / "runs.sqlite", out), end="")
    print(f"{state['done']} runs done, {state['failed']} failed; results in {out.resolve()}")
    return 0 if state["failed"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
