"""The lessons (server/lessons.py): list, read, and upload a trainer's own (YAML or JSON)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request

from model.faults import FAULT_DESCRIPTIONS

from ..lessons import LessonError, Library, as_json, parse_text, validate
from ..schemas import ErrorOut
from ..validation import RequestError, error_item

router = APIRouter(tags=["lessons"])


def library(request: Request) -> Library:
    lib = getattr(request.app.state, "lessons", None)
    if lib is None:
        lib = request.app.state.lessons = Library(request.app.state.settings.lessons_dir)
    return lib


def _fail(exc: LessonError) -> RequestError:
    return RequestError([error_item(["body", *i["loc"]], i["msg"], None, "lesson_error") for i in exc.items])


@router.get("/api/lessons", summary="The lessons: shipped, from the lessons folder, uploaded")
def lessons_route(request: Request) -> dict[str, Any]:
    """Each lesson's id, title, description, number of steps and source (``shipped``,
    ``folder`` or ``uploaded``); and the fault kinds a step (or the page) may set, with what each
    changes (:data:`model.faults.FAULT_DESCRIPTIONS`)."""
    return {"lessons": library(request).listing(), "faults": dict(FAULT_DESCRIPTIONS)}


@router.get("/api/lessons/{lesson_id}", responses={404: {"model": ErrorOut}}, summary="One lesson")
def lesson_route(lesson_id: str, request: Request) -> dict[str, Any]:
    """The lesson's steps, values in SI (faults as objects)."""
    lesson = library(request).get(lesson_id)
    if lesson is None:
        raise HTTPException(404, f"no lesson {lesson_id!r}; see GET /api/lessons")
    return as_json(lesson)


@router.post(
    "/api/lessons",
    status_code=201,
    responses={422: {"model": ErrorOut}},
    summary="Upload a lesson file (YAML or JSON)",
    openapi_extra={
        "requestBody": {
            # YAML is accepted too (Content-Type application/yaml or text/plain: the same lesson as
            # text); the document names JSON only, which every generated client can send
            "content": {"application/json": {"schema": {"type": "object"}}},
            "description": "The lesson as JSON; the same lesson as YAML text is accepted too "
            "(Content-Type application/yaml or text/plain).",
            "required": True,
        }
    },
)
async def upload_route(request: Request) -> dict[str, Any]:
    """The lesson file as the body (JSON, or YAML as text). It is validated, each error naming the
    step and the field (``loc``: ``["body", "steps", 2, "params", "d1"]``); a lesson with the id
    of an earlier one replaces it for this server's lifetime."""
    raw = await request.body()
    try:
        lesson = validate(parse_text(raw, "the lesson file"))
    except LessonError as exc:
        raise _fail(exc) from None
    library(request).add(lesson)
    return {"id": lesson.id, "title": lesson.title, "steps": len(lesson.steps)}
