"""The FMI 2.0 co-simulation slave of the FMU that ``apu-servo fmu`` writes (pythonfmu).

This file is copied into the FMU with ``apu_servo_params.json`` (the parameters it was built
with). It runs in the target tool's Python, which needs ``pythonfmu`` and ``apu-servo``
installed: the physics is :class:`model.cosim.CoSimulation`, the model's compiled path.

Inputs (continuous, SI): ``current`` (A), ``p1`` (Pa, absolute). Outputs: ``p2`` (Pa, absolute),
``y`` (m), ``theta`` (rad), ``F`` (N), ``current_out`` (A, the armature's). Parameters (fixed,
SI): the main physical ones, their start values those of the build.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

CONFIG = "apu_servo_params.json"


class ApuServo(Fmi2Slave):  # type: ignore[misc]  # pythonfmu has no type information
    author = "apu-servo"
    description = "APU pneumatic servo valve: torque motor, flapper valve, chamber, actuator, linkage, plate"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        cfg = json.loads((Path(self.resources) / CONFIG).read_text())
        self._base: dict[str, Any] = cfg["params"]
        self._exposed: list[str] = list(cfg["exposed"])
        units: dict[str, str] = cfg["units"]
        self._sim: Any = None
        self.current = float(cfg["current"])
        self.p1 = float(self._base["p1"])
        for name, text in cfg["inputs"].items():
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous,
                    description=text,
                )
            )
        for name, text in cfg["outputs"].items():
            setattr(self, name, 0.0)
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.continuous,
                    description=text,
                )
            )
        for name in self._exposed:
            setattr(self, name, float(self._base[name]))
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    description=f"[{units[name]}]",
                )
            )

    def exit_initialization_mode(self) -> None:
        from model import ServoParams
        from model.cosim import CoSimulation

        values = {**self._base, **{n: getattr(self, n) for n in self._exposed}, "p1": self.p1}
        self._sim = CoSimulation(ServoParams(**values), current=self.current)
        self._publish()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._sim.set_inputs(current=self.current, p1=self.p1)
        self._sim.step(step_size)
        self._publish()
        return True

    def _publish(self) -> None:
        for name, value in self._sim.outputs().items():
            setattr(self, name, value)
