"""Turning model results into JSON, CSV and MATLAB files: one place for every output format.

Every export carries two versions (:func:`versions`): :data:`FORMAT_VERSION`, the layout of the
export (bumped when a key or a column is renamed, moved or removed), and
:data:`model.MODEL_VERSION`, what the model computes. JSON has them as top-level keys
``format_version`` and ``model_version``; CSV as a first comment line
``# apu-servo format_version=1 model_version=2`` (``pandas.read_csv(..., comment="#")`` and
``numpy.loadtxt`` skip it); a MAT file as the scalar variables ``format_version`` and
``model_version``, beside its ``units``, ``params`` and ``scenario`` structs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import struct
from typing import Any

import numpy as np

from model.params import ServoParams, error_line, field_meta
from model.results import SERIES
from model.version import MODEL_VERSION

__all__ = [
    "FORMAT_VERSION",
    "csv_comment",
    "error_line",
    "f32_body",
    "f32_decode",
    "jsonable",
    "mat_bytes",
    "result_mat",
    "result_payload",
    "rows_csv",
    "series_csv",
    "stamped",
    "versions",
]

FORMAT_VERSION: int = 1
"""Version of the export layout (JSON keys, CSV columns and comment line, MAT variables)."""


def versions() -> dict[str, int]:
    """The format and model versions every export carries.

    >>> sorted(versions())
    ['format_version', 'model_version']
    """
    return {"format_version": FORMAT_VERSION, "model_version": MODEL_VERSION}


def stamped(payload: dict[str, Any]) -> dict[str, Any]:
    """A JSON export's body with the versions first."""
    return {**versions(), **payload}


def csv_comment() -> str:
    """The first line of every CSV export: ``# apu-servo format_version=1 model_version=2``."""
    return "# apu-servo " + " ".join(f"{k}={v}" for k, v in versions().items()) + "\n"


def jsonable(obj: Any) -> Any:
    """Recursively convert numpy values and non-finite floats (NaN -> None) for JSON."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def series_csv(series: dict[str, Any], units: dict[str, str]) -> str:
    """A CSV table, one column per series, units in the header (``p2 [Pa]``), after the
    versions' comment line."""
    names = list(series)
    buf = io.StringIO()
    buf.write(csv_comment())
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f"{n} [{units.get(n, '')}]" for n in names])
    cols = [np.asarray(series[n], dtype=float) for n in names]
    for row in zip(*cols, strict=True):
        w.writerow(["" if not math.isfinite(v) else repr(float(v)) for v in row])
    return buf.getvalue()


def column_unit(name: str) -> str | None:
    """The SI unit of a study column: a parameter's (``d1`` -> m), a metric's (``p2.final_value``
    -> Pa, ``theta.settling_time_2pct`` -> s, ``y.overshoot_pct`` -> %), None for the others."""
    if name == "t_end":
        return "s"
    if "." in name:
        series, metric = name.split(".", 1)
        if metric.endswith("_pct"):
            return "%"
        if "time" in metric or metric == "t63":
            return "s"
        if metric in ("initial_value", "final_value", "peak") and series in SERIES:
            return SERIES[series][0]
        return None
    unit = field_meta(ServoParams, name).get("unit") if name in ServoParams.model_fields else None
    return None if unit in (None, "1") else str(unit)


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """A CSV table of study rows (one per case), after the versions' comment line: the case index
    first, then the union of the columns in first-seen order, each with its SI unit in the header
    (``d1 [m]``, ``p2.settling_time_2pct [s]``)."""
    cols: list[str] = ["case"]
    for r in rows:
        for k in r:
            if k != "series" and k not in cols:
                cols.append(k)
    buf = io.StringIO()
    buf.write(csv_comment())
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c if column_unit(c) is None else f"{c} [{column_unit(c)}]" for c in cols])
    for r in rows:
        w.writerow(["" if jsonable(r.get(c)) is None else jsonable(r.get(c)) for c in cols])
    return buf.getvalue()


def mat_bytes(
    series: dict[str, Any],
    metrics: dict[str, Any] | None = None,
    *,
    units: dict[str, str] | None = None,
    params: dict[str, Any] | None = None,
    scenario: dict[str, Any] | None = None,
) -> bytes:
    """A MATLAB .mat file (v5): one variable per series, the scalars ``format_version`` and
    ``model_version``, and the structs ``metrics``, ``units`` (each series's SI unit),
    ``display_units``, ``params`` (SI, what produced the run) with ``param_units``, and ``scenario``
    (SI). Nulls are NaN (an absent text is ''), nested dicts are nested structs, lists of
    dicts are struct arrays."""
    from scipy.io import savemat

    data: dict[str, Any] = {k: np.asarray(v, dtype=float) for k, v in series.items()}
    data.update(versions())
    if metrics:
        data["metrics"] = {s: _mat_struct(m) for s, m in metrics.items()}
    if units is not None:
        data["units"] = {k: units.get(k, "") for k in series}
        data["display_units"] = {k: SERIES[k][1] if k in SERIES else units.get(k, "") for k in series}
    if params is not None:
        data["params"] = _mat_value(params)
        data["param_units"] = {
            k: str(field_meta(ServoParams, k).get("unit", ""))
            for k in params
            if k in ServoParams.model_fields
        }
    if scenario is not None:
        data["scenario"] = _mat_value(scenario)
    buf = io.BytesIO()
    savemat(buf, data, do_compression=True)  # type: ignore[arg-type]  # scipy writes file objects too
    return buf.getvalue()


