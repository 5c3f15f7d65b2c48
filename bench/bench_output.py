"""What every benchmark writes beside its numbers: the machine it ran on, and the JSON file."""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def machine() -> dict:
    """Versions, cores, load average and date of this run."""
    return {"python": platform.python_version(), "numpy": np.__version__,
            "drake": importlib.metadata.version("drake"), "machine": platform.machine(),
            "cpus": os.cpu_count(), "load_average": os.getloadavg(),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def write_result(path, result: dict) -> None:
    """``result`` as indented JSON into ``path`` (its folder made), and say so."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
