"""Replays in a real browser: headless Chromium (Debian's package, driven by playwright) opens
the static HTML offline. The room is a generated plant room *with a ceiling* (a closed box, as
every real room is): from every camera preset the robot's pixels must be visible (the
cut-away view), they must move between two times, and with the cut-away switched off the
closed room hides the robot. The overlay must follow the animation's clock while it plays,
after a pause, after dragging Meshcat's time slider and after a seek from code."""

import io
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
SEED = 6  # a plant room (tests use seeds < 1000) in which the arm's sweep below is clear
T_END = 20.0
STEPS = [("swing_out", "move_joint", 0.0, 6.0), ("sweep", "move_joint", 6.0, 14.0)]
STEPS.append(("settle", "move_joint", 14.0, T_END))
_READY = (
    "window.viewer && viewer.animator && viewer.animator.actions.length > 0"
    " && typeof window.flexdrakeSeek === 'function' && window.flexdrakeCutReady === true"
)
_ROBOT_VISIBLE = "viewer.scene_tree.children['robot'].object.visible = %s; viewer.set_dirty();"
_CLOCK = "[viewer.animator.time, viewer.animator.playing, document.getElementById('fd-time')" \
    ".dataset.t, document.getElementById('fd-time').textContent," \
    " document.getElementById('fd-step').textContent]"  # fmt: skip


def _png(data: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(data), format="png")[..., :3]


