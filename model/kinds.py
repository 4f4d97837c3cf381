"""The scenario kinds and the profile shapes: one table each, and their numbers on the compiled path.

A scenario's command comes from its *law*, one row of :data:`LAWS`: the kind (``Scenario.kind``),
for a ``profile`` also what it drives (``profile.of``), and flags that the rest of the model reads
instead of the kind's name or number:

``closed_loop``
    the law gives a setpoint that the PID follows (else it gives the current itself);
``time_dependent``
    the command moves with time other than at ``t_step`` (a profile): the compiled integrator
    then adds the time derivative to its Jacobian;
``has_target``
    the law uses ``target``: the feed-forward current that holds it must exist (checked by
    :func:`model.system.make_context`) and is computed once per run;
``requires``
    the scenario fields the kind cannot run without;
``imposes_p2``
    the law imposes the chamber pressure (the paper's actuator test, its Fig. 10): the chamber
    state follows the profile exactly (dp2/dt is the profile's derivative, p2(0) its start), the
    valve and the torque motor play no part and the current is 0.

Each law is implemented twice, as everything on the compiled path: :func:`model.system.command`
dispatches on ``Scenario.law`` to its function in ``model.system._LAWS``, and the compiled twin
:func:`model.compiled.law_value` on the law's number. A new kind therefore touches three files:
its row here (and its name in :data:`ScenarioKind`), its law in ``model/system.py`` and its twin
in ``model/compiled.py``. The ``Scenario.kind`` field, the CLI's choices and the API schema follow
the :data:`ScenarioKind` literal.

This module is pure Python (no numba); the compiled path reads its numbers, so it is one of the
sources the compiled cache is keyed on (:mod:`model._jit`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, get_args

ScenarioKind = Literal["feedforward_step", "angle_step", "current_step", "profile", "actuator_test"]
ProfileShape = Literal["ramp", "sine", "table"]
ProfileOf = Literal["current", "setpoint", "p2"]


@dataclass(frozen=True)
class Law:
    """One command law: the kind (and profile target) it serves and its flags."""

    name: str
    kind: str
    of: str | None  # profile.of for the profile laws, None where the kind alone decides
    closed_loop: bool
    time_dependent: bool
    has_target: bool
    requires: tuple[str, ...]
    description: str
    imposes_p2: bool = False

    @property
    def number(self) -> int:
        """The law's number on the compiled path (its row in :data:`LAWS`)."""
        return _NUMBERS[self.name]


LAWS: tuple[Law, ...] = (
    Law(
        "feedforward_step", "feedforward_step", None, False, False, True, (),
        "The paper's dynamic study: open loop, the current steps at t_step to the feed-forward "
        "current that statically holds `target` against spring, preload and load.",
    ),
    Law(
        "angle_step", "angle_step", None, True, False, True, (),
        "Closed loop: the feed-forward of `target` plus a PID law on the angle error (derivative "
        "on the measured angle, integrator clamped while the current saturates), current limited "
        "to 0..i_max; the initial current holds until t_step.",
    ),
    Law(
        "current_step", "current_step", None, False, False, False, ("current",),
        "Open loop, the current steps at t_step to `current`.",
    ),
    Law(
        "profile_current", "profile", "current", False, True, False, ("profile",),
        "Open loop, the current follows the profile (ramp, sine or table).",
    ),
    Law(
        "profile_setpoint", "profile", "setpoint", True, True, False, ("profile",),
        "Closed loop, the setpoint follows the profile; the PID and feed-forward of angle_step.",
    ),
    Law(
        "actuator_test", "actuator_test", "p2", False, True, False, ("profile",),
        "The paper's actuator test (Fig. 10): p2 imposed by a profile of p2 (ramp, sine or "
        "table), the actuator, linkage and plate alone under the load; the current is 0.",
        imposes_p2=True,
    ),
)  # fmt: skip


_NUMBERS = {law.name: j for j, law in enumerate(LAWS)}
LAW_FEEDFORWARD_STEP = _NUMBERS["feedforward_step"]
LAW_ANGLE_STEP = _NUMBERS["angle_step"]
LAW_CURRENT_STEP = _NUMBERS["current_step"]
LAW_PROFILE_CURRENT = _NUMBERS["profile_current"]
LAW_PROFILE_SETPOINT = _NUMBERS["profile_setpoint"]
LAW_ACTUATOR_TEST = _NUMBERS["actuator_test"]

SHAPES: tuple[str, ...] = get_args(ProfileShape)
SHAPE_RAMP = SHAPES.index("ramp")
SHAPE_SINE = SHAPES.index("sine")
SHAPE_TABLE = SHAPES.index("table")


def _check() -> None:
    names = [law.name for law in LAWS]
    kinds = {law.kind for law in LAWS}
    problems = []
    if len(_NUMBERS) != len(names):
        problems.append(f"law names repeat: {names}")
    if kinds != set(get_args(ScenarioKind)):
        problems.append(
            f"the laws serve {sorted(kinds)}, ScenarioKind lists {sorted(get_args(ScenarioKind))}"
        )
    for kind in kinds:
        ofs = [law.of for law in LAWS if law.kind == kind]
        if ofs != [None] and (
            None in ofs or len(set(ofs)) != len(ofs) or not set(ofs) <= set(get_args(ProfileOf))
        ):
            problems.append(f"{kind}: one law, or one per profile.of it accepts, not {ofs}")
    if problems:
        raise RuntimeError("model.kinds: " + "; ".join(problems))


_check()


def required_fields(kind: str) -> tuple[str, ...]:
    """The scenario fields a ``kind`` cannot run without (its laws' ``requires``)."""
    return tuple(dict.fromkeys(name for law in LAWS if law.kind == kind for name in law.requires))


@lru_cache(maxsize=32)
def law_for(kind: str, of: str | None = None) -> Law:
    """The law of a scenario of ``kind`` (``of``: its profile's target, for a profile)."""
    for law in LAWS:
        if law.kind == kind and (law.of is None or law.of == of):
            return law
    accepted = [law.of for law in LAWS if law.kind == kind and law.of is not None]
    if accepted:
        raise ValueError(f"kind = {kind!r} takes a profile of {' or '.join(accepted)}, not of = {of!r}")
    raise ValueError(
        f"kind = {kind!r} (of = {of!r}) has no law; allowed: {', '.join(get_args(ScenarioKind))}"
    )
