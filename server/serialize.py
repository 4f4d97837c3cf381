"""Turning model results into JSON, CSV and MATLAB files: one place for every output format."""

from __future__ import annotations

import csv
import io
import math
from typing import Any

import numpy as np

from model.params import error_line

__all__ = ["error_line", "jsonable", "mat_bytes", "result_payload", "rows_csv", "series_csv"]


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
    """A CSV table, one column per series, units in the header (``p2 [Pa]``)."""
    names = list(series)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f"{n} [{units.get(n, '')}]" for n in names])
    cols = [np.asarray(series[n], dtype=float) for n in names]
    for row in zip(*cols, strict=True):
        w.writerow(["" if not math.isfinite(v) else repr(float(v)) for v in row])
    return buf.getvalue()


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """A CSV table of study rows (one per case); the column set is the union, in first-seen order."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k != "series" and k not in cols:
                cols.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if jsonable(r.get(c)) is None else jsonable(r.get(c)) for c in cols])
    return buf.getvalue()


def mat_bytes(series: dict[str, Any], metrics: dict[str, Any] | None = None) -> bytes:
    """A MATLAB .mat file (v5) with one variable per series and a ``metrics`` struct."""
    from scipy.io import savemat

    data: dict[str, Any] = {k: np.asarray(v, dtype=float) for k, v in series.items()}
    if metrics:
        data["metrics"] = {
            s: {k: (np.nan if v is None else v) for k, v in m.items()} for s, m in metrics.items()
        }
    buf = io.BytesIO()
    savemat(buf, data, do_compression=True)  # type: ignore[arg-type]  # scipy writes file objects too
    return buf.getvalue()


def result_payload(result: Any, series: list[str] | None = None) -> dict[str, Any]:
    """The JSON body of a simulation: params, scenario, units, series and metrics."""
    return jsonable(result.to_dict(series))