def result_mat(result: Any, names: list[str] | None = None) -> bytes:
    """A simulation as a MAT file (:func:`mat_bytes`) with its units, params and scenario."""
    names = list(result.series) if names is None else [n for n in names if n != "t"]
    return mat_bytes(
        {"t": result.t, **{k: result.series[k] for k in names}},
        {k: m.to_dict() for k, m in result.metrics.items()},
        units=result.units,
        params=None if result.params is None else result.params.model_dump(),
        scenario=None if result.scenario is None else result.scenario.model_dump(mode="json"),
    )


def _mat_struct(m: dict[str, Any]) -> dict[str, Any]:
    """A metrics dict as MATLAB takes it: null as NaN, an absent reason as '', detail nested."""
    out: dict[str, Any] = {}
    for k, v in m.items():
        if isinstance(v, dict):
            out[k] = _mat_struct(v)
        elif v is None:
            out[k] = "" if k == "reason" else ({} if k == "detail" else np.nan)
        else:
            out[k] = v
    return out


def _mat_value(v: Any) -> Any:
    """A JSON-like value as savemat writes it: dict -> struct, list of dicts -> struct array,
    None -> NaN, numbers and text as they are."""
    if isinstance(v, dict):
        return {str(k): _mat_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, dict) for x in v):
            arr = np.empty(len(v), dtype=object)
            for j, x in enumerate(v):
                arr[j] = _mat_value(x)
            return arr
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return np.asarray(v, dtype=float)
        return np.asarray([_mat_value(x) for x in v], dtype=object)
    if v is None:
        return np.nan
    return v


def result_payload(result: Any, series: list[str] | None = None) -> dict[str, Any]:
    """The JSON body of a simulation: the versions, params, scenario, units, series and metrics."""
    return stamped(jsonable(result.to_dict(series)))


F32_MEDIA_TYPE = "application/x-apu-f32"
"""The media type of :func:`f32_body`."""


def f32_body(result: Any, series: list[str] | None, extra: dict[str, Any]) -> bytes:
    """A compact binary body of a simulation: what a plot needs, a tenth of the JSON's bytes.

    Layout: a little-endian uint32 ``n`` (the length of the header), ``n`` bytes of UTF-8 JSON
    (padded with spaces to a multiple of 4), then one little-endian float32 array per series of
    ``header["series"]``, each ``header["n"]`` samples, in that order (NaN where the JSON has
    null). The header is the JSON body without its series: the versions, params, scenario,
    units, display units, metrics, events, plus ``extra`` (the run's reference, solver stats).

    >>> import struct, types
    >>> r = types.SimpleNamespace(t=np.array([0.0, 1.0]), series={"p2": np.array([1.0, 2.0])},
    ...     to_dict=lambda s: {"series": {"t": [0.0, 1.0], "p2": [1.0, 2.0]}, "units": {}})
    >>> body = f32_body(r, ["p2"], {"run": "x"})
    >>> header, cols = f32_decode(body)
    >>> header["series"], header["n"], cols["p2"].tolist()
    (['t', 'p2'], 2, [1.0, 2.0])
    """
    names = ["t", *(list(result.series) if series is None else [s for s in series if s != "t"])]
    head = {k: v for k, v in result.to_dict([]).items() if k != "series"}
    head = stamped(jsonable({**head, **extra}))
    head["units"] = {k: SERIES[k][0] for k in names}
    head["display_units"] = {k: SERIES[k][1] for k in names}
    head["series"] = names
    head["n"] = len(result.t)
    text = json.dumps(head, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    cols = [np.asarray(result.t if k == "t" else result.series[k], dtype="<f4") for k in names]
    return struct.pack("<I", len(text)) + text + b"".join(c.tobytes() for c in cols)


def f32_decode(body: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and the float32 columns of an :func:`f32_body` (a client's reader, for tests)."""
    (n,) = struct.unpack_from("<I", body, 0)
    head = json.loads(body[4 : 4 + n])
    m = head["n"]
    cols = {
        k: np.frombuffer(body, dtype="<f4", count=m, offset=4 + n + 4 * m * i)
        for i, k in enumerate(head["series"])
    }
    return head, cols
