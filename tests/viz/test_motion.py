"""Motion records: link positions against Pinocchio, the stored-sample rule, the file
round trip and its errors; the report page's parts without a browser."""

import json

import numpy as np
import pytest

import rbx.robots as rr
import rbx.viz as rv
from rbx.systems import planar_2r, rrp_leg, slider_crank

UR5 = "data/robots/ur5/ur5_robot.urdf"


def test_robot_motion_puts_every_link_where_pinocchio_does():
    pin = pytest.importorskip("pinocchio")
    robot = rr.load_urdf(UR5)
    model = pin.buildModelFromUrdf(UR5)
    data = model.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (2, 3, robot.n_q))  # two trajectories of three instants
    motion = rv.robot_motion(robot, [0.0, 0.1, 0.2], q)
    assert motion.shape == (2, 3, len(robot.link_names))
    assert motion.names[motion.marked] == "tool0"
    for b in range(2):
        for k in range(3):
            pin.framesForwardKinematics(model, data, q[b, k])
            for i, name in enumerate(robot.link_names):
                want = data.oMf[model.getFrameId(name, pin.BODY)].translation
                np.testing.assert_allclose(motion.points[b, k, i], want, atol=1e-12)
    parents = {motion.names[j]: motion.names[i] for i, j in motion.segments}
    assert parents["tool0"] == "wrist_3_link"


def test_the_shipped_systems_points_are_their_closed_forms():
    p = planar_2r.Params(l1=0.7, l2=0.4)
    q = np.array([[0.3, -1.1], [2.0, 0.5]])
    motion = rv.points_motion(
        lambda qi: planar_2r.points(p, qi),
        [0.0, 1.0],
        q,
        names=planar_2r.POINT_NAMES,
        segments=[(0, 1), (1, 2)],
        marked=2,
    )
    for k, (a, b) in enumerate(q):
        want = [
            [0, 0, 0],
            [0.7 * np.cos(a), 0.7 * np.sin(a), 0],
            [0.7 * np.cos(a) + 0.4 * np.cos(a + b), 0.7 * np.sin(a) + 0.4 * np.sin(a + b), 0],
        ]
        np.testing.assert_allclose(motion.points[0, k], want, atol=1e-12)
    assert len(slider_crank.POINT_NAMES) == slider_crank.points(slider_crank.Params(), 0.3).shape[0]
    q = np.array([0.4, -0.7, 0.9])
    np.testing.assert_allclose(rrp_leg.points(q)[1], rrp_leg.fk_pose(q)[:3, 3], atol=1e-12)


def _motion(B, T, P=3):
    rng = np.random.default_rng(1)
    return rv.Motion(
        t=np.linspace(0, 1, T),
        points=rng.normal(size=(B, T, P, 3)),
        segments=[(0, 1), (1, 2)],
        names=["a", "b", "c"][:P],
        labels=[f"run {i}" for i in range(B)],
    )


def test_stored_motion_keeps_an_evenly_spaced_sample_with_first_and_last():
    big = _motion(10_000, 1_801)
    kept = rv.bounded(big)
    B, T, _ = kept.shape
    # every k-th instant, k = ⌈1801 / 600⌉ = 4: 0, 4, …, 1800 (the last one)
    assert B == rv.MAX_TRAJECTORIES and T == 451
    assert kept.trajectory_index[0] == 0 and kept.trajectory_index[-1] == 9_999
    assert np.all(np.diff(kept.trajectory_index) > 0)
    assert kept.t[0] == big.t[0] and kept.t[-1] == big.t[-1]
    assert kept.labels[-1] == "run 9999" and kept.source_shape == (10_000, 1_801)
    np.testing.assert_array_equal(kept.points[-1, -1], big.points[-1, -1])
    small = _motion(3, 50)
    assert rv.bounded(small).shape == small.shape


