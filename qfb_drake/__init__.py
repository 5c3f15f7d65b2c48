"""qfb_drake: J. S.-C. Yuan's quaternion-feedback resolved-motion control (1988) as Drake systems.

Entry points: :func:`simulate` (run a :class:`SimulationConfig`), :func:`build_diagram`
(the Diagram alone), the LeafSystems in :mod:`qfb_drake.systems`, the quaternion mathematics in
:mod:`qfb_drake.core.quaternion`, and the ``qfb`` command (:mod:`qfb_drake.apps.cli`).
"""

from qfb_drake.core.choices import FeedbackForm, JointLevel, Law, SignPolicy
from qfb_drake.run.config import CircleConfig, SimulationConfig, load_yaml
from qfb_drake.run.diagram import build_diagram
from qfb_drake.run.simulate import SimulationResult, simulate

__all__ = [
    "CircleConfig", "FeedbackForm", "JointLevel", "Law", "SignPolicy", "SimulationConfig",
    "SimulationResult", "build_diagram", "load_yaml", "simulate",
]
from qfb_drake.run.config import distribution_version  # noqa: E402

__version__ = distribution_version("qfb_drake")
