"""The page in a real browser (headless Chromium via Playwright): the JavaScript loop against the Python one.

Needs the system's Chromium (``apt-get install -y chromium``) and ``playwright``
(``pip install 'rhnc[browser]'``); without them these tests fail saying so.
"""

from pathlib import Path

import numpy as np
import pytest

from rhnc.config import load_config, with_overrides
from rhnc.factory import arm_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def controllers(small_controller_file, tmp_path_factory):
    """Planar (the shared small one) and iCub tracking controllers trained on tiny budgets: ``{name: path}``."""
    import shutil

    from rhnc.policy.files import save_controller
    from rhnc.training.trainer import train

    out = tmp_path_factory.mktemp("browser")
    icub = with_overrides(
        load_config(ROOT / "configs/icub_track.toml"),
        {"train.steps": 200, "train.batch": 64, "train.eval_every": 100, "train.validation": 512},
    )
    return {
        "planar": Path(shutil.copy(small_controller_file, out / "planar.npz")),
        "icub": save_controller(out / "icub.npz", train(icub)),
    }


@pytest.fixture(scope="module")
def served(controllers):
    from rhnc.web.server import load_served, make_server, routes

    ctrls = load_served([str(p) for p in controllers.values()])
    srv = make_server(routes(ctrls), port=0)
    srv.serve_in_thread()
    yield srv, dict(ctrls)
    srv.shutdown()
    srv.server_close()


@pytest.fixture(scope="module")
def page(served):
    from rhnc.web.browser import browser_page

    with browser_page(served[0].url) as (pg, messages):
        pg.evaluate("rhnc.pause()")
        yield pg, messages
    assert messages == []


def test_the_page_loads_without_console_errors(page):
    pg, messages = page
    assert pg.evaluate("rhnc.controllers()") == ["planar", "icub"]
    st = pg.evaluate("rhnc.state()")
    assert set(st) >= {"t", "target", "ee", "q", "error_m"} and len(st["q"]) == 2
    assert messages == []


@pytest.mark.parametrize("name", ["planar", "icub"])
def test_control_agrees_with_the_numpy_runtime(page, served, name):
    from rhnc.web.browser import js_control, probe_states

    pg, _ = page
    ctrl = served[1][name]
    pg.evaluate("(n) => rhnc.load(n)", name)
    x = probe_states(ctrl, np.random.default_rng(3))
    u_js, u_py = js_control(pg, x), np.array([ctrl.control(row) for row in x])
    bad = ~np.isfinite(x).all(axis=1)
    assert bad.sum() > 1000 and np.all(u_js[bad] == 0.0) and np.all(u_py[bad] == 0.0)
    # Relative to |u|, floored at 1e-3 U: components near 0 come out of cancelling sums, where rounding
    # alone (NumPy's batch path against its single-state one) differs by more than 1e-12 of |u|.
    np.testing.assert_array_less(np.abs(u_js - u_py), 1e-12 * np.maximum(np.abs(u_py), 1e-3 * ctrl.u_max))


@pytest.mark.parametrize("name", ["planar", "icub"])
def test_closed_loop_follows_rhnc_track(page, served, controllers, name, tmp_path):
    from rhnc.web.browser import js_closed_loop, track_reference

    pg, _ = page
    arm = arm_for(served[1][name].config)
    c, r = arm.workspace_center, arm.workspace_radius
    if name == "planar":  # a Lissajous path that leaves the reachable set (the projection acts)

        def fn(t):
            return c + np.array([2.2 * r * np.sin(0.9 * t), 2.0 * r * np.sin(1.3 * t + 0.4)])
    else:  # inside the workspace ball, then a second out of it (the projection's search acts)

        def fn(t):
            return c + (0.8 * r if t < 9.0 else 1.6 * r) * np.array(
                [np.cos(1.1 * t), np.sin(1.1 * t), 0.5 * np.sin(1.7 * t)]
            )

    target, data = track_reference(controllers[name], fn, arm.nc, tmp_path)
    js = js_closed_loop(pg, name, target)
    axes = "xyz"[: arm.nc]
    ee = np.stack([data[f"ee_{a}"] for a in axes], axis=1)
    assert len(ee) == len(js["ee"]) == 501
    np.testing.assert_allclose(js["t"], data["t"], atol=1e-9)
    assert np.abs(js["ee"] - ee).max() < 1e-6  # trajectory.csv holds 9 significant digits
    np.testing.assert_allclose(js["q"], np.stack([data[f"q{i + 1}"] for i in range(arm.n_joints)], 1), atol=1e-6)
    if name == "planar":
        assert np.abs(js["goal"] - target).max() > 0.01  # the targets did leave the reachable set


