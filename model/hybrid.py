"""The hybrid modes of the piston and the numbers both integration paths share.

``FREE``: off the stops, the full Eq. 9. ``LOW`` / ``HIGH``: held on the closed / open stop, the
mechanics frozen until the net force away from the stop exceeds the static friction.

Pure Python: :mod:`model.system` (the scipy path) and :mod:`model.compiled` (the compiled path)
both read these values, so this module is one of the sources numba's cache is keyed on
(:mod:`model._jit`).
"""

from __future__ import annotations

FREE, LOW, HIGH = 0, 1, 2
MODE_NAMES = ("free", "closed stop", "open stop")

EVENT_NAMES = ("closed stop", "open stop", "leaves closed stop", "leaves open stop")

# the chatter guard: a run stops with an error past MAX_SEGMENTS segments, or past MAX_STALLS
# segments in a row that each last less than STALL_TIME
MAX_SEGMENTS = 2000
MAX_STALLS = 50
STALL_TIME = 1e-9  # s
EVENT_TOL = 1e-12  # s, how closely an event is located on the step's dense output
