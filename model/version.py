"""The model's version: the one home of :data:`MODEL_VERSION`.

Bump it when what a preset computes changes (a new term in an equation, a recalibrated default,
a changed integrator default), not for a refactoring that keeps every output to 1e-12 relative.
Every export carries it (with the export's format version, ``server.serialize.FORMAT_VERSION``),
so that results from before and after such a change can be told apart. CHANGELOG.md names the
change of each version.

>>> MODEL_VERSION >= 1
True
"""

from __future__ import annotations

MODEL_VERSION: int = 2
"""Version of what the presets compute: 1 is the model of release 0.1.0; 2 adds the paper's
uncapped curtain (``nozzle_area``), the series bore limit of the ``physical`` preset, the load
models and the adiabatic chamber, Eq. 8 under the chamber in force, and step metrics that say
whether a signal settled (CHANGELOG.md)."""
