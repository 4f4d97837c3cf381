"""``apu-servo fmu`` and ``GET /api/fmu``: the model as an FMI 2.0 co-simulation FMU (pythonfmu).

The FMU holds the slave script (``server/fmu_slave.py``) and the parameters it was built with
(preset and overrides, SI); the target tool runs it in a Python that has ``pythonfmu`` and
``apu-servo`` installed (docs/tools.md). Its inputs change during a run through the model's
inputs-that-change mechanism (:mod:`model.cosim`).
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import threading
from pathlib import Path

from model.cosim import INPUTS, OUTPUTS
from model.params import ServoParams, field_meta
from model.results import SERIES

from .serialize import versions

SLAVE = Path(__file__).with_name("fmu_slave.py")
CONFIG = "apu_servo_params.json"
# the parameters the FMU exposes (the main physical ones); the others are fixed at the build's values
PARAMETERS: tuple[str, ...] = ("d1", "d2", "lc0", "V", "T2", "C1", "A1", "my", "ky", "preload", "By", "Fc")
_LOCK = threading.Lock()  # the builder imports the script and edits sys.path: one build at a time


def _config(params: ServoParams, current: float) -> dict[str, object]:
    units = {n: str(field_meta(ServoParams, n)["unit"]) for n in PARAMETERS}
    return {
        **versions(),
        "params": params.model_dump(),
        "exposed": list(PARAMETERS),
        "units": units,
        "current": current,
        "inputs": {
            n: f"{'torque-motor current' if n == 'current' else 'supply pressure, absolute'} [{u}]"
            for n, u in INPUTS.items()
        },
        "outputs": {
            n: f"{SERIES['current' if n == 'current_out' else n][2]} [{u}]" for n, u in OUTPUTS.items()
        },
    }


def build_fmu(params: ServoParams, dest: Path, current: float = 0.0) -> Path:
    """Write the FMU of ``params`` to ``dest`` (a ``.fmu`` path) and return it."""
    from pythonfmu.builder import FmuBuilder

    dest = Path(dest)
    if dest.suffix != ".fmu":
        raise ValueError(f"-o {dest}: an FMU file name ends in .fmu")
    with _LOCK, tempfile.TemporaryDirectory(prefix="apu-servo-fmu-") as tmp:
        work = Path(tmp)
        script = work / "apu_servo_fmu.py"
        shutil.copy2(SLAVE, script)
        cfg = work / "files" / CONFIG
        cfg.parent.mkdir()
        cfg.write_text(json.dumps(_config(params, current)))
        try:
            FmuBuilder.build_FMU(script, dest=dest, project_files=[cfg])
        finally:
            while str(work) in sys.path:
                sys.path.remove(str(work))
            sys.modules.pop("apu_servo_fmu", None)
    return dest


def fmu_bytes(params: ServoParams, current: float = 0.0) -> bytes:
    """The FMU of ``params`` as bytes (the download of ``GET /api/fmu``)."""
    with tempfile.TemporaryDirectory(prefix="apu-servo-fmu-out-") as tmp:
        return build_fmu(params, Path(tmp) / "apu_servo.fmu", current).read_bytes()
