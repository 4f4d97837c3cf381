"""Lessons as files: a trainer's guided walk through the model, in YAML or JSON.

A lesson is ``{id, title, description?, steps: [...]}``; each step has a caption and says what to
set (a preset, parameters, a scenario, faults), what to run or play, what to highlight (a plot's
region, a scene label) and, optionally, a question with choices and the explanation of the answer.
``docs/training.md`` describes the format with the shipped lessons (``server/lessons/*.yaml``,
package data) as examples. The server reads those, the files of ``settings.lessons_dir`` and the
lessons uploaded with ``POST /api/lessons`` (kept in memory, a bounded number).

Every value is checked where it is read, by the model's own classes: a parameter by its field of
:class:`~model.params.ServoParams` (unit strings accepted, the range enforced), the scenario by
:class:`~model.scenario.Scenario`, a fault by :class:`~model.faults.Fault`. An error names the
step and the field: ``steps[2].params.d1: d1 = -1 mm is outside the allowed range 0.05 .. 5 mm``.
"""

from __future__ import annotations

import json
import re
from collections import OrderedDict
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from model import Scenario, ServoParams
from model.faults import Fault
from model.params import PRESETS, check_physical, error_line
from model.results import SERIES
from model.static import CURVES
from model.sweeps import PAPER_STUDIES

SHIPPED = Path(__file__).parent / "lessons"  # the package's lessons
MAX_UPLOADED = 50  # lessons kept from uploads (the oldest goes first)
MAX_BYTES = 200_000  # the largest lesson file
# what a step may run as a study: the static curves the page's Studies tab draws, the paper's sweeps
PAGE_CURVES = ("flapper", "actuator", "n_family")
STUDIES: tuple[str, ...] = tuple(c for c in CURVES if c in PAGE_CURVES) + tuple(
    f"sweep_{name}" for name in PAPER_STUDIES
)
RunKind = Literal["play", "run", "study", "none"]
_ID = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")


class LessonError(ValueError):
    """A lesson file that cannot be read: ``items`` of ``{"loc", "msg"}``, each naming the step and
    the field."""

    def __init__(self, items: list[dict[str, Any]]) -> None:
        super().__init__("; ".join(f"{_where(i['loc'])}: {i['msg']}" for i in items))
        self.items = items