def test_motion_file_round_trip_and_errors(tmp_path):
    m = _motion(2, 5)
    path = tmp_path / "motion.npz"
    path.write_bytes(rv.save_motion(m))
    back = rv.load_motion(path)
    np.testing.assert_allclose(back.points, m.points, rtol=1e-6)
    assert back.names == m.names and back.labels == m.labels and back.up == "z"
    path.write_bytes(b"junk")
    with pytest.raises(rv.MotionFileError, match="motion.npz: not a readable motion file"):
        rv.load_motion(path)
    np.savez(path, t=np.zeros(2))
    with pytest.raises(rv.MotionFileError, match="no points, segments, names entry"):
        rv.load_motion(path)
    with pytest.raises(ValueError, match=r"expected \(B, T, P, 3\) with T = len\(t\) = 4"):
        rv.Motion(np.arange(4.0), np.zeros((1, 5, 2, 3)), [], ["a", "b"], [])
    with pytest.raises(ValueError, match="segments index points 0…1, got 0…2"):
        rv.Motion(np.arange(2.0), np.zeros((1, 2, 2, 3)), [(0, 2)], ["a", "b"], [])
    with pytest.raises(ValueError, match="t must be finite and non-decreasing"):
        rv.Motion([1.0, 0.0], np.zeros((1, 2, 1, 3)), [], ["a"], [])


def test_report_embeds_figures_reads_array_headers_and_rounds_non_finite_to_null(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = tmp_path / "exp" / "20261225-000000-demo"
    run.mkdir(parents=True)
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    fig.savefig(run / "line.png")
    plt.close(fig)
    np.savez(run / "big.npz", q=np.zeros((7, 3), np.float32))
    (run / "metrics.json").write_text(json.dumps({"a": {"b": 1.5}, "n": 3}))
    (run / "config.toml").write_text('experiment = "demo"\n')
    m = _motion(1, 4)
    pts = m.points.copy()
    pts[0, 2, 1] = np.nan  # a diverged instant: not drawn, written as null
    (run / "motion.npz").write_bytes(rv.save_motion(rv.Motion(m.t, pts, m.segments, m.names, ())))
    page = rv.report_html(run)
    assert "exp / 20261225-000000-demo" in page and "<td>status</td><td>done</td>" in page
    assert page.count("data:image/png;base64,") == 1
    assert "big.npz: q</td><td>(7, 3) float32" in page
    assert "<td>a.b</td><td>1.5</td>" in page and "provenance.json is missing" in page
    data = json.loads(page.split('id="rbx-motion">')[1].split("</script>")[0])
    assert data["points"][0][(2 * 3 + 1) * 3] is None


def test_rbx_view_of_a_run_without_motion_says_so_and_of_a_missing_path_exits_2(tmp_path, capsys):
    pytest.importorskip("viser")
    import socket

    from rbx.run import main

    run = tmp_path / "exp" / "run"
    run.mkdir(parents=True)
    (run / "metrics.json").write_text('{"rmse": 0.5}')
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["view", str(run), "--port", str(port), "--seconds", "0"]) == 0
    err = capsys.readouterr().err
    assert f"{run} has no motion.npz" in err and f"open http://localhost:{port}" in err
    assert main(["view", str(tmp_path / "nowhere")]) == 2
    assert "does not exist: rbx view takes a run directory" in capsys.readouterr().err
    bare = tmp_path / "bare.urdf"  # no <visual> at all: said, and the skeleton is served
    bare.write_text(
        "<robot name='b'><link name='a'/><link name='c'><inertial><mass value='1'/><inertia"
        " ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial></link><joint name='j'"
        " type='continuous'><parent link='a'/><child link='c'/></joint></robot>"
    )
    assert main(["view", str(bare), "--port", str(port), "--seconds", "0"]) == 0
    assert "bare.urdf has no visual geometry" in capsys.readouterr().err
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    assert main(["view", str(bad), "--port", str(port)]) == 2
    assert "malformed XML" in capsys.readouterr().err


MJCF = """<mujoco model="demo"><asset>
  <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset>
  <worldbody><body name="arm" pos="0 0 0.3">
    <joint name="j1" type="hinge" axis="0 1 0"/>
    <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" rgba="0.2 0.4 0.9 1"/>
    <body name="hand" pos="0.4 0 0" euler="0 0 30">
      <joint name="j2" type="hinge" axis="0 0 1"/>
      <geom type="box" size="0.05 0.02 0.01" pos="0.05 0 0"/>
      <geom type="mesh" mesh="tet" pos="0.1 0.02 0"/>
    </body></body></worldbody></mujoco>"""


