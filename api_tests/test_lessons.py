"""Lessons as files: the shipped ones, a lessons folder, uploads, and bad files' errors."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.lessons import SHIPPED, LessonError, load_file, validate

from .conftest import make_settings

GOOD = {
    "id": "mine",
    "title": "My lesson",
    "steps": [
        {
            "title": "A leak",
            "caption": "A leak opens.",
            "params": {"d1": "0.8 mm"},
            "scenario": {"kind": "angle_step", "target": "60 deg", "t_end": 3},
            "faults": ["chamber_leak=0.3mm@1"],
            "highlight": {"plot": "p2", "t0": 1, "t1": 2, "scene": "p2"},
            "question": {"text": "Why?", "choices": ["a", "b"], "answer": 1, "explanation": "b."},
        }
    ],
}


def _step(**over):
    return {**GOOD, "steps": [{**GOOD["steps"][0], **over}]}


def test_the_shipped_lessons_are_valid():
    ids = {load_file(p).id for p in SHIPPED.glob("*.yaml")}
    assert ids == {"guided_demo", "troubleshooting", "paper_studies"}
    demo = load_file(SHIPPED / "guided_demo.yaml")
    assert len(demo.steps) == 4 and demo.steps[1].params == {"d1": pytest.approx(0.5e-3)}
    kinds = {f.kind for s in load_file(SHIPPED / "troubleshooting.yaml").steps for f in s.faults}
    assert len(kinds) == 8  # every fault
    assert [s.study for s in load_file(SHIPPED / "paper_studies.yaml").steps] == [
        "sweep_d1",
        "sweep_V",
        "sweep_T2",
    ]


@pytest.mark.parametrize(
    ("lesson", "where", "words"),
    [
        (_step(params={"d1": "-1 mm"}), ["steps", 0, "params"], ["d1", "-1 mm", "0.05 .. 5 mm"]),
        (_step(params={"bogus": 1}), ["steps", 0, "params"], ["bogus", "not a parameter"]),
        (_step(scenario={"kind": "jump"}), ["steps", 0, "scenario"], ["kind"]),
        (_step(faults=["valve_gone=1@1"]), ["steps", 0, "faults", 0], ["valve_gone", "allowed"]),
        (_step(faults=["spring_weak=2@1"]), ["steps", 0, "faults", 0], ["spring_weak", "0 .. 1"]),
        (_step(highlight={"plot": "bogus"}), ["steps", 0, "highlight", "plot"], ["bogus", "not a series"]),
        (
            _step(question={"text": "?", "choices": ["a", "b"], "answer": 2, "explanation": "."}),
            ["steps", 0, "question"],
            ["answer = 2", "0 .. 1"],
        ),
        (_step(run="study"), ["steps", 0], ["study", "sweep_d1"]),
        (_step(preset="golden"), ["steps", 0, "preset"], ["golden", "paper"]),
        (_step(caption=""), ["steps", 0, "caption"], ["at least 1"]),
        (_step(colour="red"), ["steps", 0, "colour"], ["Extra inputs"]),
        ({**GOOD, "steps": []}, ["steps"], ["at least 1"]),
        ({**GOOD, "id": "Not An Id"}, ["id"], ["lower-case"]),
    ],
)
def test_a_bad_lesson_names_the_step_and_the_field(lesson, where, words):
    with pytest.raises(LessonError) as info:
        validate(lesson)
    item = info.value.items[0]
    assert item["loc"][: len(where)] == where, item
    for w in words:
        assert w in item["msg"], item["msg"]


def test_upload_list_and_read(client: TestClient):
    yaml_text = "id: mine\ntitle: My lesson\nsteps:\n  - {title: One, caption: The first step., run: none}\n"
    r = client.post("/api/lessons", content=yaml_text, headers={"Content-Type": "application/yaml"})
    assert r.status_code == 201, r.text
    assert {"id": "mine", "source": "uploaded"}.items() <= {
        k: v
        for les in client.get("/api/lessons").json()["lessons"]
        if les["id"] == "mine"
        for k, v in les.items()
    }.items()
    assert client.get("/api/lessons/mine").json()["steps"][0]["run"] == "none"
    assert client.get("/api/lessons/nothing").status_code == 404
    r = client.post("/api/lessons", json=_step(params={"d1": "-1 mm"}))
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"][:4] == ["body", "steps", 0, "params"] and "d1 = -1 mm" in d["msg"]
    r = client.post("/api/lessons", content="id: [unclosed", headers={"Content-Type": "application/yaml"})
    assert r.status_code == 422 and "not YAML or JSON" in r.json()["detail"][0]["msg"]


def test_the_lessons_folder_of_the_settings(tmp_path: Path):
    folder = tmp_path / "lessons"
    folder.mkdir()
    (folder / "extra.yaml").write_text("id: extra\ntitle: Extra\nsteps:\n  - {title: A, caption: B}\n")
    settings = make_settings(tmp_path).model_copy(update={"lessons_dir": folder})
    with TestClient(create_app(settings)) as c:
        got = {les["id"]: les["source"] for les in c.get("/api/lessons").json()["lessons"]}
    assert got["extra"] == "folder" and got["guided_demo"] == "shipped"
