"""The live session behind ``WS /api/live``: the model advanced in real time (or scaled).

The server owns the clock. At ``settings.live_rate_hz`` it applies the messages received since the
last tick, advances the model over the wall time that passed times the speed, and sends the
state. The step is :func:`model.system.advance`, the compiled integrator of :func:`model.simulate`
stepping the hybrid state (end stops included) over the tick, about 30 us a tick; a session made
with ``method="LSODA"`` (the tests' reference) steps the model's scipy driver instead
(:class:`model.system.ScipyRun`, the same hybrid logic over the reference right-hand side, a few
ms).
Each tick runs in a worker thread, never on the event loop; only the ticker touches the session,
so messages are queued and need no lock. When the client goes away both tasks end and nothing keeps running.

Client messages (JSON objects with a ``type``)::

    {"type": "setpoint", "value": "70 deg"}     closed loop to this opening (rad or a unit string)
    {"type": "current", "value": "18 mA"}       open loop at this current (A or a unit string)
    {"type": "mode", "value": "closed_loop"}    or "open_loop" (holds the present current)
    {"type": "params", "values": {"d1": "0.75 mm"}}   parameter overrides (keeps the state)
    {"type": "speed", "value": 0.5}             real-time factor (0 < speed <= 100)
    {"type": "fault", "fault": "chamber_leak=0.3mm"}  inject a fault now (model.faults); its
                                                '@T' / '@T1~T2' count from the present; or
                                                {"type": "fault", "kind", "size", "at"?, "until"?}
    {"type": "fault", "clear": true}            repair: every fault is gone from now on
    {"type": "pause"} / {"type": "resume"} / {"type": "reset"}   (reset also clears the faults)

Server messages: ``{"type": "state", "t", "p2", "y", "v", "theta", "current", "setpoint",
"mode", "paused", "speed"}`` (SI) at the steady rate, ``{"type": "ack", "of": <type>}`` after a
message took effect and ``{"type": "error", "detail": [{"loc", "msg", "type", "input", "ctx"}]}``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Coroutine
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np
from fastapi import WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from model import ModelError, Scenario, ServoParams
from model.faults import Fault, parse_compact
from model.params import range_text
from model.scenario import COMPILED_METHOD
from model.system import (
    Context,
    advance,
    command,
    context_at,
    feedforward_current,
    freeze_armature,
    initial_mode,
    initial_state,
    make_context,
)
from model.units import UnitError, from_si, to_si

from . import warmup
from .dashboard import scene_feed
from .settings import Settings
from .validation import error_item, items_of

log = logging.getLogger("apu_servo")

DEG = math.pi / 180.0


class LiveError(Exception):
    def __init__(self, items: list[dict[str, Any]]) -> None:
        super().__init__(items[0]["msg"] if items else "error")
        self.items = items


def _err(loc: list[Any], msg: str, input: Any = None, type: str = "value_error") -> LiveError:
    return LiveError([error_item(loc, msg, input, type)])


class LiveSession:
    """The model's state advanced by :meth:`advance`; inputs changed by :meth:`apply`."""

    def __init__(
        self, preset: str = "paper", speed: float = 1.0, setpoint: float = 45 * DEG, method: str = "compiled"
    ) -> None:
        self.method = method  # "compiled", or a scipy method ("LSODA": the tests' reference)
        self.h: float | None = None  # the integrator's step, carried from tick to tick
        self.params = ServoParams.preset(preset)
        self.mode = "closed_loop"
        self.setpoint = setpoint
        self.current = 0.0
        self.speed = speed
        self.paused = False
        self.faults: list[Fault] = []  # injected while live, onsets in session time
        self.ctx = make_context(self.params, self._scenario())
        self.reset()

    # --- inputs ---
    def _scenario(self) -> Scenario:
        if self.mode == "closed_loop":
            return Scenario(kind="angle_step", target=self.setpoint, t_end=3600.0, faults=self.faults)
        return Scenario(kind="current_step", current=self.current, t_end=3600.0, faults=self.faults)

    def _retarget(self) -> None:
        """A new setpoint, current or mode: the context's tables stay, its scenario changes."""
        self.ctx = replace(self.ctx, sc=self._scenario())
        self.h = None

    def reset(self) -> None:
        self.h = None
        if self.faults:
            self.faults = []
            self.ctx = replace(self.ctx, sc=self._scenario())
        self.t = 0.0
        self.x = initial_state(self.ctx)
        self.seg = initial_mode(self.x, self.ctx)

    def apply(self, msg: Any) -> dict[str, Any] | None:
        """Apply one client message; raises :class:`LiveError` for a bad one."""
        if not isinstance(msg, dict):
            raise _err(["message"], "a message must be a JSON object with a 'type'", msg, "dict_type")
        kind = msg.get("type")
        handler = self._HANDLERS.get(kind) if isinstance(kind, str) else None
        if handler is None:
            raise _err(
                ["message", "type"],
                f"type = {kind!r}; allowed: {', '.join(self._HANDLERS)}",
                kind,
                "literal_error",
            )
        handler(self, msg)
        return {"type": "ack", "of": kind}

    def _on_setpoint(self, msg: dict[str, Any]) -> None:
        p = self.params
        v = self._value(msg, "rad", "deg", 0.0, p.theta_max)
        if math.isnan(float(feedforward_current(v, p))):
            raise _err(
                ["message", "value"],
                f"setpoint = {from_si(v, 'rad', 'deg'):g} deg cannot be held within "
                f"{range_text(0.0, p.i_max, 'A', 'mA')} with these parameters",
                msg.get("value"),
            )
        self.setpoint, self.mode = v, "closed_loop"
        self._retarget()

    def _on_current(self, msg: dict[str, Any]) -> None:
        self.current = self._value(msg, "A", "mA", 0.0, self.params.i_max)
        self.mode = "open_loop"
        self._retarget()

    def _on_mode(self, msg: dict[str, Any]) -> None:
        value = msg.get("value")
        if value not in ("closed_loop", "open_loop"):
            raise _err(
                ["message", "value"],
                f"mode = {value!r}; allowed: closed_loop, open_loop",
                value,
                "literal_error",
            )
        if value == "open_loop" and self.mode == "closed_loop":
            self.current = float(np.clip(command(self.t, self.x, self.ctx)[0], 0.0, self.params.i_max))
        self.mode = value
        self._retarget()

    def _on_params(self, msg: dict[str, Any]) -> None:
        values = msg.get("values", msg.get("value"))
        if not isinstance(values, dict):
            raise _err(["message", "values"], "values must be an object of parameter overrides", values)
        try:
            new = ServoParams.with_values(self.params, **values)
            ctx = make_context(new, self._scenario_for(new))
        except ValidationError as exc:
            raise LiveError(items_of(exc, ["message", "values"], ServoParams)) from None
        except (ModelError, ValueError) as exc:
            raise _err(["message", "values"], str(exc), values, "model_error") from None
        self.params, self.ctx, self.h = new, ctx, None
        self.x[1] = min(max(self.x[1], 0.0), ctx.stroke)
        if self.x[1] in (0.0, ctx.stroke):
            self.x[2] = 0.0
            self.seg = initial_mode(self.x, ctx)

    def _on_speed(self, msg: dict[str, Any]) -> None:
        self.speed = self._number(msg, 1e-3, 100.0)

    def _on_pause(self, msg: dict[str, Any]) -> None:
        self.paused = True

    def _on_resume(self, msg: dict[str, Any]) -> None:
        self.paused = False

    def _on_reset(self, msg: dict[str, Any]) -> None:
        self.reset()

    def _on_fault(self, msg: dict[str, Any]) -> None:
        if msg.get("clear") is True:
            self.faults = []
            self._retarget()
            return
        raw = msg.get("fault", {k: msg[k] for k in ("kind", "size", "at", "until") if k in msg})
        try:
            fields = parse_compact(raw) if isinstance(raw, str) else raw
            if not isinstance(fields, dict) or "kind" not in fields:
                raise ValueError(
                    "a fault message needs 'fault' ('kind=size@T') or 'kind' and 'size', or 'clear': true"
                )
            fault = Fault.model_validate(fields)
            # the onset counts from the present (session time)
            now = fault.model_copy(
                update={
                    "at": self.t + fault.at,
                    "until": None if fault.until is None else self.t + fault.until,
                }
            )
            faults = [f for f in self.faults if f.end < now.at or f.kind != now.kind] + [now]
            sc = self._scenario().model_copy(update={"faults": faults})
            Scenario.model_validate(sc.model_dump())  # overlaps, ranges
            ctx = make_context(self.params, sc)
        except ValidationError as exc:
            raise LiveError(items_of(exc, ["message", "fault"], Fault)) from None
        except (ModelError, ValueError) as exc:
            raise _err(["message", "fault"], str(exc), raw, "model_error") from None
        freeze_armature(self.x, self.t, context_at(self.ctx, self.t), context_at(ctx, self.t))
        self.faults, self.ctx, self.h = faults, ctx, None

    # the message types in the order the error names them
    _HANDLERS: ClassVar[dict[str, Callable[[LiveSession, dict[str, Any]], None]]] = {
        "setpoint": _on_setpoint,
        "current": _on_current,
        "mode": _on_mode,
        "params": _on_params,
        "speed": _on_speed,
        "pause": _on_pause,
        "resume": _on_resume,
        "reset": _on_reset,
        "fault": _on_fault,
    }

    def _scenario_for(self, p: ServoParams) -> Scenario:
        if self.mode == "closed_loop":
            self.setpoint = min(self.setpoint, p.theta_max)
        else:
            self.current = min(self.current, p.i_max)
        return self._scenario()

    @staticmethod
    def _value(msg: dict[str, Any], unit: str, display: str, lo: float, hi: float) -> float:
        raw = msg.get("value")
        rng = f"allowed range {range_text(lo, hi, unit, display)}"
        if raw is None or isinstance(raw, bool):
            raise _err(["message", "value"], f"{msg.get('type')} needs a 'value'; {rng}", raw, "missing")
        try:
            v = to_si(raw, unit)
        except (UnitError, TypeError, ValueError) as exc:
            raise _err(["message", "value"], f"value = {raw!r}: {exc}; {rng}", raw) from None
        if not (math.isfinite(v) and lo <= v <= hi):
            shown = from_si(v, unit, display) if math.isfinite(v) else v
            raise _err(["message", "value"], f"value = {shown:g} {display} is outside the {rng}", raw)
        return v

    @staticmethod
    def _number(msg: dict[str, Any], lo: float, hi: float) -> float:
        raw = msg.get("value")
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not (lo <= raw <= hi):
            raise _err(
                ["message", "value"],
                f"value = {raw!r} is outside the allowed range {lo:g} .. {hi:g}",
                raw,
            )
        return float(raw)

    # --- time ---
    def advance(self, dt: float) -> None:
        """Integrate over ``dt`` seconds of model time, through any end-stop events: the model's
        hybrid driver (:func:`model.system.advance`) on the session's path."""
        if self.paused or dt <= 0:
            return
        ctx: Context = self.ctx
        method = self.method
        if method == "compiled":  # the scipy path steps while the compiled one compiles (first start)
            method = COMPILED_METHOD if warmup.ready() else warmup.REFERENCE_METHOD
        t_end = self.t + dt
        self.x, self.seg, _events_seen, self.h = advance(
            ctx, self.x, self.seg, self.t, t_end, self.h, method=method
        )
        self.t = t_end

    def state(self) -> dict[str, Any]:
        ctx, x = self.ctx, self.x
        i_cmd, _sp, _ = command(self.t, x, ctx)
        current = x[4] if ctx.p.tau_tm > 0 else float(i_cmd)
        return {
            "type": "state",
            "t": self.t,
            "p2": float(x[0]),
            "y": float(x[1]),
            "v": float(x[2]),
            "theta": float(ctx.theta(x[1])),
            "current": float(current),
            "setpoint": self.setpoint if self.mode == "closed_loop" else None,
            "mode": self.mode,
            "paused": self.paused,
            "speed": self.speed,
        }

    def tick(self, messages: list[Any], dt_wall: float) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Apply queued messages, advance ``dt_wall * speed``; the replies and the new state."""
        replies: list[dict[str, Any]] = []
        for m in messages:
            try:
                ack = self.apply(m)
                if ack:
                    replies.append(ack)
            except LiveError as exc:
                replies.append({"type": "error", "detail": exc.items})
            except Exception as exc:  # never drop the session over one message: say what failed
                log.warning("live: a message failed: %s: %s", type(exc).__name__, exc)
                replies.append(_error(["message"], f"cannot apply: {type(exc).__name__}: {exc}"[:300], None))
        try:
            self.advance(dt_wall * self.speed)
        except ModelError as exc:
            self.paused = True
            replies.append(_error(["session"], str(exc), None, "model_error"))
        return replies, self.state()


def _error(loc: list[Any], msg: str, input: Any = None, type: str = "value_error") -> dict[str, Any]:
    """The ``error`` message of one item."""
    return {"type": "error", "detail": [error_item(loc, msg, input, type)]}


def _decode(text: str) -> tuple[Any, dict[str, Any] | None]:
    """A frame's JSON, or the typed error that says why it cannot be read (never an exception)."""
    try:
        return json.loads(text), None
    except ValueError as exc:
        return None, _error(["message"], f"not JSON: {exc}", text[:200], "json_invalid")
    except RecursionError:
        return None, _error(["message"], "nested too deeply to be read", text[:200], "json_invalid")


