"""Write models/<arm>.zrp.yaml, the zero-reference description of every registered arm (dev tool).

Each file is read off the arm's URDF at q = 0 by ``qfb_drake.robot.zero_reference.from_plant`` and
written by ``dumps`` (shortest round-trip floats; entries below 1e-14 written as 0).

    python tools/write_zero_reference.py          # rewrite the files
    python tools/write_zero_reference.py --check  # exit 1 if a file on disk is out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from qfb_drake.robot import zero_reference as zr  # noqa: E402
from qfb_drake.robot.arms import ARMS  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if any data file differs")
    args = parser.parse_args(argv)
    if args.check:
        stale = zr.stale_data_files()
        if stale:
            print("out of date (run python tools/write_zero_reference.py): " + ", ".join(stale))
        return 1 if stale else 0
    for arm in ARMS:
        path = zr.data_file(arm)
        path.write_text(zr.data_file_text(arm))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
