"""The meshcat scene: footprints and ZMP from a log, real-time replay, and an offline HTML page that
headless Chromium renders with the robot's URDF colours."""
from __future__ import annotations

import os
import re
import threading
import urllib.error
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from zmp_pathfollow.gait import Gait
from zmp_pathfollow.model import Biped
from zmp_pathfollow.viz import (
    Motion,
    WalkScene,
    export_html,
    find_chromium,
    motion_from_log,
    prepare_live,
    replay_live,
    screenshot,
)
from zmp_pathfollow.walk import live_view

STEP_TIME = 0.5  # [s] of the kinematic test walk


def kinematic_gait(a: float = 0.25, knee: float = 0.6) -> Gait:
    """A gait-like path: stance leg from -a to +a, swing knee flexing; both soles flat at s = 0, 1."""
    coefficients = np.array([
        [0.0, 2 * a, -a],                      # stance hip
        [0.0, 0.0, 0.0],                       # stance knee
        [0.0, -2 * a, a],                      # stance ankle (foot flat, torso upright)
        [0.0, -2 * a, a],                      # swing hip
        [-4 * knee, 4 * knee, 0.0],            # swing knee
        [4 * knee, 2 * a - 4 * knee, -a],      # swing ankle = -(hip + knee): sole parallel to ground
    ])
    return Gait(coefficients=coefficients, zmp_start=-0.02, zmp_end=0.12)


def kinematic_log(biped: Biped, gait: Gait, steps: int = 3, dt: float = 0.01) -> SimpleNamespace:
    """A log of the path walked kinematically: q_f from `Biped.configuration`, the swing sole's landing
    x as the next stance x, the ZMP on l_d(s)."""
    rows: dict[str, list] = {k: [] for k in ("t", "q_f", "zmp", "stance_x", "stance_side")}
    x, side = 0.0, 0
    for k in range(steps):
        for s in np.arange(0.0, 1.0, dt / STEP_TIME):
            q_f = biped.configuration(("left", "right")[side], gait.path(s)[0], x)
            rows["t"].append(k * STEP_TIME + s * STEP_TIME)
            rows["q_f"].append(q_f)
            rows["zmp"].append(gait.zmp(s))
            rows["stance_x"].append(x)
            rows["stance_side"].append(side)
        q_f1 = biped.configuration(("left", "right")[side], gait.path(1.0)[0], x)
        x = float(biped.sole_pose(("right", "left")[side], q_f1)[0])
        side = 1 - side
    return SimpleNamespace(**{k: np.array(v) for k, v in rows.items()})


@pytest.fixture(scope="module")
def motion() -> Motion:
    biped = Biped()
    return motion_from_log(kinematic_log(biped, kinematic_gait()))


def test_motion_has_one_footprint_per_stance_phase_where_the_sole_stood(biped):
    log = kinematic_log(biped, kinematic_gait(), steps=3)
    m = motion_from_log(log)
    assert [f.side for f in m.footprints] == ["left", "right", "left"]
    assert [f.t_on for f in m.footprints] == pytest.approx([0.0, STEP_TIME, 2 * STEP_TIME])
    # each footprint is where that stance sole really is in the configurations of its phase
    for fp in m.footprints:
        i = int(np.searchsorted(m.t, fp.t_on + 0.1))
        assert biped.sole_pose(fp.side, m.q_f[i])[:2] == pytest.approx([fp.x, 0.0], abs=1e-12)
    assert m.footprints[1].x > 0.2  # the walk advances
    assert m.zmp_x == pytest.approx(log.stance_x + log.zmp)


def test_frames_follow_a_fixed_clock_and_end_on_the_last_sample(motion):
    idx = motion.frame_indices(40.0)
    assert idx[-1] == len(motion.t) - 1
    assert np.all(np.diff(idx) > 0)
    gaps = np.diff(motion.t[idx])
    assert np.max(gaps) <= 1 / 40 + 0.01 + 1e-9  # the log's own 10 ms sampling bounds the jitter


