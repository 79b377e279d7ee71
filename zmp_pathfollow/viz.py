"""Meshcat scene of a walk: the robot from its URDF, the ground, the ZMP, the footprints, a side camera.

The same scene serves two uses: a live replay in a browser (`replay_live`, a meshcat server the
browser connects to) and a self-contained HTML page that plays the whole walk offline
(`export_html`, a `meshcat.animation.Animation` frozen into `Visualizer.static_html()`).

The ZMP always lies under the stance sole, where the foot hides it. So the scene also draws a "ZMP
lane" on the ground between the robot and the camera: a dark bar from the stance heel to the stance
toe and a red disc at the ZMP, both at the world x of the real ones. The ZMP is seen moving along the
sole from the side, as in the paper's Fig. 6.
"""
from __future__ import annotations

import contextlib
import html as html_lib
import io
import math
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation
from pinocchio.visualize import MeshcatVisualizer

from .description import SIDES
from .errors import ModelError
from .model import Biped, planar_root_joint

if TYPE_CHECKING:
    from .simulate import SimulationLog

#: Frame rate of the exported animation [frames/s]: smooth enough, and keeps the page small.
DEFAULT_FPS = 40.0
#: Side camera: distance from the robot's sagittal plane [m], height of the point it looks at above
#: the ground [m] (it follows the torso), and how far above that point it sits [m] (a slight
#: downward view shows the footprints and the ZMP lane).
CAMERA_DISTANCE = 2.1
CAMERA_TARGET_HEIGHT = 0.55
CAMERA_ELEVATION = 0.30
#: Lateral position of the ZMP lane [m] (negative y is the camera side).
ZMP_LANE_Y = -0.30
#: Thickness of the drawn ground markings [m].
MARK_THICKNESS = 0.004

_GROUND_RGB = 0xD9D9D4
_LANE_RGB = 0x3A3A3A
_ZMP_RGB = 0xE0102F
_FOOTPRINT_RGB = {"left": 0xB9CCF0, "right": 0xF6CDAE}  # pale tints of the legs' URDF colours


@dataclass(frozen=True)
class Footprint:
    """Where a stance sole stood: its side, the world x of its sole origin [m], from time `t_on` [s]."""

    side: str
    x: float
    t_on: float