def test_set_target_reachable_is_reached_within_2_s(page, served):
    pg, _ = page
    arm = arm_for(served[1]["planar"].config)
    pg.evaluate("rhnc.load('planar')")
    point = [0.15, 0.14]
    assert arm.is_reachable(np.array(point))
    pg.evaluate("(p) => rhnc.setTarget(...p)", point)
    errors = [pg.evaluate("rhnc.step(5)")["error_m"] for _ in range(20)]  # 100 steps = 2 s
    st = pg.evaluate("rhnc.state()")
    assert st["t"] == pytest.approx(2.0) and st["target"] == point and errors[0] > 0.02
    assert errors[-1] < 2e-3 and np.linalg.norm(np.subtract(st["ee"], point)) < 2e-3


def test_set_target_3d_closes_in(page, served):
    """The iCub controller of the fixture is trained for seconds: it closes in, slower than a trained one."""
    pg, _ = page
    arm = arm_for(served[1]["icub"].config)
    pg.evaluate("rhnc.load('icub')")
    home = arm.position(arm.q_home)
    point = (home + 0.3 * (arm.workspace_center - home)).tolist()
    pg.evaluate("(p) => rhnc.setTarget(...p)", point)
    errors = [pg.evaluate("rhnc.step(10)")["error_m"] for _ in range(10)]
    assert errors[0] > 0.01 and np.all(np.diff(errors[:5]) < 0) and errors[-1] < 0.25 * errors[0]
    assert pg.evaluate("rhnc.state()")["target"] == point


def test_an_unreachable_target_brings_the_arm_to_its_nearest_reachable_point(page, served):
    pg, _ = page
    arm = arm_for(served[1]["planar"].config)
    pg.evaluate("rhnc.load('planar')")
    far = np.array([0.40, 0.30])
    pg.evaluate("(p) => rhnc.setTarget(...p)", far.tolist())
    st = pg.evaluate("rhnc.step(150)")
    assert np.linalg.norm(np.subtract(st["ee"], arm.project_reachable(far))) < 2e-3
    assert st["error_m"] > 0.15  # still far from the target itself


def test_mouse_moves_over_the_canvas_move_the_target(page):
    pg, _ = page
    pg.evaluate("rhnc.load('planar')")
    for p in ([0.16, 0.05], [0.10, 0.18]):
        x, y = pg.evaluate("(p) => rhnc.canvasPoint(p)", p)
        pg.mouse.move(x, y, steps=4)
        np.testing.assert_allclose(pg.evaluate("rhnc.state()")["target"], p, atol=1e-3)  # a pixel is under 1 mm
    pg.evaluate("rhnc.pause(false)")  # in real time the arm now follows the mouse
    pg.wait_for_function("rhnc.state().error_m < 0.002", timeout=20_000)
    pg.evaluate("rhnc.pause()")
    box = pg.locator("#arm").bounding_box()
    pg.mouse.move(box["x"] + 2, box["y"] + 2)  # the canvas corner: the target is clamped to the drawing's inner box
    corner = pg.evaluate("(p) => rhnc.canvasPoint(p)", pg.evaluate("rhnc.state()")["target"])
    np.testing.assert_allclose(corner, [box["x"] + 18, box["y"] + 18], atol=0.5)


def test_mouse_in_a_3d_pane_moves_the_target_in_its_plane(page):
    pg, _ = page
    pg.evaluate("rhnc.load('icub')")
    before = pg.evaluate("rhnc.state()")["target"]
    want = [before[0], -0.15, 0.10]  # the pane seen from behind shows (y, z)
    x, y = pg.evaluate("(p) => rhnc.canvasPoint(p, 0)", want)
    pg.mouse.move(x, y, steps=3)
    np.testing.assert_allclose(pg.evaluate("rhnc.state()")["target"], want, atol=1.5e-3)
    want2 = [-0.22, want[1], want[2]]  # the pane seen from above shows (y, x)
    x, y = pg.evaluate("(p) => rhnc.canvasPoint(p, 1)", want2)
    pg.mouse.move(x, y)  # one jump: a path through the first pane would move z on the way
    np.testing.assert_allclose(pg.evaluate("rhnc.state()")["target"], want2, atol=1.5e-3)


