"""The hybrid modes of the piston and their events: data that both integration paths iterate over.

Modes
-----
``FREE``: off the stops, the full Eq. 9. ``LOW`` / ``HIGH``: held on the closed / open stop, the
mechanics frozen (``moves`` False) until the net force away from the stop exceeds the static
friction. ``STUCK`` (only under a friction that sticks, ``friction = "stick_slip"``: the modes and
events marked ``sticking``): held mid-stroke by the static friction, entered where the sliding
piston's speed falls into the band ``|v| < STICK_BAND * v_smooth`` of the smoothed sign (v := 0
there, the rest rule decides: stuck if ``|F_net| <= F_static``, else free again), left when
``|F_net|`` exceeds ``F_static``. Under that friction a mode marked ``kick`` (``FREE``) is entered
at the band's edge: a piston slower than ``STICK_BAND * v_smooth`` starts at that speed in the
direction of its net force (Karnopp's band as the stuck zone: the free piston always starts
outside it, and the stick events watch its re-entry; the momentum given, ``my * 1.5 mm/s`` in the
physical preset, is negligible). A mode that holds has a *rest condition*
``rest_y * y + rest_stroke * stroke <= 0``
(on its stop); :func:`model.system.initial_mode` (and its compiled twin) gives a piston at rest
the first holding mode whose rest condition holds and none of whose events would fire at once,
else ``FREE``.

Events
------
Each row of :data:`EVENTS` is watched in one mode: its guard is the linear form

    g(x) = y * y + net * F_net(x) + stroke * stroke + fstatic * F_static + v * v
           + band * STICK_BAND * v_smooth

(``F_net`` the drive force of :func:`model.actuator.drive_force`, ``F_static`` the static
friction), it fires where g crosses zero in ``direction`` (scipy's convention, +1 rising), is
terminal, and resets the state: ``impact`` (a fraction of the stroke) puts the piston there with
v = 0 (an inelastic impact), ``halt`` sets v = 0 where it is, NaN and False leave the state
alone; the next mode is ``to``, or the rest rule where ``to`` is ``REST``. A row marked
``sticking`` (and a mode so marked) is watched only under a friction that sticks. The drivers
(:class:`model.system.ScipyRun`,
:func:`model.compiled.integrate_chunk`) loop over the present mode's rows; neither knows how many
modes there are. A mode with its own events (friction that sticks mid-stroke, say) is a row in
:data:`MODES` and rows in :data:`EVENTS`, plus its guard terms where the linear form does not
cover them.

Pure Python: :mod:`model.system` (the scipy path) and :mod:`model.compiled` (the compiled path)
both read these values, so this module is one of the sources numba's cache is keyed on
(:mod:`model._jit`); the arrays below are the tables as the compiled code reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Mode:
    name: str
    moves: bool  # the mechanics (y, v) integrate; False: frozen on a stop
    rest_y: float = math.nan  # rest condition rest_y * y + rest_stroke * stroke <= 0 (NaN: none)
    rest_stroke: float = math.nan
    sticking: bool = False  # only under a friction that sticks (friction = "stick_slip")
    kick: bool = False  # entered under a friction that sticks: |v| >= the stick band (see above)


@dataclass(frozen=True)
class Event:
    name: str  # as logged
    mode: int  # the mode it is watched in
    direction: int
    y: float = 0.0
    net: float = 0.0
    stroke: float = 0.0
    fstatic: float = 0.0
    impact: float = math.nan  # y := impact * stroke, v := 0 at the event (NaN: no reset)
    to: int = -1  # the next mode (REST: the rest rule decides)
    v: float = 0.0
    band: float = 0.0  # times STICK_BAND * v_smooth
    halt: bool = False  # v := 0 at the event, y unchanged
    sticking: bool = False  # watched only under a friction that sticks


MODES: tuple[Mode, ...] = (
    Mode("free", True, kick=True),
    Mode("closed stop", False, rest_y=1.0, rest_stroke=0.0),  # y <= 0
    Mode("open stop", False, rest_y=-1.0, rest_stroke=1.0),  # y >= stroke
    Mode("stuck", False, rest_y=0.0, rest_stroke=0.0, sticking=True),  # anywhere (after the stops)
)
FREE, LOW, HIGH, STUCK = (
    next(j for j, m in enumerate(MODES) if m.name == n) for n in ("free", "closed stop", "open stop", "stuck")
)
REST = -1
# the stick band in units of v_smooth: the smoothed sign tanh(v / v_smooth) is 0.995 at its edge,
# so the sliding friction is Coulomb's outside it and the band is where the sticking law rules
STICK_BAND = 3.0

EVENTS: tuple[Event, ...] = (
    Event("closed stop", FREE, -1, y=1.0, impact=0.0),  # y falls through 0
    Event("open stop", FREE, 1, y=1.0, stroke=-1.0, impact=1.0),  # y rises through the stroke
    Event("leaves closed stop", LOW, 1, net=1.0, fstatic=-1.0, to=FREE),  # F_net > F_static
    Event("leaves open stop", HIGH, 1, net=-1.0, fstatic=-1.0, to=FREE),  # -F_net > F_static
    # sliding up, v falls into the stick band; sliding down, v rises into it
    Event("sticks", FREE, -1, v=1.0, band=-1.0, halt=True, sticking=True),
    Event("sticks", FREE, 1, v=1.0, band=1.0, halt=True, sticking=True),
    Event("slips", STUCK, 1, net=1.0, fstatic=-1.0, to=FREE),  # F_net > F_static
    Event("slips", STUCK, 1, net=-1.0, fstatic=-1.0, to=FREE),  # -F_net > F_static
)
EVENT_NAMES = tuple(e.name for e in EVENTS)


def events_of(mode: int) -> tuple[int, ...]:
    """The rows of :data:`EVENTS` watched in ``mode``."""
    return tuple(j for j, e in enumerate(EVENTS) if e.mode == mode)


# the tables as the compiled code reads them
MODE_MOVES = np.array([m.moves for m in MODES])
MODE_REST = np.array([[m.rest_y, m.rest_stroke] for m in MODES])
MODE_STICKING = np.array([m.sticking for m in MODES])
MODE_KICK = np.array([m.kick for m in MODES])
EV_MODE = np.array([e.mode for e in EVENTS], dtype=np.int64)
EV_DIR = np.array([e.direction for e in EVENTS], dtype=np.int64)
EV_COEF = np.array([[e.y, e.net, e.stroke, e.fstatic, e.v, e.band] for e in EVENTS])
EV_IMPACT = np.array([e.impact for e in EVENTS])
EV_HALT = np.array([e.halt for e in EVENTS])
EV_STICKING = np.array([e.sticking for e in EVENTS])
EV_TO = np.array([e.to for e in EVENTS], dtype=np.int64)

# the chatter guard: a run stops with an error past MAX_SEGMENTS segments, or past MAX_STALLS
# segments in a row that each last less than STALL_TIME
MAX_SEGMENTS = 2000
MAX_STALLS = 50
STALL_TIME = 1e-9  # s
EVENT_TOL = 1e-12  # s, how closely an event is located on the step's dense output
