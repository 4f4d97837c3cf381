"""GET /api/params: defaults, units, display units, bounds, descriptions and presets."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from fastapi import APIRouter

from model import Scenario, ServoParams
from model.params import PRESET_DESCRIPTIONS, PRESETS, parameter_table
from model.results import SERIES

from ..schemas import ParamsOut
from ..serialize import jsonable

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
    series = {k: {"unit": u, "display_unit": d, "description": text} for k, (u, d, text) in SERIES.items()}
    return jsonable(
        {
            "parameters": parameter_table(ServoParams),
            "presets": presets,
            "series": series,
            "scenario_schema": Scenario.model_json_schema(),
        }
    )


@router.get("/api/params", response_model=ParamsOut, summary="Parameters, presets and series")
def params() -> dict[str, Any]:
    """Every parameter with its SI default, unit, display unit, range and description; the presets;
    the series with their units; the JSON schema of a scenario."""
    return _table()
