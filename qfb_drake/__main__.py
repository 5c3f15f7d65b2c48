"""``python -m qfb_drake``: the ``qfb`` command."""

import sys

from qfb_drake.apps.cli import main

sys.exit(main())