@dataclass(frozen=True)
class Motion:
    """What the viewer shows, sampled in time.

    `t` (n,) [s]; `q_f` (n, 9) floating configurations of the Pinocchio planar model; `zmp_x` (n,) the
    world x of the ZMP [m]; `stance_x` (n,) the world x of the stance sole origin [m]; `footprints`
    in the order the feet were placed.
    """

    t: np.ndarray
    q_f: np.ndarray
    zmp_x: np.ndarray
    stance_x: np.ndarray
    footprints: tuple[Footprint, ...]

    def __post_init__(self) -> None:
        n = len(self.t)
        if n == 0:
            raise ValueError("a motion needs at least one sample")
        for name in ("q_f", "zmp_x", "stance_x"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Motion.{name} has {len(getattr(self, name))} samples, t has {n}")

    @property
    def duration(self) -> float:
        """Time span of the motion [s]."""
        return float(self.t[-1] - self.t[0])

    def frame_indices(self, fps: float) -> np.ndarray:
        """Sample indices closest to a clock at `fps` frames per second, always ending on the last."""
        times = np.arange(self.t[0], self.t[-1], 1.0 / fps)
        idx = np.clip(np.searchsorted(self.t, times), 0, len(self.t) - 1)
        if idx.size == 0 or idx[-1] != len(self.t) - 1:
            idx = np.append(idx, len(self.t) - 1)
        return idx


def motion_from_log(log: SimulationLog) -> Motion:
    """The viewer's motion from a simulation log: the world ZMP and a footprint per stance phase."""
    t = np.asarray(log.t, dtype=float)
    stance_x = np.asarray(log.stance_x, dtype=float)
    sides = np.asarray(log.stance_side).astype(int)
    starts = np.flatnonzero(np.r_[True, (np.diff(sides) != 0) | (np.diff(stance_x) != 0)])
    footprints = tuple(Footprint(side=SIDES[sides[i]], x=float(stance_x[i]), t_on=float(t[i])) for i in starts)
    return Motion(t=t, q_f=np.asarray(log.q_f, dtype=float), zmp_x=stance_x + np.asarray(log.zmp, dtype=float),
                  stance_x=stance_x, footprints=footprints)


def _quietly(factory: Callable[[], meshcat.Visualizer]) -> meshcat.Visualizer:
    """Start a meshcat server without its banner on stdout (the caller prints the URL if it wants)."""
    with contextlib.redirect_stdout(io.StringIO()):
        return factory()


class WalkScene:
    """A meshcat viewer holding the biped, the ground, the ZMP marker, the footprints and the camera.

    Starts its own meshcat server (bundled viewer, works offline); `close()` stops it. Use as a
    context manager so the server never outlives the scene.
    """

    def __init__(self, biped: Biped, ground_x: tuple[float, float] = (-1.0, 4.0)):
        self.biped = biped
        self.description = biped.description
        try:
            self.model, self.visual_model = pin.buildModelsFromUrdf(
                str(biped.urdf_path), package_dirs=[str(biped.urdf_path.parent)],
                root_joint=planar_root_joint(), geometry_types=pin.GeometryType.VISUAL)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"cannot load the visual model ({exc})", path=str(biped.urdf_path)) from None
        if list(self.model.names) != list(biped.model.names):
            raise ModelError("the visual model's joints differ from the dynamic model's",
                             path=str(biped.urdf_path))
        if len(self.visual_model.geometryObjects) == 0:
            raise ModelError("the URDF has no visual geometry to draw", path=str(biped.urdf_path))
        self.vis = _quietly(meshcat.Visualizer)
        try:
            self._viz = MeshcatVisualizer(self.model, None, self.visual_model)
            self._viz.initViewer(viewer=self.vis)
            self._viz.loadViewerModel(rootNodeName="biped")
            self._data = self.model.createData()
            self._visual_data = pin.GeometryData(self.visual_model)
            self._lane_offset = (self.description.heel_x + self.description.toe_x) / 2.0
            self._side_y = self._sole_lateral_offsets()
            self._footprint_count = 0
            self._draw_environment(ground_x)
        except BaseException:
            self.close()
            raise

    # -- lifecycle ------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """Address of the live viewer."""
        return self.vis.url()

    def close(self) -> None:
        """Stop the meshcat server process."""
        proc = getattr(self.vis.window, "server_proc", None) if hasattr(self, "vis") else None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def __enter__(self) -> WalkScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- static content ---------------------------------------------------------------------------
    def _sole_lateral_offsets(self) -> dict[str, float]:
        """The y of each sole at q_f = 0: where that side's footprints are drawn [m]."""
        pin.framesForwardKinematics(self.model, self._data, pin.neutral(self.model))
        return {side: float(self._data.oMf[self.model.getFrameId(self.description.sole(side))].translation[1])
                for side in SIDES}

    def _draw_environment(self, ground_x: tuple[float, float]) -> None:
        vis = self.vis
        # A neutral background: the legs' blue and orange are then the only saturated colours on
        # screen apart from the red ZMP disc, which is what the rendering test counts.
        vis["/Background"].set_property("top_color", [0.97, 0.97, 0.97])
        vis["/Background"].set_property("bottom_color", [0.80, 0.80, 0.80])
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        self.set_ground(ground_x)
        lane_len = self.description.foot_length
        vis["zmp/sole"].set_object(mg.Box([lane_len, 0.05, MARK_THICKNESS]),
                                   mg.MeshLambertMaterial(color=_LANE_RGB))
        vis["zmp/point"].set_object(mg.Cylinder(MARK_THICKNESS * 1.5, 0.03),
                                    mg.MeshLambertMaterial(color=_ZMP_RGB))
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [0.0, CAMERA_ELEVATION, CAMERA_DISTANCE])

    def set_ground(self, ground_x: tuple[float, float]) -> None:
        """A ground slab covering x in `ground_x` [m], its top face at z = 0."""
        x0, x1 = ground_x
        self.vis["ground"].set_object(mg.Box([x1 - x0, 1.6, 0.02]), mg.MeshLambertMaterial(color=_GROUND_RGB))
        self.vis["ground"].set_transform(tf.translation_matrix([(x0 + x1) / 2.0, 0.0, -0.01]))

    def add_footprints(self, footprints: Sequence[Footprint]) -> list[str]:
        """Draw thin sole-shaped boxes where each foot stood; returns their scene paths."""
        d = self.description
        paths = []
        for fp in footprints:
            path = f"footprints/{self._footprint_count}"
            self._footprint_count += 1
            self.vis[path].set_object(mg.Box([d.foot_length, 0.09, MARK_THICKNESS]),
                                      mg.MeshLambertMaterial(color=_FOOTPRINT_RGB[fp.side]))
            self.vis[path].set_transform(tf.translation_matrix(
                [fp.x + self._lane_offset, self._side_y[fp.side], MARK_THICKNESS / 2.0]))
            paths.append(path)
        return paths

    # -- one frame --------------------------------------------------------------------------------
    def _frame_transforms(self, q_f: np.ndarray, zmp_x: float, stance_x: float) -> dict[str, np.ndarray]:
        """Scene path -> 4x4 transform of everything that moves, for one sample."""
        pin.forwardKinematics(self.model, self._data, q_f)
        pin.updateGeometryPlacements(self.model, self._data, self.visual_model, self._visual_data)
        out = {}
        for gid, obj in enumerate(self.visual_model.geometryObjects):
            T = self._visual_data.oMg[gid].homogeneous @ np.diag(np.r_[obj.meshScale, 1.0])
            out[self._viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)] = T
        out["zmp/sole"] = tf.translation_matrix([stance_x + self._lane_offset, ZMP_LANE_Y, MARK_THICKNESS / 2])
        # meshcat cylinders run along y: turn the disc so its axis is vertical
        out["zmp/point"] = tf.translation_matrix([zmp_x, ZMP_LANE_Y, 1.5 * MARK_THICKNESS]) @ \
            tf.rotation_matrix(math.pi / 2.0, [1.0, 0.0, 0.0])
        # The camera follows by moving the world instead: meshcat's orbit controls keep the camera
        # aimed at the world origin, so translating `/Cameras/default` would turn the view oblique.
        out["/meshcat"] = tf.translation_matrix([-float(q_f[0]), 0.0, -CAMERA_TARGET_HEIGHT])
        return out

    def show(self, motion: Motion, index: int) -> None:
        """Put the scene in the state of sample `index` (live viewer)."""
        for path, T in self._frame_transforms(motion.q_f[index], motion.zmp_x[index],
                                              motion.stance_x[index]).items():
            self.vis[path].set_transform(T)

    # -- animation --------------------------------------------------------------------------------
    def animation(self, motion: Motion, fps: float = DEFAULT_FPS) -> Animation:
        """The whole motion as a meshcat animation at `fps`; footprints appear when the foot lands."""
        paths = self.add_footprints(motion.footprints)
        anim = Animation(default_framerate=fps)
        for frame, idx in enumerate(motion.frame_indices(fps)):
            with anim.at_frame(self.vis, frame) as f:
                for path, T in self._frame_transforms(motion.q_f[idx], motion.zmp_x[idx],
                                                      motion.stance_x[idx]).items():
                    f[path].set_transform(T)
                t = motion.t[idx]
                for path, fp in zip(paths, motion.footprints, strict=True):
                    if frame == 0 or abs(t - fp.t_on) < 0.5 / fps:
                        f[path].set_property("visible", "boolean", bool(t >= fp.t_on - 0.5 / fps))
        return anim

    def fit_ground(self, motion: Motion) -> None:
        """Resize the ground to the walked distance with a margin."""
        x = motion.q_f[:, 0]
        self.set_ground((float(x.min()) - 1.5, float(x.max()) + 1.5))


