"""apu-servo's model: the physics and numerics of the APU pneumatic servo valve.

Pure numerics (numpy, scipy, pydantic for the parameters); it never imports the server.

>>> from model import ServoParams, Scenario, simulate
>>> r = simulate(ServoParams(), Scenario(kind="feedforward_step", target="80 deg", t_end=3.0))
>>> r.metrics["p2"].settling_time_2pct  # the paper's response time, s  # doctest: +SKIP
"""

from .metrics import StepMetrics, step_metrics
from .params import PRESETS, ServoParams
from .results import SERIES, SimResult
from .scenario import Controller, Profile, Scenario, Solver
from .system import ModelError, Simulation, feedforward_current, iter_simulation, simulate
from .version import MODEL_VERSION

__all__ = [
    "MODEL_VERSION",
    "PRESETS",
    "SERIES",
    "Controller",
    "ModelError",
    "Profile",
    "Scenario",
    "ServoParams",
    "SimResult",
    "Simulation",
    "Solver",
    "StepMetrics",
    "feedforward_current",
    "iter_simulation",
    "simulate",
    "step_metrics",
]