def _amber(img: np.ndarray) -> np.ndarray:
    """Pixels of the robot's amber parts (turntable, column, wrist, slider: RGB 0.95, 0.65,
    0.1 under any shading): red well above blue, green between. The room (0.55, 0.62, 0.72),
    the background greys, the blue and green loci all fail it."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 0.45) & (g > 0.3 * r) & (g < 0.85 * r) & (b < 0.45 * r)


def _trajectory(robot):
    """A sweep of the arm (turn1 -2 -> 0 rad, the arm level), every 0.01 s for T_END s."""
    t = np.round(np.arange(0, T_END + 1e-9, 0.01), 6)
    q0 = robot.q_from_dict({"turn1": -2.0, "swing2": 0.15})
    q1 = robot.q_from_dict({"turn1": 0.0, "swing2": 0.25})
    s = 0.5 - 0.5 * np.cos(np.pi * t / T_END)
    return t, q0 + s[:, None] * (q1 - q0)


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    """plan.html as the planner writes it (write_plan_html, the room's parts one by one) and
    view.html from ``flexdrake view plan.json --environment room.glb`` (the room as one mesh,
    like a meshed scan)."""
    from flexdrake.cli import main
    from flexdrake.environment import Environment
    from flexdrake.planning.result import Plan, PlanStep, Trajectory, write_plan_files
    from flexdrake.results import Status
    from flexdrake.robot import build
    from flexdrake.scans.rooms import plant_room
    from flexdrake.viz.cutaway import body_points
    from flexdrake.viz.scene import body_poses, robot_bodies

    robot = build()
    room = plant_room(SEED)
    assert "ceiling" in room.scene
    t, Q = _trajectory(robot)
    # the test's premise: the robot is inside the room, clear of every obstacle (the
    # generator's exact distances to its primitives, at the corners of every body's boxes)
    bodies = robot_bodies(robot)
    X = body_poses(robot, bodies, Q[::20])
    P = np.concatenate(
        [np.einsum("mij,kj->mki", X[:, j, :3, :3], body_points(b)) + X[:, j, None, :3, 3]
         for j, b in enumerate(bodies)], axis=1).reshape(-1, 3)  # fmt: skip
    assert room.distance_to_obstacles(P).min() > 0.1
    assert P[:, 2].max() < room.size_m[2] - 0.3
    steps = [
        PlanStep(Status.OK, "", name=n, kind=k, t_start_s=a, t_end_s=b, duration_s=b - a,
                 min_clearance_m=0.1 + 0.01 * i)
        for i, (n, k, a, b) in enumerate(STEPS)
    ]  # fmt: skip
    plan = Plan(Status.OK, "", duration_s=T_END, steps=steps,
                trajectory=Trajectory(t, Q, list(robot.position_names)))  # fmt: skip
    env = Environment()
    for name, mesh in room.scene.items():
        env.add_mesh(name, mesh)
    d = tmp_path_factory.mktemp("room_replay")
    paths = write_plan_files(plan, d)
    try:  # plan.html: the replay the planner's command writes beside plan.json
        from flexdrake.viz.results import write_plan_html
    except ImportError:  # before plan.html moved to viz (issue 23 section 7)
        from flexdrake.planning.html import write_plan_html
    paths["plan.html"] = str(write_plan_html(d / "plan.html", plan, robot=robot, environment=env))
    env.save(d / "room.glb")
    view = d / "view.html"
    assert main(["view", paths["plan.json"], "--environment", str(d / "room.glb"),
                 "-o", str(view)]) == 0  # fmt: skip
    return {"plan": Path(paths["plan.html"]), "view": view}


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    assert shutil.which(CHROMIUM), "needs Debian's chromium (scripts/bootstrap.sh installs it)"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


def _open(browser, path, errors):
    page = browser.new_page(viewport={"width": 800, "height": 600})
    # generous: swiftshader renders on the CPU, and the suite's other jobs share it
    page.set_default_timeout(300_000)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(path.as_uri())
    page.wait_for_function(_READY)
    return page


def _settle(page, frames: int = 4):
    """Wait for a few browser frames: Meshcat renders what changed on the next one, the
    cut-away's uniforms follow on the one after (a count of frames, not a time: it holds
    however slow the CPU renderer is)."""
    page.evaluate(
        "(n) => new Promise((done) => { const f = (k) => k ? requestAnimationFrame(() => f(k - 1))"
        " : done(); f(n); })",
        frames,
    )


def _shots(page, keep, name):
    """(frame, robot mask): the canvas, and the pixels that change when the robot is hidden."""
    canvas = page.locator("#meshcat-pane canvas").first
    _settle(page)
    data = canvas.screenshot()
    if keep:
        Path(keep, f"{name}.png").write_bytes(data)
    img = _png(data)
    page.evaluate(_ROBOT_VISIBLE % "false")
    _settle(page)
    bare = _png(canvas.screenshot())
    page.evaluate(_ROBOT_VISIBLE % "true")
    return img, np.abs(img - bare).max(axis=2) > 0.05


def test_room_with_ceiling_shows_the_robot(replays, browser):
    keep = os.environ.get("FLEXDRAKE_SCREENSHOTS")  # a folder to look at the frames (never commit)
    errors = []
    page = _open(browser, replays["plan"], errors)
    try:
        masks, ambers = {}, {}
        for cam in ("iso", "top", "front", "side"):
            page.evaluate(f"flexdrakeCamera('{cam}'); flexdrakeSeek(3.0)")
            img, masks[cam] = _shots(page, keep, f"room_{cam}_t3")
            ambers[cam] = _amber(img)
        page.evaluate("flexdrakeCamera('iso'); flexdrakeSeek(17.0)")
        img17, mask17 = _shots(page, keep, "room_iso_t17")
        amber17 = _amber(img17)
        text17 = page.inner_text("#fd-time")
        # the whole room (the toggle, key C): the closed box hides the robot from outside
        page.keyboard.press("c")
        _settle(page)
        state = page.inner_text("#fd-cut")
        img_off, mask_off = _shots(page, keep, "room_iso_t17_whole")
        page.get_by_role("button", name=re.compile("cut-away")).click()
        _settle(page)
        state_back = page.inner_text("#fd-cut")
    finally:
        page.close()
    # the same plan through `flexdrake view` with the room as one mesh (as a scan is)
    page = _open(browser, replays["view"], errors)
    try:
        page.evaluate("flexdrakeCamera('iso'); flexdrakeSeek(3.0)")
        img_v, mask_v = _shots(page, keep, "view_iso_t3")
    finally:
        page.close()
    assert not errors, errors
    assert text17.startswith("t = 17.00 s")
    # from every preset the robot is drawn: its pixels are a visible share of the frame,
    # and its amber parts show (none would through a closed room)
    for cam in masks:
        assert masks[cam].mean() > 0.004, (cam, masks[cam].mean())
        assert ambers[cam].sum() > 150, (cam, ambers[cam].sum())
    assert mask_v.mean() > 0.004 and _amber(img_v).sum() > 150
    # it moved between 3 s and 17 s: the robot masks overlap little, their centroids are
    # apart, and the amber pixels changed (the wrist and the slider swept across the frame)
    ma, mb = masks["iso"], mask17
    assert (ma & mb).sum() / (ma | mb).sum() < 0.6
    assert np.linalg.norm(np.argwhere(ma).mean(axis=0) - np.argwhere(mb).mean(axis=0)) > 10.0
    aa, ab = ambers["iso"], amber17
    assert (aa ^ ab).sum() > 0.25 * max(aa.sum(), ab.sum())
    assert np.linalg.norm(np.argwhere(aa).mean(axis=0) - np.argwhere(ab).mean(axis=0)) > 10.0
    # the toggle: the whole room is a closed box again, and the robot is hidden inside it
    assert state == "C cut-away: off" and state_back == "C cut-away: on"
    assert mask_off.mean() < 0.1 * mb.mean(), (mask_off.mean(), mb.mean())
    assert _amber(img_off).sum() < 0.05 * max(ab.sum(), 1)
    # the frames are not blank: many colours, many pixels off the background colour
    for img in (img17, img_off):
        flat = (img.reshape(-1, 3) * 255).round().astype(int)
        colours, counts = np.unique(flat, axis=0, return_counts=True)
        assert len(colours) > 50 and 1.0 - counts.max() / len(flat) > 0.05


def _step_at(t: float) -> str:
    for k, (name, kind, a, b) in enumerate(STEPS):
        if a - 1e-9 <= t <= b + 1e-9:
            last = f"step {k + 1}/{len(STEPS)}: {name} ({kind})"
    return last


def _check_clock(state, label):
    """The overlay's text is the animation clock's time and step (same browser frame)."""
    a_time, _, t_shown, text, step = state
    t = float(t_shown)
    assert math.isclose(t, a_time, abs_tol=1e-9), (label, state)
    assert text.startswith(f"t = {t:.2f} s / {T_END:.2f} s"), (label, state)
    assert step.startswith(_step_at(t)), (label, state)
    return t


def test_overlay_follows_play_pause_and_scrub(replays, browser):
    errors = []
    page = _open(browser, replays["plan"], errors)
    try:
        page.evaluate("document.querySelector('.dg .close-button').click()")  # Open Controls
        gui = {n: page.locator("li.cr.function", has_text=n).first for n in ("play", "pause")}
        gui["reset"] = page.locator("li.cr.function", has_text="reset").first
        gui["reset"].dispatch_event("click")
        gui["play"].dispatch_event("click")
        page.wait_for_function("viewer.animator.time > 0.3")
        playing = [page.evaluate(_CLOCK)]
        _settle(page, 10)
        playing.append(page.evaluate(_CLOCK))
        gui["pause"].dispatch_event("click")
        _settle(page)
        paused = page.evaluate(_CLOCK)
        canvas = page.locator("#meshcat-pane canvas").first
        before = _png(canvas.screenshot())
        # drag Meshcat's time slider (real mouse events) to a quarter or three quarters of
        # the way, the one farther from where the pause left the clock (the pause's time
        # depends on the machine's frame rate)
        target = 0.75 if float(paused[2]) < 0.5 * T_END else 0.25
        bar = page.locator("li.cr.number.has-slider", has_text="time").first.locator(".slider")
        box = bar.bounding_box()
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + 2, y)
        page.mouse.down()
        page.mouse.move(box["x"] + (target - 0.1) * box["width"], y, steps=4)
        page.mouse.move(box["x"] + target * box["width"], y, steps=4)
        page.mouse.up()
        _settle(page)
        dragged = page.evaluate(_CLOCK)
        after = _png(canvas.screenshot())
        # Meshcat's own seek from code (it poses the clips, not the slider's clock)
        page.evaluate("viewer.animator.seek(2.5)")
        _settle(page)
        seeked = page.evaluate(_CLOCK)
        slider = page.evaluate("viewer.animator.time_scrubber.getValue()")
        gui["play"].dispatch_event("click")
        _settle(page, 10)
        replayed = page.evaluate(_CLOCK)
    finally:
        page.close()
    assert not errors, errors
    t_play = [_check_clock(s, "playing") for s in playing]
    # (a loaded machine may render so slowly that the clip ends between the two reads)
    assert playing[0][1] and t_play[1] > t_play[0]
    t_pause = _check_clock(paused, "paused")
    assert not paused[1] and t_pause >= t_play[1]
    t_drag = _check_clock(dragged, "dragged")
    assert not dragged[1]
    # the drag moved the clock (and with it the overlay's text, checked above) away from where
    # the pause left it; where the pause happens depends on the machine's frame rate
    assert abs(t_drag - target * T_END) < 0.15 * T_END and abs(t_drag - t_pause) > 0.1 * T_END
    # the posture moved with the slider (the robot's pixels changed)
    assert (np.abs(after - before).max(axis=2) > 0.1).mean() > 0.003
    assert math.isclose(_check_clock(seeked, "seeked"), 2.5, abs_tol=1e-9)
    assert math.isclose(slider, 2.5, abs_tol=1e-3)
    t_again = _check_clock(replayed, "played again")
    assert t_again > 2.5 and (replayed[1] or t_again == T_END)