def _where(loc: list[Any] | tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "lesson"


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Highlight(_Strict):
    """What to point at: a plot (a series) and a time region of it, and/or a scene label."""

    plot: str | None = Field(None, description="A series whose plot is highlighted (p2, theta, ...).")
    t0: float | None = Field(None, ge=0.0, le=3600.0, description="Start of the region (s).")
    t1: float | None = Field(None, ge=0.0, le=3600.0, description="End of the region (s).")
    scene: str | None = Field(None, max_length=40, description="A label of the 3D scene (theta, p2, y).")

    @field_validator("plot")
    @classmethod
    def _plot(cls, v: str | None) -> str | None:
        if v is not None and v not in SERIES:
            raise ValueError(f"plot = {v!r} is not a series; allowed: {', '.join(SERIES)}")
        return v

    @model_validator(mode="after")
    def _region(self) -> Highlight:
        if self.t0 is not None and self.t1 is not None and self.t1 <= self.t0:
            raise ValueError(f"t1 = {self.t1:g} s must come after t0 = {self.t0:g} s")
        return self


class Question(_Strict):
    """A question for the trainees: choices, the right one (from 0) and the explanation."""

    text: str = Field(min_length=1, max_length=1000)
    choices: list[str] = Field(min_length=2, max_length=8)
    answer: int = Field(ge=0, description="The index of the right choice, from 0.")
    explanation: str = Field(min_length=1, max_length=2000)

    @model_validator(mode="after")
    def _answer(self) -> Question:
        if self.answer >= len(self.choices):
            raise ValueError(
                f"answer = {self.answer} is not a choice; allowed: 0 .. {len(self.choices) - 1} "
                f"(the {len(self.choices)} choices, from 0)"
            )
        return self


class Step(_Strict):
    """One step of a lesson."""

    title: str = Field(min_length=1, max_length=200)
    caption: str = Field(min_length=1, max_length=4000)
    preset: str | None = Field(
        None, description="Start from this preset (its parameters and the default gains)."
    )
    params: dict[str, float | str] = Field(
        default_factory=dict, description="Parameter values (SI or unit strings: '0.5 mm')."
    )
    scenario: dict[str, Any] | None = Field(
        None, description="The scenario (kind, target, current, t_end, ...)."
    )
    faults: list[Fault] = Field(default_factory=list, description="Faults of the run ('kind=size@T').")
    keep: bool = Field(False, description="Keep the previous run to compare with this one.")
    clear_compare: bool = Field(False, description="Forget the kept runs first.")
    run: RunKind = Field("play", description="'play' (run and play), 'run', 'study' or 'none'.")
    study: str | None = Field(None, description="The study of run = 'study': " + ", ".join(STUDIES))
    highlight: Highlight | None = None
    question: Question | None = None

    @field_validator("preset")
    @classmethod
    def _preset(cls, v: str | None) -> str | None:
        if v is not None and v not in PRESETS:
            raise ValueError(f"preset = {v!r} is not known; allowed: {', '.join(PRESETS)}")
        return v

    @field_validator("params")
    @classmethod
    def _params(cls, v: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for name, value in v.items():
            if name not in ServoParams.model_fields:
                raise ValueError(f"{name} is not a parameter (see GET /api/params)")
            si = check_physical(ServoParams, name, value, parse=True)
            out[name] = check_physical(ServoParams, name, si, parse=False)
        return out

    @field_validator("scenario")
    @classmethod
    def _scenario(cls, v: dict[str, Any] | None) -> dict[str, Any] | None:
        if v is None:
            return None
        if "faults" in v:
            raise ValueError("the faults of a step are its own field 'faults', not the scenario's")
        try:
            sc = Scenario.model_validate(v)
        except ValidationError as exc:  # one line naming the scenario's field
            raise ValueError(error_line(exc)) from None
        return sc.model_dump(include=set(v))  # SI, only the fields the step sets

    @model_validator(mode="after")
    def _study(self) -> Step:
        if self.run == "study" and self.study not in STUDIES:
            raise ValueError(f"study = {self.study!r}: run = 'study' needs one of {', '.join(STUDIES)}")
        if self.run != "study" and self.study is not None:
            raise ValueError("study is set but run is not 'study'")
        return self


class Lesson(_Strict):
    """A lesson: its id (a short name, for the URL), title and steps."""

    id: str = Field(description="A short name: lower-case letters, digits, '-' and '_'.")
    title: str = Field(min_length=1, max_length=200)
    description: str = Field("", max_length=4000)
    steps: list[Step] = Field(min_length=1, max_length=100)

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        if not _ID.fullmatch(v):
            raise ValueError(f"id = {v!r}: use 1 .. 64 lower-case letters, digits, '-' or '_'")
        return v


def _items(exc: ValidationError) -> list[dict[str, Any]]:
    out = []
    for e in exc.errors():
        loc = list(e.get("loc", ()))
        # pydantic's union branches and validator names are noise in a trainer's message
        loc = [p for p in loc if not (isinstance(p, str) and ("[" in p or p.startswith("function-")))]
        msg = str(e.get("msg", "")).removeprefix("Value error, ")
        out.append({"loc": loc, "msg": msg})
    return out


def parse_text(text: str | bytes, name: str = "lesson") -> Any:
    """A lesson file's YAML or JSON (JSON is YAML), as data; a :class:`LessonError` if unreadable."""
    if len(text) > MAX_BYTES:
        raise LessonError([{"loc": [], "msg": f"{name} is {len(text)} bytes; at most {MAX_BYTES}"}])
    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        return yaml.safe_load(text)
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LessonError([{"loc": [], "msg": f"{name} is not YAML or JSON: {first}"}]) from None


def validate(data: Any) -> Lesson:
    """A lesson from its data; a :class:`LessonError` naming each bad step and field."""
    if not isinstance(data, dict):
        raise LessonError([{"loc": [], "msg": "a lesson is an object {id, title, steps: [...]}"}])
    try:
        return Lesson.model_validate(data)
    except ValidationError as exc:
        raise LessonError(_items(exc)) from None
    except ValueError as exc:
        raise LessonError([{"loc": [], "msg": error_line(exc)}]) from None


def load_file(path: Path) -> Lesson:
    """A lesson file (``.yaml``, ``.yml`` or ``.json``)."""
    return validate(parse_text(path.read_bytes(), path.name))


def _files(folder: Path | None) -> list[Path]:
    if folder is None or not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix in (".yaml", ".yml", ".json"))


class Library:
    """The lessons the server offers: shipped, from the lessons folder, uploaded (by id; a later
    source's lesson of the same id replaces an earlier one)."""

    def __init__(self, folder: Path | None = None) -> None:
        self.folder = folder
        self.uploaded: OrderedDict[str, Lesson] = OrderedDict()
        self.problems: dict[str, str] = {}  # a folder's file that cannot be read: why

    def _read(self) -> dict[str, tuple[Lesson, str]]:
        out: dict[str, tuple[Lesson, str]] = {}
        for source, folder in (("shipped", SHIPPED), ("folder", self.folder)):
            for path in _files(folder):
                try:
                    lesson = load_file(path)
                except LessonError as exc:
                    self.problems[path.name] = str(exc)
                    continue
                out[lesson.id] = (lesson, source)
        for lid, lesson in self.uploaded.items():
            out[lid] = (lesson, "uploaded")
        return out

    def listing(self) -> list[dict[str, Any]]:
        return [
            {
                "id": lid,
                "title": les.title,
                "description": les.description,
                "steps": len(les.steps),
                "source": src,
            }
            for lid, (les, src) in self._read().items()
        ]

    def get(self, lesson_id: str) -> Lesson | None:
        found = self._read().get(lesson_id)
        return None if found is None else found[0]

    def add(self, lesson: Lesson) -> None:
        self.uploaded.pop(lesson.id, None)
        self.uploaded[lesson.id] = lesson
        while len(self.uploaded) > MAX_UPLOADED:
            self.uploaded.popitem(last=False)


def as_json(lesson: Lesson) -> dict[str, Any]:
    """A lesson as the page reads it (SI values; faults as objects)."""
    return json.loads(lesson.model_dump_json())
