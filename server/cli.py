"""The ``apu-servo`` command line: serve, simulate, static, sweep, tune, map, fit, fmu, params,
reproduce.

Bad input exits with status 2 and one line on stderr naming the field, the value and the range.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, get_args

from pydantic import ValidationError

from .serialize import error_line, jsonable, result_mat, result_payload, rows_csv, series_csv, stamped


def _kv(items: list[str] | None, flag: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"{flag} {item!r}: expected NAME=VALUE, e.g. {flag} d1=0.75mm")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _unit_of(name: str) -> str:
    """The SI unit of a parameter or a gain (``controller.kp``), for a ``start:stop:count``."""
    from model import ServoParams
    from model.params import field_meta
    from model.scenario import Controller

    owner, field = (
        (Controller, name.split(".", 1)[1]) if name.startswith("controller.") else (ServoParams, name)
    )
    meta = field_meta(owner, field) if field in owner.model_fields else {}
    if not meta:
        raise ValueError(f"--vary {name}: not a numeric parameter (see `apu-servo params`)")
    return str(meta["unit"])


def vary_values(items: list[str] | None) -> dict[str, list[Any]]:
    """``--vary NAME=V1,V2,...`` (a list) or ``--vary NAME=START:STOP:COUNT`` (COUNT values evenly
    from START to STOP, both with units, e.g. ``V=25mL:125mL:50``), one per flag."""
    import numpy as np

    from model.units import UnitError, to_si

    out: dict[str, list[Any]] = {}
    for name, text in _kv(items, "--vary").items():
        if ":" not in text:
            out[name] = [x for x in text.split(",") if x]
            continue
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"--vary {name}={text}: expected START:STOP:COUNT, e.g. {name}=25mL:125mL:50")
        try:
            count = int(parts[2])
        except ValueError:
            count = 0
        if not 1 <= count <= 10_000:
            raise ValueError(f"--vary {name}: COUNT = {parts[2]!r} is outside the allowed range 1 .. 10000")
        unit = _unit_of(name)
        try:
            lo, hi = (to_si(x, unit) for x in parts[:2])
        except UnitError as exc:
            raise ValueError(f"--vary {name}={text}: {exc}") from None
        out[name] = [float(v) for v in np.linspace(lo, hi, count)]
    return out


def _hold(args: argparse.Namespace) -> list[str]:
    hold = [h for h in (args.hold or []) if h]
    for h in hold:
        if h != "n":
            raise ValueError(f"--hold {h}: only n can be held (by scaling d2)")
    return hold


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
    controller = _controller_file(args.controller) if getattr(args, "controller", None) else {}
    controller.update({k: getattr(args, k) for k in ("kp", "ki", "kd") if getattr(args, k, None) is not None})
    if controller:
        d["controller"] = controller
    if args.method:
        d["solver"] = {"method": args.method}
    if args.profile:
        d["profile"] = json.loads(args.profile)
    if getattr(args, "fault", None):
        d["faults"] = list(args.fault)  # 'kind=size@T' strings, read by model.faults
    return Scenario(**d)


def _controller_file(path: str) -> dict[str, Any]:
    """``--controller FILE``: a JSON object of the controller's fields (``tune --controller-out``)."""
    try:
        with open(path) as fh:
            data = json.load(fh)
    except (OSError, UnicodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"--controller {path}: cannot read it as JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--controller {path}: expected a JSON object of the controller's fields")
    return data


