"""A run advanced step by step while its inputs change from outside: co-simulation (the FMU).

:class:`CoSimulation` holds the hybrid state of an open-loop run (the torque-motor current
commands the valve) and advances it with :func:`model.system.advance`, the compiled path of
:func:`model.simulate`. Between two steps the inputs ``current`` and ``p1`` may change: each
change is a step at the current time through the inputs-that-change mechanism
(:func:`model.system.set_inputs`, :mod:`model.inputs`), so a run whose inputs follow a schedule
gives the same samples as :func:`model.simulate` with that schedule as ``Scenario.changes``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .aero import load_force
from .params import ServoParams
from .scenario import Scenario
from .system import advance, command, initial_mode, initial_state, make_context, set_inputs

INPUTS: dict[str, str] = {"current": "A", "p1": "Pa"}  # name -> SI unit
OUTPUTS: dict[str, str] = {"p2": "Pa", "y": "m", "theta": "rad", "F": "N", "current_out": "A"}
T_MAX = 3600.0  # s: the longest run a Scenario allows


class CoSimulation:
    """An open-loop run from ``t = 0`` with the current ``current`` (A), stepped by :meth:`step`."""

    def __init__(self, params: ServoParams, current: float = 0.0, start: str = "unpressurised") -> None:
        sc = Scenario(kind="current_step", current=current, initial_current=current, t_end=T_MAX, start=start)
        self.ctx = make_context(params, sc)
        self.t = 0.0
        self.x = initial_state(self.ctx)
        self.mode = initial_mode(self.x, self.ctx)
        self.h: float | None = None
        self.inputs: dict[str, float] = {"current": float(current), "p1": float(params.p1)}

    def set_inputs(self, **values: float) -> None:
        """New input values from now on (SI); an unchanged value changes nothing."""
        changed = {k: float(v) for k, v in values.items() if float(v) != self.inputs[k]}
        if changed:
            self.ctx = set_inputs(self.ctx, self.t, **changed)
            self.inputs.update(changed)
            self.h = None

    def step(self, dt: float) -> None:
        """Advance by ``dt`` seconds (through any end-stop events)."""
        if dt <= 0.0:
            return
        self.x, self.mode, _events, self.h = advance(self.ctx, self.x, self.mode, self.t, self.t + dt, self.h)
        self.t += dt

    def outputs(self) -> dict[str, float]:
        """p2 (Pa), y (m), theta (rad), F (N) and the armature current (A) now."""
        ctx, x = self.ctx, self.x
        theta = float(ctx.theta(x[1]))
        i_cmd, _sp, _ = command(self.t, x, ctx)
        current = x[4] if ctx.p.tau_tm > 0 else i_cmd
        out: dict[str, Any] = {"p2": x[0], "y": x[1], "theta": theta, "F": load_force(theta, ctx.p)}
        out["current_out"] = current
        return {k: float(np.asarray(v)) for k, v in out.items()}
