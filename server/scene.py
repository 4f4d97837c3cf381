"""The 3D scene of the servo valve (viser), one run per browser page.

The drawing is true to scale where the parameters give a size: the crank l2, the connecting rod l1
and the piston pin's lateral offset come from :func:`model.linkage.joints` at each frame (so the
drawing cannot drift from the physics), the piston's bore from A1, its stroke from the linkage, the
control chamber's length from V/A1 (+ y). The duct bore is not a parameter: it is drawn 100 mm.
The fixed orifice, the chamber's connection and the nozzle-baffle are a schematic beside the
cylinder, magnified (the gap is a tenth of a millimetre).

World axes: the mechanism's plane is z = 0 with the model's x (the stroke axis, parallel to the duct
axis) and y; the plate shaft is the z axis and runs down into the duct, which lies below along x.

Threads: viser's callbacks and the page's channel only set a session's inputs under its lock; one
render thread reads them and draws every client whose inputs changed, inside ``client.atomic()``
(each client has its own scene, so the per-client form of ``server.atomic()``).
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np
from numpy.typing import NDArray

from model import Scenario, ServoParams
from model.aero import load_force
from model.linkage import joints, y_of_theta
from model.results import SimResult

log = logging.getLogger(__name__)

DUCT_R = 0.05  # duct bore / 2 (m); not a model parameter, drawn at a plausible 100 mm
SCHEMATIC_RISE = 0.03  # the schematic's junction above the cylinder's far side (m)
FPS = 30.0
SERIES_KEYS = ("theta", "p2", "y", "current", "F", "gap", "setpoint", "v")
RUN_NOT_CACHED = "run_not_cached"  # the scene channel's typed error: the page runs again


def run_key(params: ServoParams, scenario: Scenario) -> str:
    """The reference of a run: a digest of its parameters and scenario (the grid does not count)."""
    text = json.dumps(
        {"params": params.model_dump(), "scenario": scenario.model_dump()}, sort_keys=True, default=str
    )
    return hashlib.sha256(text.encode()).hexdigest()[:32]


@dataclass(frozen=True)
class CachedRun:
    """What the scene needs of a run: its parameters and the series it draws (SI)."""

    params: ServoParams
    series: dict[str, NDArray[np.float64]]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.series.values())


class RunCache:
    """The recent runs, keyed by :func:`run_key`, a small LRU bounded in count and in bytes.

    ``POST /api/simulate`` and the stream put their result here and return its reference; the
    scene reads the run it shows from here, so the page sends only the reference and its clock.
    """

    def __init__(self, max_runs: int = 64, max_bytes: int = 64 * 2**20) -> None:
        self.max_runs = max_runs
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._runs: OrderedDict[str, CachedRun] = OrderedDict()
        self._bytes = 0

    def put(self, result: SimResult) -> str:
        """Keep ``result`` (its scene series) and return its reference."""
        key = run_key(result.params, result.scenario)
        series = {"t": np.asarray(result.t, dtype=np.float64)}
        for k in SERIES_KEYS:
            if k in result.series:
                series[k] = np.asarray(result.series[k], dtype=np.float64)
        run = CachedRun(result.params, series)
        with self._lock:
            old = self._runs.pop(key, None)
            if old is not None:
                self._bytes -= old.nbytes
            self._runs[key] = run
            self._bytes += run.nbytes
            while len(self._runs) > 1 and (len(self._runs) > self.max_runs or self._bytes > self.max_bytes):
                _, dropped = self._runs.popitem(last=False)
                self._bytes -= dropped.nbytes
        return key

    def get(self, key: str) -> CachedRun | None:
        """The run of ``key`` (now the most recent), or None when it is not or no longer kept."""
        with self._lock:
            run = self._runs.get(key)
            if run is not None:
                self._runs.move_to_end(key)
            return run

    def __len__(self) -> int:
        with self._lock:
            return len(self._runs)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return self._bytes


class RunNotCached(LookupError):
    """The page asked for a run the cache does not (or no longer) hold."""

    def __init__(self, key: str) -> None:
        super().__init__(f"run {key!r} is not (or no longer) kept by the server; run it again")
        self.key = key


# --- small geometry helpers -----------------------------------------------------------------------
def quat_z_to(d: np.ndarray) -> np.ndarray:
    """wxyz quaternion turning the +z axis onto the direction ``d`` (viser's cylinders run along z)."""
    d = np.asarray(d, dtype=float)
    n = np.linalg.norm(d)
    if n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    d = d / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -0.999999:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    w = 1.0 + c
    q = np.array([w, *axis])
    return q / np.linalg.norm(q)


def quat_about_z(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def pressure_colour(p2_gauge: float, full_scale: float) -> tuple[int, int, int]:
    """Blue (ambient) through yellow to red (supply) for the chamber's gauge pressure."""
    s = min(max(p2_gauge / max(full_scale, 1.0), 0.0), 1.0)
    stops = [(0.0, (40, 90, 200)), (0.5, (250, 210, 60)), (1.0, (215, 40, 40))]
    for (s0, c0), (s1, c1) in itertools.pairwise(stops):
        if s <= s1:
            f = (s - s0) / (s1 - s0)
            return tuple(round(a + f * (b - a)) for a, b in zip(c0, c1, strict=True))  # type: ignore[return-value]
    return stops[-1][1]


def _p3(xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    return np.array([float(xy[0]), float(xy[1]), z])


@dataclass(frozen=True)
class Geometry:
    """Sizes of the drawing, from the parameters (m)."""

    params: ServoParams
    bore_r: float  # piston radius from A1
    stroke: float
    e: float  # lateral offset of the stroke axis
    rod_len: float  # piston rod, pin C to the piston's middle
    piston_t: float
    head_x: float  # rod-end head of the cylinder (spring seat)
    end_x: float  # closed end of the cylinder (control chamber side)
    duct_z: float

    @classmethod
    def of(cls, p: ServoParams) -> Geometry:
        bore_r = math.sqrt(p.A1 / math.pi)
        stroke = float(p.stroke_eff)
        j0 = joints(0.0, p)
        cx0 = float(j0["piston_pin"][0])
        e = float(j0["piston_pin"][1])
        piston_t = 0.012
        rod_len = stroke + 0.035
        xp_closed = cx0 + rod_len
        head_x = cx0 - stroke + rod_len - piston_t / 2 - 0.012
        end_x = xp_closed + piston_t / 2 + p.V / p.A1
        return cls(
            p, bore_r, stroke, e, rod_len, piston_t, head_x, end_x, duct_z=-(DUCT_R + max(0.03, abs(e) * 0.2))
        )


def scene_bounds(g: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """The box (low and high corners, m) around the whole drawing: the duct and its plate, the
    linkage, the cylinder and the schematic above it (with room for the labels)."""
    top = g.bore_r + SCHEMATIC_RISE + 0.05  # the nozzle, the baffle and their labels
    lo = np.array([min(-DUCT_R, g.head_x) - 0.02, min(-DUCT_R, g.e - g.bore_r), g.duct_z - DUCT_R])
    hi = np.array([g.end_x + 0.04, max(DUCT_R, g.e + g.bore_r), top])
    return lo, hi


# the directions the camera looks from (towards the middle of the drawing), z up
CAMERA_VIEWS: dict[str, tuple[float, float, float]] = {
    "iso": (-0.45, -1.0, 0.75),
    "side": (0.0, -1.0, 0.0),
    "top": (0.0, -0.001, 1.0),
    "fit": (-0.2, -1.0, 0.35),
}
CAMERA_FOV = math.radians(75.0)  # viser's default vertical field of view


def camera_for(
    g: Geometry, view: str = "fit", aspect: float = 1.6, fov: float = CAMERA_FOV
) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) that frame the whole mechanism from ``view`` (one of CAMERA_VIEWS).

    The camera looks at the middle of :func:`scene_bounds` from the view's direction and stands
    back just far enough for every corner of that box to fall inside both fields of view
    (vertical ``fov``, ``aspect`` = width / height of the picture), with a margin.
    """
    lo, hi = scene_bounds(g)
    look_at = 0.5 * (lo + hi)
    d = np.asarray(CAMERA_VIEWS.get(view, CAMERA_VIEWS["fit"]), dtype=float)
    d /= np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    right = np.cross(z, d) if abs(d[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(d, right)
    tan_v = math.tan(0.5 * fov)
    tan_h = tan_v * max(aspect, 0.2)
    corners = np.array([[x, y, w] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for w in (lo[2], hi[2])])
    rel = corners - look_at
    need = rel @ d + np.maximum(np.abs(rel @ right) / tan_h, np.abs(rel @ up) / tan_v)
    return look_at + 1.12 * float(need.max()) * d, look_at


@dataclass
class Frame:
    """What one picture shows (SI)."""

    t: float = 0.0
    theta: float = 0.0
    p2: float = 101.325e3
    y: float = 0.0
    current: float = 0.0
    F: float = 0.0
    gap: float = 0.095e-3
    setpoint: float | None = None


@dataclass
class View:
    duct: bool = True
    schematic: bool = True
    labels: bool = True
    arrow_mm_per_n: float = 1.0
    camera: str | None = None  # a view of CAMERA_VIEWS to move the camera to at the next frame


class ClientScene:
    """The nodes of one viser client's scene and how a frame moves them."""

    def __init__(self, client: Any, geom: Geometry, session: SceneSession) -> None:
        self.client = client
        self.session = session
        self.geom = geom
        self.drawn_version = -1
        self.geom_version = -1  # which of the session's geometries the nodes show
        self.fitted_aspect: float | None = None  # the aspect of the picture last framed for
        self._build_gui()
        self._build_scene()

    # --- GUI: the callbacks only set the session's inputs under its lock --------------------------
    def _build_gui(self) -> None:
        gui = self.client.gui
        s = self.session
        with contextlib.suppress(Exception):  # the panel starts as its bar: the scene stays in view
            gui.main_panel.minimize()
        with gui.add_folder("Playback", expand_by_default=False):
            b_play = gui.add_button("Play")
            b_pause = gui.add_button("Pause")
            b_restart = gui.add_button("Restart")
        with gui.add_folder("View", expand_by_default=False):
            c_duct = gui.add_checkbox("Duct and plate", initial_value=True)
            c_schem = gui.add_checkbox("Schematic", initial_value=True)
            c_labels = gui.add_checkbox("Labels", initial_value=True)
            s_arrow = gui.add_slider("Load arrow mm/N", min=0.0, max=3.0, step=0.1, initial_value=1.0)
        with gui.add_folder("Camera", expand_by_default=False):
            b_cam = gui.add_button("Reset camera (fit)")
            b_views = gui.add_button_group("View", options=("side", "top", "iso", "fit"))
        with gui.add_folder("Readout", expand_by_default=False):
            self.gui_readout = gui.add_markdown("waiting for a run")

        b_play.on_click(lambda _: s.command("play"))
        b_pause.on_click(lambda _: s.command("pause"))
        b_restart.on_click(lambda _: s.command("restart"))

        def view_setter(attr: str, handle: Any) -> Callable[[Any], None]:
            def cb(_: Any) -> None:
                with s.lock:
                    setattr(s.view, attr, handle.value)
                    s.version += 1

            return cb

        c_duct.on_update(view_setter("duct", c_duct))
        c_schem.on_update(view_setter("schematic", c_schem))
        c_labels.on_update(view_setter("labels", c_labels))
        s_arrow.on_update(view_setter("arrow_mm_per_n", s_arrow))

        def camera_to(view: str) -> None:
            with s.lock:
                s.view.camera = view
                s.version += 1

        b_cam.on_click(lambda _: camera_to("fit"))
        b_views.on_click(lambda ev: camera_to(str(ev.target.value)))

    def set_camera(self, view: str = "fit") -> None:
        cam = self.client.camera
        aspect, fov = self._aspect() or 1.6, CAMERA_FOV
        with contextlib.suppress(Exception):
            given = float(cam.fov)
            if math.isfinite(given) and 0.0 < given < math.pi:
                fov = given
        position, look_at = camera_for(self.geom, view, aspect, fov)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(look_at))):
            return  # never a camera at NaN: the picture would go blank until the next framing
        cam.up_direction = (0.0, 0.0, 1.0)
        cam.look_at = look_at
        cam.position = position

    def _aspect(self) -> float | None:
        try:
            aspect = float(self.client.camera.aspect)
        except (AssertionError, ZeroDivisionError):  # the client has not reported its camera yet
            return None
        # a picture of zero height (a hidden or resizing iframe) reports NaN or infinity
        return aspect if math.isfinite(aspect) and aspect > 0.0 else None

    # --- the scene -----------------------------------------------------------------------------
    def _build_scene(self) -> None:
        sc = self.client.scene
        g = self.geom
        p = g.params
        sc.set_up_direction("+z")
        # New geometry: drop the old nodes and build under a fresh root, so that no update can
        # reach a node of the old build.
        for h in getattr(self, "_roots", []):
            with contextlib.suppress(Exception):
                h.remove()
        self._gen = getattr(self, "_gen", 0) + 1
        r = f"/apu{self._gen}"
        self._roots = [sc.add_frame(r, show_axes=False)]
        steel, dark = (170, 175, 185), (70, 75, 85)
        # duct and plate
        self.duct = sc.add_cylinder(
            f"{r}/duct",
            radius=DUCT_R,
            height=0.26,
            color=(120, 170, 230),
            opacity=0.18,
            side="double",
            wxyz=quat_z_to(np.array([1, 0, 0])),
            position=(0.0, 0.0, g.duct_z),
            cast_shadow=False,
        )
        self.plate = sc.add_frame(f"{r}/plate", show_axes=False, position=(0.0, 0.0, g.duct_z))
        sc.add_cylinder(
            f"{r}/plate/disc",
            radius=DUCT_R * 0.97,
            height=0.003,
            color=(200, 120, 40),
            wxyz=quat_z_to(np.array([1, 0, 0])),
        )
        top = 0.012
        sc.add_cylinder(
            f"{r}/shaft",
            radius=0.004,
            height=top - (g.duct_z - DUCT_R),
            color=dark,
            position=(0.0, 0.0, 0.5 * (top + g.duct_z - DUCT_R)),
        )
        # crank O-B: a frame turning about the shaft by theta + b0
        self.crank = sc.add_frame(f"{r}/crank", show_axes=False, wxyz=quat_about_z(p.b0))
        sc.add_box(
            f"{r}/crank/arm",
            dimensions=(p.l2, 0.008, 0.006),
            color=(60, 120, 200),
            position=(p.l2 / 2, 0.0, 0.0),
        )
        self.j_o = sc.add_icosphere(f"{r}/joint_O", radius=0.006, color=dark)
        self.j_b = sc.add_icosphere(f"{r}/joint_B", radius=0.0055, color=(230, 230, 230))
        self.j_c = sc.add_icosphere(f"{r}/joint_C", radius=0.0055, color=(230, 230, 230))
        self.rod = sc.add_cylinder(f"{r}/rod_l1", radius=0.0035, height=p.l1, color=(60, 160, 90))
        # actuator: tube, piston, piston rod, chamber (coloured by p2), spring
        tube_len = g.end_x - g.head_x
        ax = quat_z_to(np.array([1, 0, 0]))
        self.tube = sc.add_cylinder(
            f"{r}/actuator/tube",
            radius=g.bore_r + 0.003,
            height=tube_len,
            color=(200, 205, 215),
            opacity=0.22,
            side="double",
            wxyz=ax,
            position=(g.head_x + tube_len / 2, g.e, 0.0),
            cast_shadow=False,
        )
        sc.add_cylinder(
            f"{r}/actuator/end_cap",
            radius=g.bore_r + 0.003,
            height=0.004,
            color=dark,
            wxyz=ax,
            position=(g.end_x + 0.002, g.e, 0.0),
        )
        sc.add_cylinder(
            f"{r}/actuator/head",
            radius=g.bore_r + 0.003,
            height=0.004,
            color=dark,
            wxyz=ax,
            position=(g.head_x - 0.002, g.e, 0.0),
            opacity=0.6,
        )
        self.piston = sc.add_cylinder(
            f"{r}/actuator/piston", radius=g.bore_r * 0.98, height=g.piston_t, color=steel, wxyz=ax
        )
        self.prod = sc.add_cylinder(
            f"{r}/actuator/piston_rod", radius=0.005, height=g.rod_len, color=steel, wxyz=ax
        )
        self.chamber = sc.add_cylinder(
            f"{r}/actuator/chamber",
            radius=g.bore_r * 0.96,
            height=0.01,
            color=pressure_colour(0.0, 1.0),
            opacity=0.55,
            wxyz=ax,
            cast_shadow=False,
        )
        self.spring = sc.add_line_segments(
            f"{r}/actuator/spring",
            points=self._spring_points(0.05),
            colors=(90, 90, 90),
            thickness=2.0,
            thickness_units="screen",
        )
        # load arrow on the piston pin, along the stroke axis (F > 0 pushes towards closing)
        self.arrow = sc.add_arrows(
            f"{r}/load",
            points=np.zeros((1, 2, 3)) + 1e-6,
            colors=(220, 30, 30),
            shaft_radius=0.0025,
            head_radius=0.006,
            head_length=0.012,
        )
        # schematic beside the cylinder's closed end
        self._build_schematic(r)
        # labels
        self.l_theta = sc.add_label(
            f"{r}/labels/theta", "theta", position=(0.0, -DUCT_R, g.duct_z + DUCT_R), anchor="bottom-right"
        )
        self.l_p2 = sc.add_label(
            f"{r}/labels/p2",
            "p2",
            position=(g.end_x - 0.01, g.e - g.bore_r, -g.bore_r - 0.004),
            anchor="top-center",
        )
        self.l_y = sc.add_label(
            f"{r}/labels/y", "y", position=(g.head_x, g.e - g.bore_r, g.bore_r), anchor="bottom-center"
        )
        self.l_t = sc.add_label(
            f"{r}/labels/t", "t", position=(0.0, -DUCT_R - 0.005, g.duct_z - DUCT_R), anchor="top-left"
        )
        sc.add_grid(
            f"{r}/grid",
            width=0.4,
            height=0.26,
            cell_size=0.02,
            section_size=0.1,
            position=(0.1, 0.0, g.duct_z - DUCT_R - 0.002),
            plane="xy",
        )

    def _build_schematic(self, r: str) -> None:
        """Supply -> fixed orifice -> junction -> chamber port, and junction -> nozzle -> baffle.

        Drawn upright above the cylinder's closed end, in the vertical plane of the stroke axis,
        so that it faces the side and the default views; diameters x10, the gap x100. The labels
        sit on alternate sides of the pipes (the orifice's below, the supply's beyond its end,
        the nozzle's left of it, the gap's right of the baffle) so that they do not collide.
        """
        sc = self.client.scene
        g = self.geom
        p = g.params
        y0 = g.e
        mag = 10.0
        pipe = (110, 110, 120)
        dark = (60, 60, 70)

        def at(x: float, h: float) -> list[float]:
            return [x, y0, h]

        jx, jz = g.end_x + 0.012, g.bore_r + SCHEMATIC_RISE  # the junction, above the port
        ox = jx - 0.04  # the fixed orifice, on the supply branch (towards -x)
        sx = jx - 0.085  # the supply
        self.sch_nodes = []
        segs = np.array(
            [
                [[g.end_x + 0.004, y0, 0.0], at(jx, 0.0)],
                [at(jx, 0.0), at(jx, jz)],  # up to the junction
                [at(jx, jz), at(ox + 0.008, jz)],  # junction to the orifice
                [at(ox - 0.008, jz), at(sx, jz)],  # orifice to the supply
                [at(jx, jz), at(jx, jz + 0.018)],  # junction to the nozzle
            ]
        )
        self.sch_nodes.append(
            sc.add_line_segments(
                f"{r}/schematic/pipes", points=segs, colors=pipe, thickness=3.0, thickness_units="screen"
            )
        )
        d1v = max(p.d1 * mag, 0.002)
        for side in (-1, 1):
            self.sch_nodes.append(
                sc.add_box(
                    f"{r}/schematic/orifice{side}",
                    dimensions=(0.004, 0.007, 0.007),
                    color=dark,
                    position=at(ox, jz + side * (d1v / 2 + 0.0035)),
                )
            )
        small = {"font_screen_scale": 0.7}
        self.sch_nodes.append(
            sc.add_label(
                f"{r}/schematic/l_orifice",
                f"orifice d1 = {p.d1 * 1e3:.2f} mm",
                position=at(ox, jz - d1v / 2 - 0.009),
                anchor="top-center",
                **small,
            )
        )
        self.sch_nodes.append(
            sc.add_label(
                f"{r}/schematic/l_supply",
                f"supply p1 = {p.p1 / 1e3:.1f} kPa abs",
                position=at(sx - 0.003, jz),
                anchor="center-right",
                **small,
            )
        )
        d2v = max(p.d2 * mag, 0.004)
        self.nozzle_tip = jz + 0.03
        self.sch_nodes.append(
            sc.add_cylinder(
                f"{r}/schematic/nozzle",
                radius=d2v / 2 * 0.6 + 0.002,
                height=0.012,
                color=dark,
                position=at(jx, self.nozzle_tip - 0.006),
            )
        )
        self.baffle = sc.add_box(
            f"{r}/schematic/baffle",
            dimensions=(d2v + 0.02, 0.012, 0.004),
            color=(200, 120, 40),
            position=at(jx, self.nozzle_tip + 0.01),
        )
        self.sch_nodes.append(self.baffle)
        self.sch_nodes.append(
            sc.add_label(
                f"{r}/schematic/l_nozzle",
                f"nozzle d2 = {p.d2 * 1e3:.2f} mm",
                position=at(jx - d2v / 2 - 0.006, self.nozzle_tip - 0.006),
                anchor="center-right",
                **small,
            )
        )
        self.l_gap = sc.add_label(
            f"{r}/schematic/l_gap",
            "gap",
            position=at(jx + d2v / 2 + 0.014, self.nozzle_tip + 0.01),
            anchor="center-left",
            **small,
        )
        self.sch_nodes.append(self.l_gap)

    def _spring_points(self, length: float) -> np.ndarray:
        """Line segments of a helical spring from the rod-end head, ``length`` long, along +x."""
        g = self.geom
        coils, per = 9, 20
        s = np.linspace(0.0, 1.0, coils * per + 1)
        r = g.bore_r * 0.78
        x = g.head_x + s * length
        yy = g.e + r * np.cos(2 * np.pi * coils * s)
        zz = r * np.sin(2 * np.pi * coils * s)
        pts = np.stack([x, yy, zz], axis=-1)
        return np.stack([pts[:-1], pts[1:]], axis=1)

    # --- one frame -----------------------------------------------------------------------------
    def draw(self, f: Frame, view: View) -> None:
        g = self.geom
        p = g.params
        j = joints(f.theta, p)
        o, b, c = _p3(j["shaft"]), _p3(j["crank_pin"]), _p3(j["piston_pin"])
        xp = float(c[0]) + g.rod_len  # the piston's middle
        gauge = f.p2 - p.p0
        full = max(p.p1 - p.p0, 1.0)
        with self.client.atomic():
            camera = view.camera
            aspect = self._aspect()
            if (
                camera is None
                and aspect
                and (self.fitted_aspect is None or abs(aspect / self.fitted_aspect - 1.0) > 0.1)
            ):
                camera = "fit"  # the client said its picture's size, or it changed: frame for it
            if camera:
                self.set_camera(camera)
                self.fitted_aspect = aspect
            self.plate.wxyz = quat_about_z(f.theta)
            self.crank.wxyz = quat_about_z(f.theta + p.b0)
            self.j_o.position = o
            self.j_b.position = b
            self.j_c.position = c
            self.rod.position = 0.5 * (b + c)
            self.rod.wxyz = quat_z_to(c - b)
            self.piston.position = (xp, g.e, 0.0)
            self.prod.position = (0.5 * (float(c[0]) + xp), g.e, 0.0)
            face = xp + g.piston_t / 2
            ch_len = max(g.end_x - face, 1e-4)
            self.chamber.height = ch_len
            self.chamber.position = (face + ch_len / 2, g.e, 0.0)
            self.chamber.color = pressure_colour(gauge, full)
            self.spring.points = self._spring_points(max(xp - g.piston_t / 2 - g.head_x, 0.004))
            k = view.arrow_mm_per_n * 1e-3
            tip = c + np.array([f.F * k, 0.0, 0.0])
            self.arrow.points = np.array(
                [[c + np.array([0.0, 0.0, 0.012]), tip + np.array([0.0, 0.0, 0.012])]]
            )
            self.arrow.visible = abs(f.F * k) > 2e-3
            gap_drawn = min(max(f.gap, 0.0) * 100.0, 0.04)
            self.baffle.position = (g.end_x + 0.012, g.e, self.nozzle_tip + 0.002 + gap_drawn)
            for n in (self.duct, self.plate):
                n.visible = view.duct
            for n in self.sch_nodes:
                n.visible = view.schematic
            for lab in (self.l_theta, self.l_p2, self.l_y, self.l_t):
                lab.visible = view.labels
            self.l_theta.text = f"theta = {math.degrees(f.theta):.1f} deg"
            self.l_p2.text = f"p2 = {gauge / 1e3:.1f} kPa gauge"
            self.l_y.text = f"y = {f.y * 1e3:.1f} mm"
            sp = "" if f.setpoint is None else f", setpoint {math.degrees(f.setpoint):.0f} deg"
            self.l_t.text = f"t = {f.t:.2f} s, i = {f.current * 1e3:.1f} mA, F = {f.F:.1f} N{sp}"
            self.l_gap.text = f"gap {f.gap * 1e3:.4f} mm (drawn x100)"
            self.gui_readout.content = (
                f"**t** {f.t:.3f} s  \n**theta** {math.degrees(f.theta):.2f} deg  \n"
                f"**p2** {gauge / 1e3:.2f} kPa gauge  \n**y** {f.y * 1e3:.2f} mm  \n"
                f"**current** {f.current * 1e3:.2f} mA  \n**load F** {f.F:.1f} N"
            )


@dataclass
class SceneSession:
    """One browser page's scene: its inputs (set under ``lock``) and its viser clients."""

    sid: str
    lock: threading.Lock = field(default_factory=threading.Lock)
    params: ServoParams = field(default_factory=ServoParams)
    geom_version: int = 0
    run: dict[str, NDArray[np.float64]] | None = None
    run_key: str | None = None
    runs: RunCache | None = None
    t: float = 0.0
    live: Frame | None = None
    view: View = field(default_factory=View)
    version: int = 0
    clients: dict[int, ClientScene] = field(default_factory=dict)
    listeners: list[Callable[[dict[str, Any]], None]] = field(default_factory=list)
    touched: float = field(default_factory=time.monotonic)

    # --- inputs, from the page's channel ------------------------------------------------------
    def handle(self, msg: dict[str, Any]) -> None:
        """Apply one message of the page's channel (see :func:`server.dashboard._scene_channel`).

        ``{"type": "show", "run": <reference>, "t": <s>}`` shows a run of the server's
        :class:`RunCache` at a time (raises :class:`RunNotCached` for a reference it does not
        hold), ``{"type": "time", "t": <s>}`` moves the clock. No series ever comes this way.
        """
        kind = msg.get("type")
        if kind == "show":
            self.show(str(msg["run"]), float(msg.get("t", 0.0)))
        elif kind == "time":
            with self.lock:
                self.t = float(msg["t"])
                self.live = None
                self.version += 1
        else:
            raise ValueError(f"unknown message type {kind!r}; allowed: show, time")
        self.touched = time.monotonic()

    def show(self, key: str, t: float = 0.0) -> None:
        """Show the cached run ``key`` from time ``t``."""
        run = self.runs.get(key) if self.runs is not None else None
        if run is None:
            raise RunNotCached(key)
        with self.lock:
            if run.params != self.params:
                self.params = run.params
                self.geom_version += 1
            self.run = run.series
            self.run_key = key
            self.live = None
            self.t = t
            self.version += 1

    def live_state(self, state: dict[str, Any]) -> None:
        """A live session's state (SI), pushed by the server's live session itself."""
        fr = Frame(
            t=float(state.get("t", 0.0)),
            theta=float(state["theta"]),
            p2=float(state["p2"]),
            current=float(state.get("current") or 0.0),
        )
        with self.lock:
            p = self.params
            fr.y = float(state["y"]) if state.get("y") is not None else float(y_of_theta(fr.theta, p))
            fr.F = float(state["F"]) if state.get("F") is not None else float(load_force(fr.theta, p))
            if state.get("gap") is not None:
                fr.gap = float(state["gap"])
            if state.get("setpoint") is not None:
                fr.setpoint = float(state["setpoint"])
            self.live = fr
            self.version += 1

    def live_ended(self) -> None:
        """The live session closed: back to the run (if any) at the page's time."""
        with self.lock:
            self.live = None
            self.version += 1

    def command(self, action: str) -> None:
        """A button of the scene's own GUI: tell the page (which owns the playback clock)."""
        with self.lock:
            listeners = list(self.listeners)
        for cb in listeners:
            cb({"type": "command", "action": action})

    def frame(self) -> Frame:
        """The picture the inputs ask for (call under ``lock``)."""
        if self.live is not None:
            return self.live
        run = self.run
        if run is None:
            return Frame(p2=self.params.p0, gap=self.params.lc0)
        t = run["t"]
        tt = min(max(self.t, float(t[0])), float(t[-1]))

        def at(k: str, default: float) -> float:
            if k not in run:
                return default
            v = float(np.interp(tt, t, run[k]))
            return v if math.isfinite(v) else default

        theta = at("theta", 0.0)
        fr = Frame(t=tt, theta=theta, p2=at("p2", self.params.p0), current=at("current", 0.0))
        fr.y = at("y", float(y_of_theta(theta, self.params)))
        fr.F = at("F", float(load_force(theta, self.params)))
        fr.gap = at("gap", self.params.lc0)
        if "setpoint" in run:
            fr.setpoint = at("setpoint", 0.0)
        return fr


# viser's version this module was written for: see connection_path.
VISER_VERSION = "1.1.1"


class ViserChanged(RuntimeError):
    """viser no longer has the private attribute :func:`connection_path` reads."""


def connection_path(server: Any, client_id: int) -> str | None:
    """The request path (with its query) of a viser client's websocket connection.

    viser has no public API for this: neither ``ClientHandle`` (client_id, scene, gui, camera,
    local_storage) nor ``ViserServer`` exposes a connection's request. ``local_storage`` is
    public, but the browser's localStorage is shared by every tab of the origin, so it cannot tell
    two pages apart. This is the one read of viser's private state, written for viser
    :data:`VISER_VERSION`: ``server._websock_server._live_connections[client_id].request.path``
    (a ``websockets`` ``ServerConnection``). ``api_tests/test_dashboard.py`` fails with a clear
    message when viser changes it. None when the client has gone already; raises
    :class:`ViserChanged` when the attribute is not there.
    """
    try:
        live = server._websock_server._live_connections
    except AttributeError as exc:
        raise ViserChanged(
            f"viser's ViserServer._websock_server._live_connections is gone (this was written for "
            f"viser {VISER_VERSION}): server.scene.connection_path must find the connection's "
            "request path another way"
        ) from exc
    conn = live.get(client_id)
    if conn is None:
        return None
    try:
        return str(conn.request.path)
    except AttributeError as exc:
        raise ViserChanged(
            f"viser's connection object has no request.path (written for viser {VISER_VERSION})"
        ) from exc


MAX_SESSIONS = 500  # pages with a scene at once; a bound on what random session ids can cost


class SceneHub:
    """Every session's scene on one viser server, and the thread that draws them."""

    def __init__(self, server: Any, runs: RunCache | None = None) -> None:
        self.server = server
        self.runs = runs if runs is not None else RunCache()
        self.lock = threading.Lock()
        self.sessions: dict[str, SceneSession] = {}
        self._pending: list[tuple[Any, str]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._owner: dict[int, str] = {}
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        # the whole mechanism in view at the start, the scene's own panel minimised to its bar
        # (it would cover a third of the picture; one click opens it)
        # (an aspect of 1: the page's scene is at least as wide as it is tall)
        position, look_at = camera_for(Geometry.of(ServoParams()), "fit", 1.0, server.initial_camera.fov)
        server.initial_camera.position = tuple(position)
        server.initial_camera.look_at = tuple(look_at)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        with contextlib.suppress(Exception):
            server.gui.configure_theme(control_width="small", show_share_button=False, dark_mode=False)
        with contextlib.suppress(Exception):
            server.gui.main_panel.minimize()

    # --- sessions --------------------------------------------------------------------------------
    def session(self, sid: str) -> SceneSession:
        with self.lock:
            s = self.sessions.get(sid)
            if s is None:
                s = self.sessions[sid] = SceneSession(sid, runs=self.runs)
            return s

    def existing(self, sid: str) -> SceneSession | None:
        """The session ``sid`` if a page or a scene client has it open (never creates one)."""
        with self.lock:
            return self.sessions.get(sid)

    def open(self, sid: str, notify: Callable[[dict[str, Any]], None]) -> SceneSession | None:
        """The page's channel opened: listen for the scene's commands (None: too many sessions)."""
        with self.lock:
            if sid not in self.sessions and len(self.sessions) >= MAX_SESSIONS:
                return None
        s = self.session(sid)
        with s.lock:
            s.listeners.append(notify)
            n = len(s.clients)
        notify({"type": "hello", "session": sid, "clients": n})
        return s

    def close(self, sid: str, notify: Callable[[dict[str, Any]], None]) -> None:
        with self.lock:
            s = self.sessions.get(sid)
        if s is None:
            return
        with s.lock:
            with contextlib.suppress(ValueError):
                s.listeners.remove(notify)
            empty = not s.listeners and not s.clients
        if empty:
            with self.lock:
                self.sessions.pop(sid, None)

    def _client_sid(self, client: Any) -> str:
        """The session the relay tagged this viser client's connection with (its upstream query)."""
        try:
            path = connection_path(self.server, client.client_id)
        except ViserChanged:
            log.exception("scene: cannot read a viser client's session")
            path = None
        sid = parse_qs(urlsplit(path).query).get("session", [""])[0] if path else ""
        # an untagged client (viser reached directly): a scene of its own
        return sid or f"client-{client.client_id}"

    def _on_connect(self, client: Any) -> None:
        sid = self._client_sid(client)
        with self.lock:
            self._pending.append((client, sid))

    def _on_disconnect(self, client: Any) -> None:
        with self.lock:
            sid = self._owner.pop(client.client_id, None)
            s = self.sessions.get(sid) if sid else None
        if s is None:
            return
        with s.lock:
            s.clients.pop(client.client_id, None)
            n = len(s.clients)
            listeners = list(s.listeners)
            empty = not s.listeners and not s.clients
        for cb in listeners:
            cb({"type": "hello", "session": s.sid, "clients": n})
        if empty:
            with self.lock:
                self.sessions.pop(s.sid, None)

    # --- drawing ---------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="scene-render", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _attach_pending(self) -> None:
        with self.lock:
            pending, self._pending = self._pending, []
        for client, sid in pending:
            s = self.session(sid)
            with s.lock:
                geom, gv = Geometry.of(s.params), s.geom_version
            try:
                cs = ClientScene(client, geom, s)
            except Exception:
                log.exception("scene: building a client's scene failed")
                continue
            cs.geom_version = gv  # newer parameters since then: the render loop rebuilds
            with s.lock:
                s.clients[client.client_id] = cs
                listeners = list(s.listeners)
                n = len(s.clients)
            with self.lock:
                self._owner[client.client_id] = sid
            for cb in listeners:
                cb({"type": "hello", "session": sid, "clients": n})

    def _loop(self) -> None:
        period = 1.0 / FPS
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self._attach_pending()
                self._draw_all()
            except Exception:
                log.exception("scene: a frame failed")
            self._stop.wait(max(period - (time.monotonic() - t0), 0.002))

    def _draw_all(self) -> None:
        with self.lock:
            sessions = list(self.sessions.values())
        for s in sessions:
            with s.lock:
                clients = list(s.clients.values())
                if not clients:
                    continue
                version, gv = s.version, s.geom_version
                frame = s.frame()
                view = View(**vars(s.view))
                s.view.camera = None
                params = s.params
            for cs in clients:
                if cs.geom_version != gv:
                    cs.geom = Geometry.of(params)
                    cs._build_scene()
                    cs.geom_version = gv
                    cs.drawn_version = -1
                if cs.drawn_version == version and not view.camera:
                    continue
                try:
                    cs.draw(frame, view)
                    cs.drawn_version = version
                except Exception:
                    with s.lock:
                        gone = cs.client.client_id not in s.clients
                    if not gone:  # a client that just left cannot be drawn: no news
                        log.exception("scene: drawing a client failed")
