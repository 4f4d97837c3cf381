"""The ``apu-servo`` command line: serve, simulate, static, sweep, params, reproduce.

Bad input exits with status 2 and one line on stderr naming the field, the value and the range.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, get_args

from pydantic import ValidationError

from .serialize import error_line, jsonable, mat_bytes, result_payload, rows_csv, series_csv, stamped


def _kv(items: list[str] | None, flag: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"{flag} {item!r}: expected NAME=VALUE, e.g. {flag} d1=0.75mm")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _params(args: argparse.Namespace) -> Any:
    from model import ServoParams

    overrides = _kv(args.set, "--set")
    for k in overrides:
        if k not in ServoParams.model_fields:
            raise ValueError(f"--set {k}: not a parameter (see `apu-servo params` or GET /api/params)")
    return ServoParams.preset(args.preset, **overrides)


def _scenario(args: argparse.Namespace) -> Any:
    from model import Scenario

    d: dict[str, Any] = {"kind": args.scenario}
    for name in ("target", "current", "t_end", "start", "initial_current", "t_step"):
        v = getattr(args, name, None)
        if v is not None:
            d[name] = v
    gains = {k: getattr(args, k) for k in ("kp", "ki", "kd") if getattr(args, k, None) is not None}
    if gains:
        d["controller"] = gains
    if args.method:
        d["solver"] = {"method": args.method}
    if args.profile:
        d["profile"] = json.loads(args.profile)
    if getattr(args, "fault", None):
        d["faults"] = list(args.fault)  # 'kind=size@T' strings, read by model.faults
    return Scenario(**d)


def _write(args: argparse.Namespace, text: str | bytes) -> None:
    if args.output:
        mode = "wb" if isinstance(text, bytes) else "w"
        with open(args.output, mode) as fh:
            fh.write(text)
    elif isinstance(text, bytes):
        sys.stdout.buffer.write(text)
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")


def cmd_simulate(args: argparse.Namespace) -> None:
    from model import simulate

    r = simulate(_params(args), _scenario(args), n_points=args.n_points, dt=args.dt)
    if args.format == "json":
        _write(args, json.dumps(result_payload(r)))
    elif args.format == "csv":
        _write(args, series_csv({"t": r.t, **r.series}, r.units))
    else:
        if not args.output:
            raise ValueError("--format mat writes a binary file: give -o FILE.mat")
        _write(args, mat_bytes({"t": r.t, **r.series}, {k: m.to_dict() for k, m in r.metrics.items()}))


def cmd_static(args: argparse.Namespace) -> None:
    from model.static import static_curve

    c = static_curve(args.curve, _params(args), n=args.n_points)
    if args.format == "json":
        _write(args, json.dumps(stamped(jsonable(c.to_dict()))))
    else:
        _write(args, series_csv(c.columns, c.units))


def cmd_sweep(args: argparse.Namespace) -> None:
    from model.sweeps import grid_cases, run_study

    vary = {k: [x for x in v.split(",") if x] for k, v in _kv(args.vary, "--vary").items()}
    if not vary:
        raise ValueError("--vary is required, e.g. --vary d1=0.5mm,0.75mm,1mm")
    cases = grid_cases(vary)
    hold = [h for h in (args.hold or []) if h]
    for h in hold:
        if h != "n":
            raise ValueError(f"--hold {h}: only n can be held (by scaling d2)")
    base, sc = _params(args), _scenario(args)
    workers = args.workers or os.cpu_count() or 1
    rows = run_study(base, sc, cases, hold=hold, workers=workers)
    if args.format == "json":
        _write(
            args,
            json.dumps(
                stamped(jsonable({"vary": vary, "hold": hold, "scenario": sc.model_dump(), "rows": rows}))
            ),
        )
    else:
        _write(args, rows_csv(rows))


def params_listing() -> dict[str, Any]:
    """Every parameter from its one home (:func:`model.params.parameter_table`) with each preset's value.

    A physical field has its SI ``unit``, ``display_unit``, ``minimum`` / ``maximum`` (SI) and
    ``range`` (the display text); a choice field (a Literal) its ``choices``; every field its
    ``group`` when the metadata has one, and ``presets`` (name -> value, SI).
    """
    from model.params import PRESET_DESCRIPTIONS, PRESETS, ServoParams, parameter_table, range_text

    presets = {name: ServoParams.preset(name) for name in PRESETS}
    rows = []
    for row in parameter_table(ServoParams):
        name = row["name"]
        out: dict[str, Any] = {"name": name}
        for key in ("unit", "display_unit", "minimum", "maximum", "group", "choices", "nullable"):
            if key in row:
                out[key] = row[key]
        if "unit" in row and ("minimum" in row or "maximum" in row):
            out["range"] = range_text(
                row.get("minimum"), row.get("maximum"), row["unit"], row["display_unit"]
            )
        out["presets"] = {k: getattr(p, name) for k, p in presets.items()}
        out["description"] = row["description"]
        rows.append(out)
    return {"parameters": rows, "presets": dict(PRESET_DESCRIPTIONS)}


def _shown(value: Any, row: dict[str, Any]) -> str:
    """A preset's value in the field's display unit (``-`` when not set)."""
    from model.units import from_si

    if value is None:
        return "-"
    if isinstance(value, float) and "unit" in row:
        try:
            return f"{from_si(value, row['unit'], row['display_unit']):.6g}"
        except Exception:  # a display unit the unit library does not know: SI
            return f"{value:.6g}"
    return str(value)


def _table(listing: dict[str, Any]) -> str:
    """An aligned text table of :func:`params_listing`, values in display units."""
    names = list(listing["presets"])
    grouped = any("group" in r for r in listing["parameters"])
    head = ["name", "unit", "display", "range", *(["group"] if grouped else []), *names]
    lines = [head]
    for r in listing["parameters"]:
        rng = r.get("range") or (" | ".join(r["choices"]) if "choices" in r else "")
        cells = [r["name"], r.get("unit", ""), r.get("display_unit", ""), rng]
        if grouped:
            cells.append(str(r.get("group", "")))
        cells += [_shown(r["presets"][n], r) for n in names]
        lines.append(cells)
    widths = [max(len(row[j]) for row in lines) for j in range(len(head))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in lines
    )


def cmd_params(args: argparse.Namespace) -> None:
    listing = params_listing()
    if args.format == "json":
        _write(args, json.dumps(jsonable(listing)))
    else:
        _write(args, _table(listing))


def cmd_reproduce(args: argparse.Namespace) -> None:
    from validation import reproduce

    path = reproduce(args.output_dir)
    print(f"wrote {path}")


def cmd_serve(args: argparse.Namespace) -> None:
    import uvicorn

    from .settings import Settings

    s = Settings()
    host = args.host or s.host
    port = args.port or s.port
    os.environ["APU_SERVO_HOST"], os.environ["APU_SERVO_PORT"] = host, str(port)
    print(
        f"apu-servo dashboard at http://{'localhost' if host in ('127.0.0.1', '0.0.0.0') else host}:{port}/",
        flush=True,
    )
    uvicorn.run(
        "server.app:create_app", factory=True, host=host, port=port, workers=1, log_level=args.log_level
    )


def _common(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--preset", default="paper", help="paper (default) or physical")
    sp.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="override a parameter, SI or with a unit: --set d1=0.75mm --set T2=130degC",
    )
    sp.add_argument("-o", "--output", help="write to FILE instead of stdout")
    sp.add_argument("--n-points", type=int, default=None, help="number of output samples")


def _scenario_args(sp: argparse.ArgumentParser) -> None:
    from model.kinds import ScenarioKind
    from model.scenario import SolverMethod, StartKind

    sp.add_argument("--scenario", default="feedforward_step", choices=get_args(ScenarioKind))
    sp.add_argument("--target", help="target opening, e.g. 80deg")
    sp.add_argument("--current", help="current of a current_step, e.g. 18mA")
    sp.add_argument("--initial-current", dest="initial_current", help="current before the step")
    sp.add_argument("--t-step", dest="t_step", help="time of the step (s)")
    sp.add_argument("--t-end", dest="t_end", help="duration (s), default 3")
    sp.add_argument("--start", choices=get_args(StartKind))
    sp.add_argument("--kp", help="proportional gain, e.g. 2mA/deg")
    sp.add_argument("--ki", help="integral gain, e.g. '1 mA/(deg*s)'")
    sp.add_argument("--kd", help="derivative gain, e.g. '0.115 mA*s/deg'")
    sp.add_argument(
        "--method",
        choices=get_args(SolverMethod),
        help="integrator (default Rodas4, the compiled path; the others are scipy's)",
    )
    sp.add_argument(
        "--fault",
        action="append",
        metavar="KIND=SIZE@T",
        help="a fault during the run, repeatable: --fault chamber_leak=0.3mm@1s, "
        "--fault supply_drop=-30kPa@1~2 (a ramp), --fault motor_stuck@2",
    )
    sp.add_argument(
        "--profile",
        help='profile as JSON, e.g. \'{"of":"setpoint","shape":"ramp",'
        '"start":"45 deg","end":"80 deg","duration":2}\'',
    )


def build_parser() -> argparse.ArgumentParser:
    from model.static import CurveName

    ap = argparse.ArgumentParser(prog="apu-servo", description="APU pneumatic servo valve simulator")
    sub = ap.add_subparsers(dest="command", required=True)

    sp = sub.add_parser("serve", help="run the dashboard and API")
    sp.add_argument("--host", default=None)
    sp.add_argument("--port", type=int, default=None)
    sp.add_argument("--log-level", default="info")
    sp.set_defaults(func=cmd_serve)

    sp = sub.add_parser("simulate", help="run one simulation")
    _common(sp)
    _scenario_args(sp)
    sp.add_argument("--dt", type=float, default=None, help="output step (s)")
    sp.add_argument("--format", choices=["json", "csv", "mat"], default="json")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("static", help="a static curve")
    sp.add_argument("curve", choices=get_args(CurveName))
    _common(sp)
    sp.add_argument("--format", choices=["json", "csv"], default="json")
    sp.set_defaults(func=cmd_static)

    sp = sub.add_parser("sweep", help="a sweep or grid of parameters (one row per case)")
    _common(sp)
    _scenario_args(sp)
    sp.add_argument("--vary", action="append", metavar="NAME=V1,V2,...", help="several make a grid")
    sp.add_argument("--hold", action="append", metavar="n", help="keep n by scaling d2")
    sp.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    sp.add_argument("--format", choices=["json", "csv"], default="csv")
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("params", help="every parameter: units, range, group, choices, preset values")
    sp.add_argument("--format", choices=["text", "json"], default="text")
    sp.add_argument("-o", "--output", help="write to FILE instead of stdout")
    sp.set_defaults(func=cmd_params)

    sp = sub.add_parser("reproduce", help="regenerate docs/validation.md and its plots")
    sp.add_argument("-o", "--output-dir", default="docs")
    sp.set_defaults(func=cmd_reproduce)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from model import ModelError

    try:
        args.func(args)
    except (ValidationError, ModelError, ValueError) as exc:
        print(f"apu-servo: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