@dataclass(frozen=True)
class HtmlExport:
    """A written animation page: its path, size [bytes], number of frames and duration [s]."""

    path: Path
    size: int
    frames: int
    duration: float


#: Legend drawn over the exported page (the scene's markers are not self-explanatory).
LEGEND = ("red disc: ZMP &middot; dark bar: stance sole, heel to toe &middot; "
          "pale soles: footprints &middot; blue: left leg, orange: right leg")
_CAPTION_STYLE = ("position:absolute;left:10px;bottom:8px;z-index:10;font:13px sans-serif;color:#333;"
                  "background:rgba(255,255,255,0.75);padding:4px 8px;border-radius:3px")


def _with_caption(page: str, title: str) -> str:
    """The static page with a title and a legend over the scene (plain HTML, nothing fetched)."""
    text = html_lib.escape(title)
    page = page.replace("<title>MeshCat</title>", f"<title>{text}</title>", 1)
    caption = f'<div style="{_CAPTION_STYLE}"><b>{text}</b><br>{LEGEND}</div>'
    return page.replace("<body>", "<body>" + caption, 1)


def export_html(biped: Biped, motion: Motion, path: str | Path, fps: float = DEFAULT_FPS,
                title: str = "zmp_pathfollow walk") -> HtmlExport:
    """Write a self-contained HTML page that plays the walk offline (no server, no network)."""
    path = Path(path)
    with WalkScene(biped) as scene:
        scene.fit_ground(motion)
        anim = scene.animation(motion, fps)
        scene.show(motion, 0)
        scene.vis.set_animation(anim, play=True, repetitions=1000)
        page = _with_caption(scene.vis.static_html(), title)
    path.write_text(page)
    return HtmlExport(path=path, size=len(page.encode()), frames=len(motion.frame_indices(fps)),
                      duration=motion.duration)


