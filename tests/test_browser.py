"""The page in a real browser (headless Chromium via Playwright, WebGL on its software renderer): a view of the
Python loop. It loads without console errors, draws the robot, a mouse drag on the target's gizmo moves the arm
there, and the rows it receives are ``rhnc track``'s.

Needs the system's Chromium (``apt-get install -y chromium``), ``playwright`` and ``aiohttp``
(``pip install 'rhnc[browser]'``), and the page's script built (``make install``); without them these tests fail
saying so.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks/results"
# Trained controllers the benchmarks committed: the iCub in joint space (two hidden layers; a plain network and
# the shipped residual one), the Panda from its URDF in Cartesian space. The joint-space Panda is built untrained
# (conftest's panda_joint_file: the damped-least-squares law).
FILES = {
    "icub_joint": RESULTS / "realtime_icub_joint.npz",
    "icub_residual": RESULTS / "joint_icub_joint.npz",
    "panda": RESULTS / "robots_panda_track.npz",
}
NAMES = ["planar", *FILES, "panda_joint"]


@pytest.fixture(scope="module")
def served(small_controller_file, panda_joint_file, tmp_path_factory):
    from conftest import require_module
    from rhnc.web.session import load_served

    require_module("aiohttp", "web")

    out = tmp_path_factory.mktemp("browser")
    paths = [shutil.copy(small_controller_file, out / "planar.npz")]
    paths += [shutil.copy(path, out / f"{name}.npz") for name, path in FILES.items()]
    paths.append(shutil.copy(panda_joint_file, out / "panda_joint.npz"))
    return {s.name: s for s in load_served(paths)}


@pytest.fixture(scope="module")
def page(served):
    from rhnc.web.browser import browser_page
    from rhnc.web.server import ServerThread

    srv = ServerThread(list(served.values()))
    try:
        with browser_page(srv.url) as (pg, messages):
            yield pg, messages
    finally:
        srv.stop()
    assert messages == []


def _wait(pg, expression: str, timeout: float = 30.0) -> None:
    """Poll ``expression`` in the page until true (Playwright's wait_for_function evaluates a string, which
    the page's Content-Security-Policy forbids)."""
    import time

    end = time.monotonic() + timeout
    while not pg.evaluate(expression):
        assert time.monotonic() < end, f"timed out waiting for {expression}"
        pg.wait_for_timeout(50)


# two animation frames: whatever the page has received is drawn in the next screenshot
FRAMES = "() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))"


def _load(pg, name: str, paused: bool = True) -> None:
    pg.evaluate("(n) => rhnc.load(n)", name)
    pg.evaluate("(p) => rhnc.settings({paused: p, motion: 'user'})", paused)
    pg.evaluate("rhnc.send({type: 'reset'})")


@pytest.mark.parametrize(
    "name, joints, draw",
    [("planar", 2, "links"), ("icub_joint", 7, "links"), ("icub_residual", 7, "links"), ("panda", 7, "urdf"),
     ("panda_joint", 7, "urdf")],
)  # fmt: skip
def test_the_page_loads_each_controller_without_console_errors(page, name, joints, draw):
    pg, messages = page
    assert pg.evaluate("rhnc.controllers()") == NAMES
    _load(pg, name, paused=False)
    _wait(pg, "rhnc.state().step > 20")
    st, scene = pg.evaluate("rhnc.state()"), pg.evaluate("rhnc.scene()")
    assert st["controller"] == name and len(st["q"]) == joints and scene["draw"] == draw
    assert (pg.evaluate("rhnc.meshCount()") > 10) == (draw == "urdf")  # the Panda's meshes were loaded
    assert messages == []


@pytest.mark.parametrize("name", ["planar", "icub_joint", "panda", "panda_joint"])
def test_the_screenshot_shows_the_robot_where_it_is(page, name, tmp_path):
    """Pixels: with the robot drawn and without it, the screenshots differ over a robot-sized area around
    the projected end effector, and elsewhere (the page around the view) not at all."""
    from PIL import Image

    pg, _ = page
    _load(pg, name)
    pg.evaluate("rhnc.step(50)")
    shots = []
    for on in (True, False):
        pg.evaluate("(on) => rhnc.showRobot(on)", on)
        pg.evaluate(FRAMES)  # the pose of the last step and the toggle drawn, on a loaded machine too
        pg.screenshot(path=str(tmp_path / f"{on}.png"))
        shots.append(np.asarray(Image.open(tmp_path / f"{on}.png").convert("RGB")).astype(int))
    pg.evaluate("rhnc.showRobot(true)")
    robot = np.abs(shots[0] - shots[1]).max(axis=2) > 40
    ys, xs = np.nonzero(robot)
    box = pg.locator("#view").bounding_box()
    assert robot.sum() > 3000, robot.sum()
    assert xs.min() >= box["x"] and xs.max() <= box["x"] + box["width"] and ys.min() >= box["y"]
    ex, ey = pg.evaluate("(p) => rhnc.screenPoint(p)", pg.evaluate("rhnc.state().ee"))
    near = robot[max(0, round(ey) - 40) : round(ey) + 40, max(0, round(ex) - 40) : round(ex) + 40]
    assert near.sum() > 50  # robot pixels at the end effector's place


def test_dragging_the_target_with_the_mouse_moves_the_arm_to_it(page, served):
    """A mouse drag of the gizmo's XY handle: the target moves by the drag in its plane; 2 s later (the
    loop in real time on the server) the end effector is within 2 mm of it."""
    pg, _ = page
    _load(pg, "planar", paused=False)
    arm = served["planar"].arm
    start = np.array(pg.evaluate("rhnc.state().target"))
    want = np.array([0.10, 0.18])
    assert arm.is_reachable(want) and np.linalg.norm(want - start) > 0.05
    hx, hy = pg.evaluate("rhnc.handlePoint('XY')")
    # the handle's point in the plane, moved by the wanted displacement, on the screen
    handle = np.array(pg.evaluate("(p) => rhnc.screenPoint(p)", start.tolist()))
    tx, ty = np.array(pg.evaluate("(p) => rhnc.screenPoint(p)", want.tolist())) + np.array([hx, hy]) - handle
    pg.mouse.move(hx, hy)
    pg.mouse.down()
    pg.mouse.move(tx, ty, steps=12)
    pg.mouse.up()
    pg.wait_for_timeout(100)
    target = np.array(pg.evaluate("rhnc.state().target"))
    assert np.linalg.norm(target - want) < 0.01, (target, want)  # where the mouse put it (a pixel is ~1 mm)
    t0 = pg.evaluate("rhnc.state().t")
    _wait(pg, f"rhnc.state().t >= {t0 + 2.0}")
    st = pg.evaluate("rhnc.state()")
    assert st["target"] == target.tolist() and np.linalg.norm(np.subtract(st["ee"], target)) < 2e-3


@pytest.mark.parametrize(
    "name", ["planar", *(pytest.param(n, marks=pytest.mark.slow) for n in ("panda_joint", "panda"))]
)
def test_the_rows_the_page_receives_are_rhnc_track(page, served, name, tmp_path):
    """Paused, the page sets each target and steps once (window.rhnc, the WebSocket): its rows are those of
    ``rhnc track`` on the same CSV target (trajectory.csv holds 9 significant digits)."""
    from rhnc.web.browser import track_reference

    pg, _ = page
    sv = served[name]
    c, r = sv.arm.workspace_center, sv.arm.workspace_radius
    if sv.arm.nc == 2:  # leaves the reachable set: the projection acts

        def fn(t):
            return c + np.array([2.2 * r * np.sin(0.9 * t), 2.0 * r * np.sin(1.3 * t + 0.4)])
    else:

        def fn(t):
            return c + 0.8 * r * np.array([np.cos(1.1 * t), np.sin(1.1 * t), 0.5 * np.sin(1.7 * t)])

    # the 7-joint arms' URDF meshes take the software renderer most of a step: 1.5 s of their motion, 4 s of the plane's
    target, data = track_reference(sv.path, fn, sv.arm.nc, tmp_path, 4.0 if sv.arm.nc == 2 else 1.5)
    _load(pg, name)
    rows = pg.evaluate(
        """async (target) => {
            for (const p of target) { await rhnc.setTarget(p); await rhnc.step(1); }
            return rhnc.rows(0);
        }""",
        target.tolist(),
    )
    axes = "xyz"[: sv.arm.nc]
    assert [row["step"] for row in rows] == list(range(len(target)))
    np.testing.assert_allclose([row["t"] for row in rows], data["t"], atol=1e-9)
    np.testing.assert_allclose([row["ee"] for row in rows], np.stack([data[f"ee_{a}"] for a in axes], 1), atol=1e-6)
    q = np.stack([data[f"q{i + 1}"] for i in range(sv.arm.n_joints)], 1)
    np.testing.assert_allclose([row["q"] for row in rows], q, atol=1e-6)


def test_the_pause_button_and_the_motion_control_drive_the_session(page):
    pg, _ = page
    _load(pg, "planar", paused=False)
    _wait(pg, "rhnc.state().step > 5")
    pg.click("#pause")
    pg.wait_for_timeout(300)
    held = pg.evaluate("rhnc.state().step")
    pg.wait_for_timeout(300)
    assert pg.evaluate("rhnc.state().step") == held and pg.inner_text("#pause") == "run"
    before = pg.evaluate("rhnc.state().target")  # the user's (the end effector at the start)
    pg.select_option("#motion", "jumps")
    pg.click("#pause")
    _wait(pg, f"rhnc.state().step > {held + 10}")
    assert pg.inner_text("#pause") == "pause"
    assert pg.evaluate("rhnc.state().target") != before  # the scripted jumps drive the target now
    pg.select_option("#motion", "user")


def test_a_missing_chromium_fails_saying_how_to_install_it(monkeypatch):
    import shutil as sh

    from rhnc.errors import InputError
    from rhnc.web import browser

    monkeypatch.setattr(browser.Path, "is_file", lambda self: False)
    monkeypatch.setattr(sh, "which", lambda name: None)
    with pytest.raises(InputError, match=r"apt-get install -y chromium"):
        browser.chromium_path()
