"""The run report and the live viewer, rendered in headless Chromium and read back from
screenshots: the robot is drawn, the marked link sits where the kinematics puts it (to the
pixel) and moves by as much between two slider positions, and no page logs an error."""

import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from _browser import colour_centroid, console_errors

import rbx.robots as rr
import rbx.viz as rv
from rbx.systems import pendulum

pytestmark = pytest.mark.usefixtures("chromium")

MAGENTA = (1.0, 0.0, 1.0)
BLUE = (31 / 255, 119 / 255, 180 / 255)
ROBOTS = "data/robots"


def _ur5_motion():
    robot = rr.load_urdf(f"{ROBOTS}/ur5/ur5_robot.urdf")
    t = np.linspace(0.0, 1.0, 41)
    q = np.stack([0.8 * np.sin(2.0 * t + j) for j in range(robot.n_q)], axis=-1)
    return rv.robot_motion(robot, t, q)


def _pendulum_motion():
    p = pendulum.Params(length=0.7)
    t = np.linspace(0.0, 1.0, 41)
    q = (1.2 * np.cos(3.0 * t))[:, None]
    return rv.points_motion(
        lambda qi: pendulum.points(p, qi),
        t,
        q,
        names=pendulum.POINT_NAMES,
        segments=[(0, 1)],
        marked=1,
    )


def _origin(dom: str) -> np.ndarray:
    import re

    m = re.search(r'data-canvas-origin="([-0-9.]+),([-0-9.]+)"', dom)
    assert m, "the page did not report its canvas position"
    return np.array([float(m.group(1)), float(m.group(2))])


@pytest.mark.parametrize("make", [_ur5_motion, _pendulum_motion], ids=["ur5", "pendulum"])
def test_report_draws_the_marked_link_where_the_kinematics_puts_it(chromium, tmp_path, make):
    motion = make()
    run = tmp_path / "exp" / "run"
    run.mkdir(parents=True)
    (run / "motion.npz").write_bytes(rv.save_motion(motion))
    (run / "metrics.json").write_text('{"answer": 42}')
    page = rv.write_report(run)
    camera = rv.default_camera(motion)
    seen, expected = [], []
    for k in (0, 30):
        url = f"file://{page}#frame={k}"
        dom, log = chromium.dom(url, size=(1000, 1000))
        assert 'data-ready="1"' in dom and "data-errors" not in dom, dom[-3000:]
        assert not console_errors(log), console_errors(log)
        assert f'data-frame="{k}"' in dom
        pixels, log = chromium.screenshot(url, str(tmp_path / f"f{k}.png"), size=(1000, 1000))
        assert not console_errors(log)
        (u0, v0), (w, h) = _origin(dom).astype(int), rv.CANVAS_SIZE
        canvas = pixels[v0 : v0 + h, u0 : u0 + w]  # the page's legend has a magenta swatch
        centre, count = colour_centroid(canvas, MAGENTA)
        assert count > 40, "the marked link is not drawn"
        assert colour_centroid(canvas, BLUE)[1] > 100, "the links are not drawn"
        seen.append(centre)
        point = motion.points[0, k, motion.marked]
        expected.append(rv.project(point, camera, motion.up) - (_origin(dom) - (u0, v0)))
    seen, expected = np.array(seen), np.array(expected)
    np.testing.assert_allclose(seen, expected, atol=1.5)
    step = expected[1] - expected[0]
    assert np.linalg.norm(step) > 20, "the test needs a visible motion"
    np.testing.assert_allclose(seen[1] - seen[0], step, atol=1.5)


def test_report_of_a_malformed_run_says_what_is_missing_and_shows_the_rest(chromium, tmp_path):
    run = tmp_path / "exp" / "broken"
    run.mkdir(parents=True)
    (run / "motion.npz").write_bytes(b"not an npz")
    (run / "metrics.json").write_text("{not json")
    (run / "config.toml").write_text('experiment = "simulate"\n')
    page = rv.write_report(run)
    dom, log = chromium.dom(f"file://{page}")
    assert "motion.npz: not a readable motion file" in dom
    assert "metrics.json is not valid JSON" in dom
    assert "experiment = " in dom and "data-errors" not in dom
    assert not console_errors(log)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _viewer_shot(chromium, port, png):
    pixels, log = chromium.screenshot(
        f"http://127.0.0.1:{port}", png, size=(1000, 700), budget_ms=6000
    )
    assert not console_errors(log), console_errors(log)
    return pixels


def test_viewer_draws_the_motion_and_the_slider_moves_it(chromium, tmp_path):
    pytest.importorskip("viser")
    motion = _ur5_motion()
    centres = []
    for k in (0, 30):
        port = _free_port()
        server = rv.serve_motion(motion, port=port, frame=k)
        try:
            pixels = _viewer_shot(chromium, port, str(tmp_path / f"v{k}.png"))
        finally:
            server.stop()
        centre, count = colour_centroid(pixels, MAGENTA, tol=0.4)  # a lit sphere
        assert count > 5, "the marked link is not drawn"
        assert colour_centroid(pixels, BLUE, tol=0.15)[1] > 50, "the links are not drawn"
        centres.append(centre)
    # the same camera as the report's page, so the mark moves the same way on screen
    camera = rv.default_camera(motion)
    step = np.diff(rv.project(motion.points[0, [0, 30], motion.marked], camera, "z"), axis=0)[0]
    moved = centres[1] - centres[0]
    assert np.linalg.norm(moved) > 10
    assert moved @ step / (np.linalg.norm(moved) * np.linalg.norm(step)) > 0.9


def test_rbx_view_of_a_urdf_draws_its_boxes_and_prints_the_address(chromium, tmp_path):
    pytest.importorskip("viser")
    port = _free_port()
    urdf = f"{ROBOTS}/double_pendulum/double_pendulum_simple.urdf"
    code = "from rbx.run import console_main; console_main()"
    args = ["view", urdf, "--port", str(port), "--seconds", "60"]
    cmd = [sys.executable, "-c", code, *args]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        deadline = time.time() + 60
        while "open http" not in line and time.time() < deadline:
            line = proc.stderr.readline()
        assert f"open http://localhost:{port}" in line
        pixels = _viewer_shot(chromium, port, str(tmp_path / "urdf.png"))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    # the file's boxes are red, green and blue (URDF materials), shaded by the scene's
    # lights: count the pixels where that channel leads the other two by 0.3
    for c, name in ((0, "red"), (1, "green")):
        others = np.delete(pixels, c, axis=-1).max(axis=-1)
        assert np.sum(pixels[..., c] - others > 0.3) > 1000, f"no {name} box drawn"