def schedule_controller(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The controller of a tuned schedule (:func:`model.tune.schedule`'s rows): its rows with gains,
    as ``{"schedule": [{setpoint, kp, ki, kd}, ...]}``, checked by the model (at least two rows)."""
    from model.scenario import Controller

    kept = [{k: r[k] for k in ("setpoint", "kp", "ki", "kd")} for r in rows if r.get("kp") is not None]
    return {"schedule": Controller(schedule=kept).model_dump()["schedule"]}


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
        _write(args, result_mat(r))


def cmd_static(args: argparse.Namespace) -> None:
    from model.static import static_curve

    c = static_curve(args.curve, _params(args), n=args.n_points)
    if args.format == "json":
        _write(args, json.dumps(stamped(jsonable(c.to_dict()))))
    else:
        _write(args, series_csv(c.columns, c.units))


def _tolerances(items: list[str] | None) -> dict[str, dict[str, str]]:
    """``--tol p1=10kPa`` (uniform, half width) and ``--tol T2=normal:5K`` (sigma)."""
    out: dict[str, dict[str, str]] = {}
    for name, text in _kv(items, "--tol").items():
        dist, _, value = text.rpartition(":")
        if dist in ("", "uniform"):
            out[name] = {"dist": "uniform", "half_width": value}
        elif dist == "normal":
            out[name] = {"dist": "normal", "sigma": value}
        else:
            raise ValueError(
                f"--tol {name}={text}: the distribution is uniform (default) or normal, not {dist!r}"
            )
    if not out:
        raise ValueError("--monte-carlo needs at least one --tol, e.g. --tol p1=10kPa --tol T2=normal:5K")
    return out


def _study_cases(args: argparse.Namespace, base: Any) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The cases of ``sweep``: a grid (--vary), Monte Carlo draws, or Saltelli's scheme; and what
    the output says about them."""
    from model.sensitivity import runs, saltelli_cases
    from model.sweeps import grid_cases, monte_carlo_cases

    if args.monte_carlo is None:
        if args.sensitivity:
            raise ValueError("--sensitivity goes with --monte-carlo N and --tol")
        vary = vary_values(args.vary)
        if not vary:
            raise ValueError(
                "--vary is required, e.g. --vary d1=0.5mm,0.75mm,1mm or d1=0.5mm:1mm:5 "
                "(or --monte-carlo N --tol ...)"
            )
        return grid_cases(vary), {"vary": vary}
    if args.vary:
        raise ValueError("--vary and --monte-carlo are two kinds of study: give one")
    if args.monte_carlo < 1:
        raise ValueError(f"--monte-carlo {args.monte_carlo}: the samples must be at least 1")
    tol = _tolerances(args.tol)
    info: dict[str, Any] = {"tolerances": tol, "samples": args.monte_carlo, "seed": args.seed}
    if not args.sensitivity:
        return monte_carlo_cases(base, tol, args.monte_carlo, args.seed), info
    n = runs(args.monte_carlo, len(tol))
    print(
        f"sensitivity: N(2D+2) = {args.monte_carlo}*(2*{len(tol)}+2) = {n} runs", file=sys.stderr, flush=True
    )
    return saltelli_cases(base, tol, args.monte_carlo, args.seed), info


def _sensitivity_text(sens: dict[str, Any]) -> str:
    """The Sobol indices as a table per output, most important tolerance first."""
    lines = [f"{sens['runs']} runs, {sens['base_samples']} base samples"]
    for name in (k for k, v in sens.items() if isinstance(v, dict)):
        res = sens[name]
        lines.append(f"{name} ({res['column']}):")
        if res.get("note"):
            lines.append(f"  note: {res['note']}")
        if res["ST"] is None:
            lines.append(f"  no indices: {res['reason']}")
            continue
        lines.append(f"  {'parameter':<10} {'S1':>8} {'+-':>7} {'ST':>8} {'+-':>7}")
        for p in res["ranking"]:
            s1, st = (
                f"{res['S1'][p]:8.3f} {res['S1_conf'][p]:7.3f}",
                f"{res['ST'][p]:8.3f} {res['ST_conf'][p]:7.3f}",
            )
            lines.append(f"  {p:<10} {s1} {st}")
    return "\n".join(lines)


def cmd_sweep(args: argparse.Namespace) -> None:
    from model.sensitivity import OUTPUTS, indices
    from model.sweeps import run_study

    hold = _hold(args)
    outputs = [o for o in (args.sensitivity or "").split(",") if o]
    for o in outputs:
        if o not in OUTPUTS:
            raise ValueError(f"--sensitivity {o}: not an output; allowed: {', '.join(OUTPUTS)}")
    fmt = args.format or ("text" if outputs else "csv")
    if fmt == "csv" and outputs:
        raise ValueError(
            "--format csv has no room for the indices: use --format json or text with --sensitivity"
        )
    base, sc = _params(args), _scenario(args)
    cases, info = _study_cases(args, base)
    workers = args.workers or os.cpu_count() or 1
    rows = run_study(base, sc, cases, hold=hold, workers=workers)
    sens = indices(base, info["tolerances"], rows, outputs, seed=args.seed) if outputs else None
    fmt = args.format or ("text" if sens is not None else "csv")
    if fmt == "csv" and sens is not None:
        raise ValueError(
            "--format csv has no room for the indices: use --format json or text with --sensitivity"
        )
    if fmt == "json":
        body = {**info, "hold": hold, "scenario": sc.model_dump(), "rows": rows}
        if sens is not None:
            body["sensitivity"] = sens
        _write(args, json.dumps(stamped(jsonable(body))))
    elif fmt == "text":
        if sens is None:
            raise ValueError("--format text shows the sensitivity table: give --sensitivity")
        _write(args, _sensitivity_text(jsonable(sens)))
    else:
        _write(args, rows_csv(rows))


def _fit_text(out: dict[str, Any]) -> str:
    """A fit's estimates, intervals, correlation and residual as a short text report."""
    lines = [f"{'name':<8} {'value':>12} {'95% interval':>27}  unit"]
    for name, e in out["estimates"].items():
        ci = "-" if e["ci_low"] is None else f"{e['ci_low']:.6g} .. {e['ci_high']:.6g}"
        lines.append(f"{name:<8} {e['value']:>12.6g} {ci:>27}  {e['unit']}")
    names = list(out["estimates"])
    lines.append("correlation:")
    for name, row in zip(names, out["correlation"], strict=True):
        lines.append(f"  {name:<8}" + "".join("       -" if c is None else f"{c:+8.3f}" for c in row))
    lines.append(
        f"residual RMS: {out['rms_pct']:.3g} % of the range (initial {out['rms_pct_initial']:.3g} %)"
    )
    lines.append(f"identifiable: {'yes' if out['identifiable'] else 'no'}")
    lines += [f"warning: {w}" for w in out["warnings"]]
    return "\n".join(lines)


def cmd_fit(args: argparse.Namespace) -> None:
    from model.fit import fit, read_csv

    try:
        with open(args.data) as fh:
            text = fh.read()
    except OSError as exc:
        raise ValueError(f"{args.data}: cannot read the data ({exc.strerror})") from None
    free = [f.strip() for f in (args.free or "").split(",") if f.strip()]
    data = read_csv(text)
    out = jsonable(fit(data, free, _params(args), _scenario(args)).to_dict())
    if args.format == "json":
        _write(args, json.dumps(stamped(out)))
    else:
        _write(args, _fit_text(out))


def cmd_fmu(args: argparse.Namespace) -> None:
    from model.units import UnitError, to_si

    from .fmu import build_fmu

    if not args.output:
        raise ValueError("fmu writes a binary file: give -o FILE.fmu")
    try:
        current = to_si(args.current, "A") if args.current is not None else 0.0
    except UnitError as exc:
        raise ValueError(f"--current: {exc}") from None
    path = build_fmu(_params(args), Path(args.output), current)
    print(f"wrote {path} (FMI 2.0 co-simulation; the target needs a Python with apu-servo installed)")


def cmd_tune(args: argparse.Namespace) -> None:
    from model.tune import parse_spec, schedule, tune
    from model.units import to_si

    if args.controller_out and not args.schedule:
        raise ValueError("--controller-out writes the gain schedule: give --schedule N too")
    p = _params(args)
    spec = parse_spec(args.spec)
    scen: dict[str, Any] = {k: v for k in ("t_end", "start") if (v := getattr(args, k)) is not None}
    if args.method:
        scen["solver"] = {"method": args.method}
    target = to_si(args.target or "80deg", "rad")
    out = tune(p, target, spec, form=args.form, scenario=scen)
    if args.schedule:
        from model.tune import reachable_setpoints

        if not 2 <= args.schedule <= 50:
            raise ValueError(f"--schedule {args.schedule}: allowed range 2 .. 50 setpoints")
        out["schedule"] = schedule(
            p, reachable_setpoints(p, args.schedule), spec, form=args.form, scenario=scen
        )
    if args.controller_out:
        dropped = [r["setpoint"] for r in out["schedule"] if r["kp"] is None]
        if dropped:
            shown = ", ".join(f"{math.degrees(th):.4g} deg" for th in dropped)
            print(f"apu-servo: the schedule leaves out {shown}: no gain settles there", file=sys.stderr)
        ctl = schedule_controller(out["schedule"])
        with open(args.controller_out, "w") as fh:
            fh.write(json.dumps(ctl, indent=1) + "\n")
    _write(args, json.dumps(stamped(jsonable(out))))


def cmd_map(args: argparse.Namespace) -> None:
    from model.stability import grid, stability_map

    vary = vary_values(args.vary)
    if not vary:
        raise ValueError("--vary is required, e.g. --vary V=25mL:125mL:50 --vary d1=0.25mm:1.25mm:50")
    cases = grid(vary)
    hold = _hold(args)
    base, sc = _params(args), _scenario(args)
    workers = args.workers or os.cpu_count() or 1
    rows = stability_map(base, sc, cases, hold=hold, workers=workers)
    if args.format == "json":
        body = {"vary": list(vary), "hold": hold, "scenario": sc.model_dump(), "rows": rows}
        _write(args, json.dumps(stamped(jsonable(body))))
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
    from .serving import serve
    from .settings import Settings

    s = Settings()
    host = args.host or s.host
    port = args.port or s.port
    os.environ["APU_SERVO_HOST"], os.environ["APU_SERVO_PORT"] = host, str(port)
    print(
        f"apu-servo dashboard at http://{'localhost' if host in ('127.0.0.1', '0.0.0.0') else host}:{port}/",
        flush=True,
    )
    serve(s.model_copy(update={"host": host, "port": port}), log_level=args.log_level)


def settings_help() -> str:
    """Every deployment setting (:class:`server.settings.Settings`): variable, default, meaning."""
    from .settings import Settings

    lines = ["deployment settings (environment variables; --host and --port override the first two):"]
    for name, field in Settings.model_fields.items():
        default = field.get_default(call_default_factory=True)
        shown = "unset" if default is None else json.dumps(jsonable(default), default=str)
        lines.append(f"  APU_SERVO_{name.upper()} (default {shown})")
        lines.append(f"      {field.description or ''}")
    return "\n".join(lines)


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
        "--controller",
        metavar="FILE",
        help="the controller's fields as JSON, e.g. a gain schedule from `tune --controller-out` "
        "(--kp, --ki, --kd override its gains)",
    )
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


def _tune_parser(sub: Any) -> None:
    from model.scenario import SolverMethod, StartKind

    sp = sub.add_parser("tune", help="PD/PID gains that meet a spec at a setpoint, verified nonlinearly")
    _common(sp)
    sp.add_argument("--target", help="setpoint, e.g. 80deg (default)")
    sp.add_argument(
        "--spec", help="e.g. phase_margin=45deg,settling=1s,overshoot=5%% (these are the defaults)"
    )
    sp.add_argument("--form", choices=["pd", "pid"], default="pd")
    sp.add_argument("--schedule", type=int, metavar="N", help="also a gain schedule over N setpoints")
    sp.add_argument(
        "--controller-out",
        dest="controller_out",
        metavar="FILE",
        help="write the schedule as a controller (JSON) that `simulate --controller FILE` runs",
    )
    sp.add_argument("--t-end", dest="t_end", help="duration of the verifying step (s), default 3")
    sp.add_argument("--start", choices=get_args(StartKind))
    sp.add_argument("--method", choices=get_args(SolverMethod))
    sp.set_defaults(func=cmd_tune)


def _map_parser(sub: Any) -> None:
    sp = sub.add_parser("map", help="a stability map: each case of a grid classified")
    _common(sp)
    _scenario_args(sp)
    sp.add_argument(
        "--vary",
        action="append",
        metavar="NAME=START:STOP:COUNT|V1,V2,...",
        help="parameters or controller.kp",
    )
    sp.add_argument("--hold", action="append", metavar="n", help="keep n by scaling d2")
    sp.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    sp.add_argument("--format", choices=["json", "csv"], default="csv")
    sp.set_defaults(func=cmd_map, scenario="angle_step")


def build_parser() -> argparse.ArgumentParser:
    from model.static import CurveName

    ap = argparse.ArgumentParser(prog="apu-servo", description="APU pneumatic servo valve simulator")
    sub = ap.add_subparsers(dest="command", required=True)

    sp = sub.add_parser(
        "serve",
        help="run the dashboard and API",
        epilog=settings_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sp.add_argument("--host", default=None, help="address to bind (APU_SERVO_HOST)")
    sp.add_argument("--port", type=int, default=None, help="the one public port (APU_SERVO_PORT)")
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
    sp.add_argument(
        "--vary", action="append", metavar="NAME=V1,V2,...|START:STOP:COUNT", help="several make a grid"
    )
    sp.add_argument(
        "--monte-carlo",
        dest="monte_carlo",
        type=int,
        metavar="N",
        help="N random draws about the base, one per --tol (with --sensitivity: N base samples)",
    )
    sp.add_argument(
        "--tol",
        action="append",
        metavar="NAME=[normal:]VALUE",
        help="a tolerance: --tol p1=10kPa (uniform half width), --tol T2=normal:5K (sigma)",
    )
    sp.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    sp.add_argument(
        "--sensitivity",
        nargs="?",
        const="response_time,final_angle,overshoot",
        metavar="OUTPUTS",
        help="Sobol indices (SALib) of these outputs (default all: response_time,final_angle,overshoot); "
        "Saltelli's scheme makes N(2D+2) runs",
    )
    sp.add_argument("--hold", action="append", metavar="n", help="keep n by scaling d2")
    sp.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    sp.add_argument(
        "--format",
        choices=["json", "csv", "text"],
        default=None,
        help="csv (default): the rows; json: rows and indices; text (default with --sensitivity): the table",
    )
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("fit", help="fit parameters to test data (a time series or a static curve)")
    sp.add_argument("data", help="CSV: t plus any of p2, y, theta, current; or current,p2; or p2,theta")
    sp.add_argument("--free", required=True, help="parameters to fit, e.g. C1,Fc,By (bounds: their ranges)")
    _common(sp)
    _scenario_args(sp)
    sp.add_argument("--format", choices=["json", "text"], default="json")
    sp.set_defaults(func=cmd_fit)

    sp = sub.add_parser("fmu", help="write an FMI 2.0 co-simulation FMU of the model (inputs current, p1)")
    sp.add_argument("--preset", default="paper", help="paper (default) or physical")
    sp.add_argument(
        "--set", action="append", metavar="NAME=VALUE", help="override a parameter: --set d1=0.75mm"
    )
    sp.add_argument("--current", help="start value of the current input, e.g. 30mA (default 0)")
    sp.add_argument("-o", "--output", required=True, help="the FMU file, e.g. apu_servo.fmu")
    sp.set_defaults(func=cmd_fmu)

    _tune_parser(sub)
    _map_parser(sub)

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
