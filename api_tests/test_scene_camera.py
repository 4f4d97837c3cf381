"""The scene's camera frames the whole mechanism from each view (no browser: the geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model import ServoParams
from server.scene import CAMERA_FOV, CAMERA_VIEWS, Geometry, camera_for, scene_bounds


@pytest.mark.parametrize("view", list(CAMERA_VIEWS))
@pytest.mark.parametrize("aspect", [0.9, 1.6, 2.2])
@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_every_corner_of_the_drawing_is_in_the_picture(view: str, aspect: float, preset: str) -> None:
    g = Geometry.of(ServoParams.preset(preset))
    position, look_at = camera_for(g, view, aspect, CAMERA_FOV)
    d = look_at - position
    d /= np.linalg.norm(d)
    right = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    tan_v = math.tan(CAMERA_FOV / 2)
    lo, hi = scene_bounds(g)
    for x in (lo[0], hi[0]):
        for y in (lo[1], hi[1]):
            for z in (lo[2], hi[2]):
                rel = np.array([x, y, z]) - position
                depth = rel @ d
                assert depth > 0
                assert abs(rel @ up) / depth <= tan_v, (view, "cut at the top or bottom")
                assert abs(rel @ right) / depth <= tan_v * aspect, (view, "cut at a side")


def test_the_box_holds_the_duct_the_cylinder_and_the_schematic() -> None:
    g = Geometry.of(ServoParams())
    lo, hi = scene_bounds(g)
    assert lo[0] < -0.05 and hi[0] > g.end_x  # the duct's and the cylinder's ends
    assert lo[2] <= g.duct_z - 0.05 and hi[2] > g.bore_r + 0.03  # the plate's bottom, the nozzle
