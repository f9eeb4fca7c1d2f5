"""A replay in a real browser: headless Chromium (Debian's package, driven by playwright)
opens the static HTML offline, waits for Meshcat's scene and its animation, and screenshots
two animation times. The canvas must not be blank, and the robot's pixels must move."""

import io
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


_SET_ROBOT_VISIBLE = "viewer.scene_tree.find(['robot']).object.visible = %s; viewer.set_dirty();"


def _png(data: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(data), format="png")[..., :3]


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    from flexdrake.environment import Environment
    from flexdrake.robot import build
    from flexdrake.viz.replay import write_replay_html

    robot = build()
    env = Environment()
    X = np.eye(4)
    X[2, 3] = -0.01
    env.add_box("floor", [6, 6, 0.02], X)
    t = np.arange(0, 8.0 + 1e-9, 0.01)
    q0 = robot.q_from_dict({"swing2": -math.radians(45)})
    q1 = robot.q_from_dict(
        {"crawler_x": 1.5, "crawler_qz": 1.0, "turn1": 2.0, "swing2": -0.1, "arm0_qy": 0.3}
    )
    Q = q0 + (0.5 - 0.5 * np.cos(np.pi * np.clip(t / 8.0, 0, 1)))[:, None] * (q1 - q0)
    path = tmp_path_factory.mktemp("replay") / "replay.html"
    write_replay_html(path, robot=robot, environment=env, t=t, Q=Q, title="browser test")
    return path


def test_replay_in_chromium(replay):
    from playwright.sync_api import sync_playwright

    assert shutil.which(CHROMIUM), "needs Debian's chromium (scripts/bootstrap.sh installs it)"
    keep = os.environ.get("FLEXDRAKE_SCREENSHOTS")  # a folder to look at the frames (never commit)

    errors = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(replay.as_uri())
            page.wait_for_function(
                "window.viewer && viewer.animator && viewer.animator.actions.length > 0"
                " && typeof window.flexdrakeSeek === 'function'",
                timeout=60_000,
            )
            shots, masks, texts = [], [], []
            canvas = page.locator("#meshcat-pane canvas").first
            for t in (0.0, 8.0):
                page.evaluate(f"flexdrakeSeek({t})")
                page.wait_for_timeout(400)
                texts.append(page.inner_text("#fd-time"))
                data = canvas.screenshot()
                if keep:
                    Path(keep, f"replay_t{t:g}.png").write_bytes(data)
                shots.append(_png(data))
                # the robot's pixels: what changes when the robot is hidden
                page.evaluate(_SET_ROBOT_VISIBLE % "false")
                page.wait_for_timeout(200)
                bare = _png(canvas.screenshot())
                page.evaluate(_SET_ROBOT_VISIBLE % "true")
                masks.append(np.abs(shots[-1] - bare).max(axis=2) > 0.05)
            # a camera preset (the overlay's button) moves the view
            page.get_by_role("button", name="2 top").click()
            page.wait_for_timeout(300)
            top = _png(canvas.screenshot())
            if keep:
                Path(keep, "replay_top.png").write_bytes(canvas.screenshot())
        finally:
            browser.close()
    assert not errors, errors
    assert texts[0].startswith("t = 0.00 s") and texts[1].startswith("t = 8.00 s")
    a, b = shots
    # not blank: the frame holds several distinct colours, and many pixels differ from the
    # background colour (the most common one)
    for img in (a, b):
        flat = (img.reshape(-1, 3) * 255).round().astype(int)
        colours, counts = np.unique(flat, axis=0, return_counts=True)
        assert len(colours) > 50
        assert 1.0 - counts.max() / len(flat) > 0.05
    assert (np.abs(top - b).max(axis=2) > 0.1).mean() > 0.05
    # the robot is drawn at both times, and its pixels moved: the two robot masks overlap
    # little and their centroids are apart
    ma, mb = masks
    assert ma.mean() > 0.003 and mb.mean() > 0.003, (ma.mean(), mb.mean())
    iou = (ma & mb).sum() / (ma | mb).sum()
    assert iou < 0.6, iou
    ca = np.argwhere(ma).mean(axis=0)
    cb = np.argwhere(mb).mean(axis=0)
    assert np.linalg.norm(ca - cb) > 10.0  # pixels