def test_mjcf_visuals_sit_where_mujoco_puts_its_geoms(tmp_path):
    mujoco = pytest.importorskip("mujoco")
    robot = rr.load_mjcf(MJCF)
    visuals = rr.mjcf_visuals(MJCF)
    assert [v.geometry for v in visuals] == ["capsule", "box", "mesh"]
    np.testing.assert_allclose(visuals[0].size, [0.03, 0.4])
    np.testing.assert_allclose(visuals[1].size, [0.1, 0.04, 0.02])
    m = mujoco.MjModel.from_xml_string(MJCF)
    d = mujoco.MjData(m)
    q = np.array([0.7, -0.4])
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    T = np.asarray(rr.link_poses(robot, robot.params, q))
    for g, v in enumerate(visuals):
        pose = T[robot.link_index(v.link)] @ v.origin
        np.testing.assert_allclose(pose[:3, 3], d.geom_xpos[g], atol=1e-12)
        np.testing.assert_allclose(pose[:3, :3], d.geom_xmat[g].reshape(3, 3), atol=1e-12)
    vertices, faces = visuals[2].mesh_data
    assert vertices.shape == (4, 3) and faces.shape == (4, 3)


def test_model_viewer_draws_found_meshes_and_names_the_missing_ones(tmp_path):
    pytest.importorskip("viser")
    trimesh = pytest.importorskip("trimesh")
    import socket

    (tmp_path / "pkg" / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.1, 0.2, 0.3)).export(tmp_path / "pkg/meshes/body.stl")
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(
        """<robot name="r"><link name="base"><visual><geometry>
        <mesh filename="package://pkg/meshes/body.stl"/></geometry></visual></link>
        <link name="arm"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"
        ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry>
        <mesh filename="package://pkg/meshes/gone.dae"/></geometry></visual></link>
        <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
        </robot>"""
    )
    elsewhere = tmp_path / "other"
    elsewhere.mkdir()
    visuals = rr.urdf_visuals(urdf, package_dirs=[elsewhere, tmp_path])
    assert visuals[0].mesh_path == (tmp_path / "pkg/meshes/body.stl").resolve()
    assert visuals[1].mesh_path is None
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server, messages = rv.serve_model(rr.load_urdf(urdf), visuals=visuals, port=port)
    server.stop()
    assert messages == ["link 'arm': mesh file not found: package://pkg/meshes/gone.dae"]
    pytest.importorskip("mujoco")
    mjcf_robot = rr.load_mjcf(MJCF)
    server, messages = rv.serve_model(mjcf_robot, visuals=rr.mjcf_visuals(MJCF), port=port)
    server.stop()
    assert messages == []  # capsule, box and the compiled mesh all drawn


def test_viewer_serves_a_motion_with_arrows_and_a_diverged_instant():
    pytest.importorskip("viser")
    import socket

    m = _motion(2, 5)
    pts = m.points.copy()
    pts[1, 3] = np.nan  # a diverged instant: drawn collapsed, not an error
    arrows = np.zeros((2, 5, 1, 2, 3))
    arrows[..., 1, 2] = 0.3
    motion = rv.Motion(m.t, pts, m.segments, m.names, m.labels, marked=2, arrows=arrows)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = rv.serve_motion(motion, port=port, frame=3)
    server.stop()


def test_viewer_playback_advances_through_frames_sparser_than_its_ticks():
    """Frames 1 s apart, played at 4×: the clock keeps the fraction of a frame between its
    30 Hz ticks, so within 0.6 s the slider passes t = 1 s (at most 0.6 × 4 = 2.4 s, so it
    has not wrapped), and it stops with "play"."""
    pytest.importorskip("viser")
    import socket
    import time

    m = rv.Motion([0.0, 1.0, 2.0, 3.0], np.zeros((1, 4, 2, 3)), [(0, 1)], ["a", "b"], ())
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = rv.serve_motion(m, port=port)
    try:
        inputs = getattr(server.gui, "_gui_input_handle_from_uuid", None)
        if inputs is None:
            pytest.skip("this viser keeps its GUI handles elsewhere")
        gui = {h.label: h for h in inputs.values()}
        gui["speed"].value = 4.0
        gui["play"].value = True
        time.sleep(0.6)
        assert 1 <= gui["frame"].value <= 2
        gui["play"].value = False
        time.sleep(0.1)
        stopped = gui["frame"].value
        time.sleep(0.3)
        assert gui["frame"].value == stopped
    finally:
        server.stop()