def prepare_live(scene: WalkScene, motion: Motion, fps: float = DEFAULT_FPS) -> None:
    """Set the live scene up for `motion`: ground to size, first frame shown, and the whole walk
    loaded as an animation that meshcat's "Animations" controls play."""
    scene.fit_ground(motion)
    scene.vis.set_animation(scene.animation(motion, fps), play=False)
    scene.show(motion, 0)


def replay_live(scene: WalkScene, motion: Motion, speed: float = 1.0, fps: float = DEFAULT_FPS,
                clock: Callable[[], float] = time.monotonic,
                sleep: Callable[[float], None] = time.sleep) -> int:
    """Replay the motion in the live viewer at `speed` times real time; returns the frames sent."""
    start = clock()
    indices = motion.frame_indices(fps)
    for idx in indices:
        lag = (motion.t[idx] - motion.t[0]) / speed - (clock() - start)
        if lag > 0:
            sleep(lag)
        scene.show(motion, int(idx))
    return len(indices)


def find_chromium() -> str | None:
    """Path of a Chromium executable, if one is installed."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot(html: str | Path, png: str | Path, *, size: tuple[int, int] = (800, 600),
               budget_ms: int = 4000, chromium: str | None = None, timeout: float = 90.0) -> Path:
    """Render an HTML file (or a live viewer's http URL) in headless Chromium and save a PNG screenshot.

    Raises `FileNotFoundError` without Chromium and `RuntimeError` if no image was written.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no Chromium executable found (install the Debian package 'chromium')")
    png = Path(png).resolve()
    target = html if str(html).startswith(("http://", "https://")) else Path(html).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="zmp-chromium-") as profile:
        # --enable-unsafe-swiftshader gives WebGL without a GPU; --use-gl=swiftshader renders blank.
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
               "--disable-background-networking", "--no-first-run", f"--user-data-dir={profile}",
               f"--screenshot={png}", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={budget_ms}", str(target)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if not png.is_file() or png.stat().st_size == 0:
        raise RuntimeError(f"Chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-400:]}")
    return png