def _reddish(img: np.ndarray, x: float, y: float) -> bool:
    """Whether a red stroke (the target's ``#d33``, antialiased) passes within a pixel of ``(x, y)``."""
    win = img[round(y) - 1 : round(y) + 2, round(x) - 1 : round(x) + 2].reshape(-1, 3)
    return bool(np.any((win[:, 0] > 150) & (win[:, 0] - win[:, 1] > 60) & (win[:, 0] - win[:, 2] > 60)))


@pytest.mark.parametrize("name, config, panes", [("planar", "planar_track", 1), ("icub", "icub_track", 2)])
def test_screenshot_draws_the_arm_and_the_target_where_they_are(page, name, config, panes, tmp_path):
    """The screenshot's pixels: the end-effector dot (``#1e64c8``) where the Python arm's forward kinematics puts
    the page's joint angles, in every pane, the red crosshair around the target, and a white page elsewhere."""
    from PIL import Image

    pg, _ = page
    pg.evaluate("(n) => rhnc.load(n)", name)
    pg.evaluate("rhnc.source('lissajous')")
    st = pg.evaluate("rhnc.step(150)")
    arm = arm_for(load_config(ROOT / f"configs/{config}.toml"))
    ee = np.asarray(arm.position(np.asarray(st["q"])), float)
    np.testing.assert_allclose(st["ee"], ee, atol=1e-9)
    out = tmp_path / f"browser_{name}.png"
    pg.screenshot(path=str(out))
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape == (760, 1280, 3)
    for pane in range(panes):
        ex, ey = pg.evaluate("([p, i]) => rhnc.canvasPoint(p, i)", [ee.tolist(), pane])
        np.testing.assert_allclose(img[round(ey), round(ex)], [0x1E, 0x64, 0xC8], atol=8, err_msg=f"pane {pane}")
        tx, ty = pg.evaluate("([p, i]) => rhnc.canvasPoint(p, i)", [st["target"], pane])
        arms = [_reddish(img, tx + dx, ty + dy) for dx, dy in ((11, 0), (-11, 0), (0, 11), (0, -11))]
        assert sum(arms) >= 3, (pane, arms)  # one may lie under the end-effector dot or a link
    box = pg.locator("#arm").bounding_box()
    assert not _reddish(img, box["x"] + 3, box["y"] + 3)
    np.testing.assert_array_equal(img[round(box["y"]) + 3, round(box["x"]) + 3], [255, 255, 255])


@pytest.mark.parametrize(
    "path", ["/../README.md", "/..%2f..%2fetc%2fpasswd", "/controllers/", "/src/rhnc/serve.py", "/x.js"]
)
def test_paths_outside_the_served_files_are_404(page, served, path):
    pg, messages = page
    seen = len(messages)
    status = pg.evaluate("(p) => fetch(p).then((r) => r.status)", path)
    assert status == 404
    pg.wait_for_timeout(50)  # the console reports the failed load; expected here, so taken off the list
    assert all("404" in m for m in messages[seen:])
    del messages[seen:]
    res = pg.context.request.get(served[0].url.rstrip("/") + path)
    assert res.status == 404


def test_a_missing_chromium_fails_saying_how_to_install_it(monkeypatch):
    import shutil

    from rhnc.errors import InputError
    from rhnc.web import browser

    monkeypatch.setattr(browser.Path, "is_file", lambda self: False)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(InputError, match=r"apt-get install -y chromium"):
        browser.chromium_path()


@pytest.mark.parametrize("robot", ["panda", "so101"])
def test_urdf_chain_kinematics_and_nearest_reachable_point_agree(page, robot):
    """The page's serial chain (a URDF arm) against rhnc.arms: positions, Jacobians, the searched projection."""
    from rhnc.web.server import arm_description

    pg, _ = page
    arm = arm_for(load_config(ROOT / f"configs/{robot}_track.toml"))
    rng = np.random.default_rng(5)
    q = rng.uniform(arm.q_min, arm.q_max, (50, arm.n_joints))
    far = arm.workspace_center + rng.normal(size=(4, 3)) * 0.5  # most outside the reachable set
    out = pg.evaluate(
        """async ([desc, qs, ps]) => {
        const m = await import("./rhnc.js");
        const a = m.makeArm(desc);
        return { p: qs.map((q) => a.position(q)), J: qs.map((q) => a.jacob0(q)), goal: ps.map((p) => a.projectReachable(p)) };
    }""",
        [arm_description(arm), q.tolist(), far.tolist()],
    )
    np.testing.assert_allclose(out["p"], arm.position(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["J"], arm.jacob0(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["goal"], [arm.project_reachable(p) for p in far], rtol=0, atol=1e-9)