def test_live_replay_paces_frames_in_real_time_and_stops_its_server(biped, motion):
    clock = [0.0]

    def sleep(dt: float) -> None:
        clock[0] += dt

    scene = WalkScene(biped)
    proc = scene.vis.window.server_proc
    try:
        assert re.match(r"http://127\.0\.0\.1:\d+/static/", scene.url)
        frames = replay_live(scene, motion, speed=2.0, clock=lambda: clock[0], sleep=sleep)
    finally:
        scene.close()
    assert frames == len(motion.frame_indices(40.0))
    assert clock[0] == pytest.approx(motion.duration / 2.0, abs=1e-9)
    assert proc.poll() is not None


def _serving(url: str) -> bool:
    """Whether a server answers at `url`."""
    try:
        with urllib.request.urlopen(url, timeout=5):
            return True
    except (urllib.error.URLError, ConnectionError):
        return False


def test_live_view_without_a_terminal_says_it_stopped_only_once_its_server_is_down(biped):
    outcome = SimpleNamespace(result=SimpleNamespace(log=kinematic_log(biped, kinematic_gait(), steps=1)),
                              biped=biped)
    lines: list[tuple[str, bool]] = []
    url: list[str] = []

    def announce(line: str) -> None:
        if line.startswith("meshcat viewer: "):
            url.append(line.removeprefix("meshcat viewer: "))
        lines.append((line, _serving(url[0])))

    frames = live_view(outcome, announce, speed=10.0, interactive=False)
    assert frames > 0
    assert lines[0] == (f"meshcat viewer: {url[0]}", True)
    last, serving = lines[-1]
    assert "replayed" in last and "stopped" in last and "play it again" not in last
    assert not serving  # the line is true when it is printed


def colour_masks(png) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the left leg's blue (0.12 0.38 0.85) and the right leg's orange (0.93 0.45 0.10),
    allowing for shading; the background, the ground, the pale footprints and the red ZMP disc fail
    both tests."""
    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    blue = (b > 150) & (b - r > 90) & (b - g > 60)
    orange = (r > 170) & (r - b > 100) & (g > 60) & (r - g > 50) & (g - b > 30)
    return blue, orange


def _chromium_or_skip() -> str:
    chromium = find_chromium()
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is not installed (CI installs the Debian package 'chromium')")
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    return chromium


def test_exported_page_is_self_contained_and_chromium_draws_the_robot_walking(biped, motion, tmp_path):
    chromium = _chromium_or_skip()
    page = export_html(biped, motion, tmp_path / "walk.html", fps=30.0, title="kinematic <test> walk")
    html = page.path.read_text()
    assert "<title>kinematic &lt;test&gt; walk</title>" in html and "red disc: ZMP" in html  # caption, escaped
    assert page.frames == len(motion.frame_indices(30.0)) and page.size > 100_000
    # no server and no network: nothing is fetched from anywhere
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    early = screenshot(page.path, tmp_path / "early.png", chromium=chromium, budget_ms=700)
    late = screenshot(page.path, tmp_path / "late.png", chromium=chromium, budget_ms=2000)
    masks = []
    for png in (early, late):
        blue, orange = colour_masks(png)
        assert blue.sum() > 300, f"left leg (blue) not drawn in {png.name}: {blue.sum()} pixels"
        assert orange.sum() > 300, f"right leg (orange) not drawn in {png.name}: {orange.sum()} pixels"
        # the side camera follows the torso: the legs stay near the middle of the picture
        cols = np.flatnonzero((blue | orange).any(axis=0))
        assert 200 < cols.mean() < 600
        masks.append(blue | orange)
    # the animation plays: the legs are not where they were
    assert (masks[0] ^ masks[1]).sum() > 200


def test_live_viewer_serves_the_robot_to_a_browser_during_the_replay(biped, motion, tmp_path):
    chromium = _chromium_or_skip()
    scene = WalkScene(biped)
    try:
        prepare_live(scene, motion)
        shot: dict = {}
        browser = threading.Thread(target=lambda: shot.update(png=screenshot(
            scene.url, tmp_path / "live.png", chromium=chromium, budget_ms=2500)), daemon=True)
        browser.start()
        frames = replay_live(scene, motion)
        browser.join(timeout=90)
    finally:
        scene.close()
    assert frames > 0
    blue, orange = colour_masks(shot["png"])
    assert blue.sum() > 300 and orange.sum() > 300, (blue.sum(), orange.sum())