def _frame_error(text: str | None, count: int, settings: Settings) -> dict[str, Any] | None:
    """Why a received frame (the ``count``-th of this second) is dropped, or None to read it."""
    if count > settings.max_ws_messages_per_s:
        return _error(
            ["message"],
            f"more than {settings.max_ws_messages_per_s:g} messages per second; this one was dropped",
            None,
            "rate_limited",
        )
    if text is None:  # a binary frame: answered, not fatal to the session
        return _error(
            ["message"], "binary frames are not accepted; send JSON text messages", None, "message_type"
        )
    if len(text) > settings.max_ws_message_bytes:
        return _error(
            ["message"],
            f"message of {len(text)} bytes is past the limit of {settings.max_ws_message_bytes} bytes",
            None,
            "limit_exceeded",
        )
    return None


async def _open(ws: WebSocket, preset: str, speed: float) -> LiveSession | None:
    """A new session, or None after telling the client why there is none (and closing)."""
    try:
        return await asyncio.to_thread(LiveSession, preset, speed)
    except (ValidationError, ValueError) as exc:
        await ws.send_json(_error(["query", "preset"], str(exc), preset))
        await ws.close(code=1008)
        return None


async def run_session(ws: WebSocket, settings: Settings, preset: str, speed: float) -> None:
    """Serve one accepted websocket until the client goes away."""
    session = await _open(ws, preset, speed)
    if session is None:
        return
    inbox: deque[Any] = deque()
    send_lock = asyncio.Lock()
    period = 1.0 / settings.live_rate_hz
    feed = scene_feed(ws)  # scene hook: the page's 3D scene (?scene=<id>) gets each state

    async def send(msg: dict[str, Any]) -> None:
        async with send_lock:
            await ws.send_text(json.dumps(msg, allow_nan=False))

    async def receive() -> None:
        window_start, count = time.monotonic(), 0
        while True:
            frame = await ws.receive()
            if frame["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(frame.get("code", 1000))
            text = frame.get("text")
            now = time.monotonic()
            if now - window_start >= 1.0:
                window_start, count = now, 0
            count += 1
            problem = _frame_error(text, count, settings)
            if problem is not None:
                await send(problem)
                continue
            assert text is not None
            msg, problem = _decode(text)
            if problem is not None:
                await send(problem)
            else:
                inbox.append(msg)

    async def ticker() -> None:
        last = time.monotonic()
        next_at = last
        while True:
            now = time.monotonic()
            dt_wall, last = min(now - last, 0.25), now
            msgs = [inbox.popleft() for _ in range(len(inbox))]
            replies, state = await asyncio.to_thread(session.tick, msgs, dt_wall)
            for r in replies:
                await send(r)
            await send(state)
            if feed is not None:  # scene hook
                feed(state)
            next_at += period
            delay = next_at - time.monotonic()
            if delay < -period:  # fell behind (slow host): keep the rate, do not burst
                next_at = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))

    try:
        await _until_first_ends(receive(), ticker())
    finally:
        if feed is not None:  # scene hook: the session ended
            feed(None)


async def _until_first_ends(*jobs: Coroutine[Any, Any, None]) -> None:
    """Run the tasks until one ends, cancel the others; re-raise an unexpected failure."""
    tasks = [asyncio.create_task(j) for j in jobs]
    try:
        done, _pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    for t in done:
        exc = t.exception()
        if exc is not None and not isinstance(exc, (WebSocketDisconnect, RuntimeError, ConnectionError)):
            raise exc
