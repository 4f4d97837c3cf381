"""GET /api/params: defaults, units, display units, bounds, groups, descriptions and presets, and
the model's lists the page needs (scenario kinds, solver methods, static curves, the paper's
studies), each read from its one home in model/."""

from __future__ import annotations

import typing
from functools import lru_cache
from typing import Any

from fastapi import APIRouter

from model import Scenario, ServoParams
from model.params import GROUPS, PRESET_DESCRIPTIONS, PRESETS, parameter_table
from model.results import series_table
from model.scenario import Controller, Solver
from model.static import CURVES
from model.sweeps import PAPER_STUDIES

from ..schemas import ParamsOut
from ..serialize import jsonable, versions

router = APIRouter(tags=["params"])


@lru_cache(maxsize=1)
def _table() -> dict[str, Any]:
    presets = {
        name: {
            "description": PRESET_DESCRIPTIONS.get(name, ""),
            "overrides": jsonable(over),
            "values": jsonable(ServoParams.preset(name).model_dump()),
        }
        for name, over in PRESETS.items()
    }
    return jsonable(
        {
            "parameters": parameter_table(ServoParams),
            "groups": list(GROUPS),
            "presets": presets,
            "series": series_table(),
            "scenario_schema": Scenario.model_json_schema(),
            "controller": parameter_table(Controller),
            "scenario_kinds": list(typing.get_args(Scenario.model_fields["kind"].annotation)),
            "solver_methods": list(typing.get_args(Solver.model_fields["method"].annotation)),
            "static_curves": list(CURVES),
            "versions": versions(),
            "paper_studies": {
                name: {"values": list(s["values"]), "hold": list(s["hold"]), "reference": s["reference"]}
                for name, s in PAPER_STUDIES.items()
            },
        }
    )


@router.get("/api/params", response_model=ParamsOut, summary="Parameters, presets and series")
def params() -> dict[str, Any]:
    """Every parameter with its SI default, unit, display unit, display conversion
    (``display = si * display_scale + display_offset``), range, group and description; the
    groups in their order; the presets; the series with their units and display conversion; the
    JSON schema of a scenario and the controller's fields; the scenario kinds, solver methods and
    static curves; the paper's Section 4.2 studies (values in SI, what is held)."""
    return _table()
