"""The live 3-D viewer, in the browser, built on viser (the ``rbx[viz]`` extra).

:func:`serve_motion` plays a :class:`~rbx.viz.Motion` (a run's ``motion.npz``) with
a time slider, play/pause, speed and one checkbox per trajectory;
:func:`serve_model` shows a robot with one slider per coordinate, its URDF visual
geometry (boxes, cylinders, spheres, and meshes whose files are found), its link
frames and joint axes on demand. Both return the running ``viser.ViserServer``
(its threads serve until ``server.stop()``); ``rbx view`` wraps them.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

import numpy as np

from ._motion import Motion

_MAGENTA = (255, 0, 255)
_GREEN = (0, 170, 0)
_PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189))


def _viser():
    try:
        import viser
    except ImportError:
        raise ImportError(
            "the live viewer needs viser: pip install 'rbx[viz]' (the run report, index.html, "
            "needs nothing more)"
        ) from None
    return viser


def _server(host: str, port: int, server):
    if server is not None:
        return server
    return _viser().ViserServer(host=host, port=port, verbose=False)


def address(server) -> str:
    """The address to open in a browser (over SSH: forward the port first,
    ``ssh -L PORT:localhost:PORT host``)."""
    host = server.get_host()
    host = "localhost" if host in ("0.0.0.0", "127.0.0.1", "::") else host
    return f"http://{host}:{server.get_port()}"


def serve_markdown(text: str, *, host: str = "127.0.0.1", port: int = 8080, server=None):
    """A viser server whose panel shows ``text`` (Markdown): what ``rbx view`` serves for a
    run without motion."""
    server = _server(host, port, server)
    server.gui.add_markdown(text)
    return server


def _arrows(motion: Motion, b: int, k: int) -> np.ndarray:
    """The arrows ``(A, 2, 3)`` of trajectory b at instant k; a non-finite one collapsed."""
    a = np.array(motion.arrows[b, k], np.float32)
    a[~np.all(np.isfinite(a), axis=(1, 2))] = 0.0
    return a


def _aim(server, points: np.ndarray, up: str) -> float:
    """Point the first view at ``points`` ``(…, 3)`` as the run report does, put a floor
    grid under them (z-up only); returns their radius [m] (for sizes)."""
    from ._report import camera_eye, camera_for, z_up

    cam = camera_for(points, up)
    server.initial_camera.position = tuple(camera_eye(cam, up).tolist())
    server.initial_camera.look_at = tuple(cam["target"])
    server.initial_camera.up = (0.0, 0.0, 1.0) if up == "z" else (0.0, 1.0, 0.0)
    p = z_up(np.asarray(points, float).reshape(-1, 3), up)
    p = p[np.all(np.isfinite(p), axis=1)]
    radius = float(np.ptp(p, axis=0).max()) / 2 if len(p) else 0.5
    if up == "z" and len(p):
        server.scene.add_grid(
            "/floor",
            width=4 * max(radius, 0.25),
            height=4 * max(radius, 0.25),
            cell_size=0.1,
            section_size=0.5,
            position=(float(p[:, 0].mean()), float(p[:, 1].mean()), float(min(0.0, p[:, 2].min()))),
        )
    return max(radius, 0.05)


def _segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Rod end points ``(S, 2, 3)`` of one frame; a rod with a non-finite end is collapsed
    onto the origin (viser draws every segment it is given)."""
    ends = points[segments] if len(segments) else np.zeros((0, 2, 3))
    bad = ~np.all(np.isfinite(ends), axis=(1, 2))
    ends[bad] = 0.0
    return ends.astype(np.float32)


def serve_motion(
    motion: Motion,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    server=None,
    title: str = "",
    frame: int = 0,
):
    """Show ``motion`` in a viser server (started on ``host:port`` unless ``server`` is
    given) at instant index ``frame`` and return the server.

    Each trajectory is drawn as rods (its segments) and a point cloud (its points), the
    marked point in magenta and its arrows (contact forces) in green; the GUI has a frame
    slider, play/pause, a speed factor and a visibility checkbox per trajectory.
    """
    server = _server(host, port, server)
    scene, gui = server.scene, server.gui
    if motion.up == "y":
        scene.set_up_direction("+y")
    B, T, P = motion.shape
    radius = _aim(server, motion.points, motion.up)
    handles = []
    for b in range(B):
        colour = _PALETTE[b % len(_PALETTE)]
        pts = motion.points[b, 0]
        rods = scene.add_line_segments(
            f"/motion/{b}/rods",
            _segments(pts, motion.segments),
            colour,
            thickness=4.0,
            thickness_units="screen",
        )
        cloud = scene.add_point_cloud(
            f"/motion/{b}/points",
            np.nan_to_num(pts).astype(np.float32),
            np.tile(np.array(colour, np.uint8), (P, 1)),
            point_size=0.04 * radius,
            point_shape="circle",
        )
        mark = arrows = None
        if motion.marked >= 0:
            mark = scene.add_icosphere(f"/motion/{b}/marked", radius=0.05 * radius, color=_MAGENTA)
        if motion.arrows is not None:
            arrows = scene.add_line_segments(
                f"/motion/{b}/arrows",
                _arrows(motion, b, 0),
                _GREEN,
                thickness=3.0,
                thickness_units="screen",
            )
        handles.append((rods, cloud, mark, arrows))
    if title:
        gui.add_markdown(f"**{title}**")
    first = int(min(max(frame, 0), T - 1))
    frame = gui.add_slider("frame", min=0, max=max(T - 1, 1), step=1, initial_value=first)
    clock = gui.add_markdown(f"t = {motion.t[0]:.3f} s")
    playing = gui.add_checkbox("play", initial_value=False)
    speed = gui.add_slider("speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
    shown = [gui.add_checkbox(label[:40], initial_value=True) for label in motion.labels]

    def draw(k: int) -> None:
        k = int(min(max(k, 0), T - 1))
        for b, (rods, cloud, mark, arrows) in enumerate(handles):
            pts = motion.points[b, k]
            rods.points = _segments(pts, motion.segments)
            cloud.points = np.nan_to_num(pts).astype(np.float32)
            visible = shown[b].value
            rods.visible = cloud.visible = visible
            if mark is not None:
                mark.position = tuple(np.nan_to_num(pts[motion.marked]).tolist())
                mark.visible = visible
            if arrows is not None:
                arrows.points = _arrows(motion, b, k)
                arrows.visible = visible
        clock.content = f"t = {motion.t[k]:.3f} s ({k + 1}/{T})"

    frame.on_update(lambda _: draw(frame.value))
    for box in shown:
        box.on_update(lambda _: draw(frame.value))

    def play() -> None:  # while "play" is on, the slider follows a clock at real time × speed
        k = frame.value
        clock, last = motion.t[k], time.perf_counter()
        while playing.value:
            time.sleep(1 / 30)
            if frame.value != k:  # the slider was moved by hand: play on from there
                clock = motion.t[frame.value]
            now = time.perf_counter()
            clock += (now - last) * speed.value
            last = now
            if clock > motion.t[-1]:
                clock = motion.t[0]
            k = int(np.searchsorted(motion.t, clock, side="right")) - 1
            frame.value = k

    def toggle(_) -> None:
        if playing.value and T > 1:
            threading.Thread(target=play, daemon=True).start()

    playing.on_update(toggle)
    draw(first)
    return server


def _mesh(visual, messages: list):
    """A trimesh of a URDF visual in its own frame (scaled), or None with a message."""
    import trimesh

    if visual.geometry == "box":
        return trimesh.creation.box(extents=visual.size)
    if visual.geometry == "cylinder":
        return trimesh.creation.cylinder(radius=visual.size[0], height=visual.size[1])
    if visual.geometry == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=visual.size[0])
    if visual.geometry == "capsule":
        return trimesh.creation.capsule(height=visual.size[1], radius=visual.size[0])
    if visual.geometry == "ellipsoid":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(visual.size)
        return mesh
    if visual.mesh_data is not None:
        return trimesh.Trimesh(*visual.mesh_data, process=False)
    if visual.mesh_path is None:
        messages.append(f"link {visual.link!r}: mesh file not found: {visual.mesh}")
        return None
    try:
        mesh = trimesh.load(visual.mesh_path, force="mesh")
    except Exception as e:  # noqa: BLE001  (any unreadable file: say which, draw the rest)
        messages.append(f"link {visual.link!r}: mesh {visual.mesh_path} cannot be read ({e})")
        return None
    mesh.apply_scale(visual.size)
    return mesh


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a rotation matrix (viser's convention)."""
    from ..kinematics import matrix_to_quat

    return tuple(np.asarray(matrix_to_quat(np.asarray(R, float))).tolist())


def serve_model(
    robot,
    *,
    visuals: Sequence = (),
    q=None,
    host: str = "127.0.0.1",
    port: int = 8080,
    server=None,
):
    """Show ``robot`` in a viser server with one slider per coordinate and return
    ``(server, messages)``; ``messages`` lists what could not be drawn (a mesh file not
    found or unreadable), which the GUI shows too.

    Args:
        robot: a :class:`rbx.robots.Robot`; the sliders move its joints (a floating base
            stays at the base pose in ``q``).
        visuals: :class:`rbx.robots.Visual` geometry (``rbx.robots.urdf_visuals``); a
            link without any is drawn as the stick figure only.
        q: the first configuration, shape ``(n_q,)`` (default: each joint at its limits'
            midpoint where both are finite, else 0; a floating base at the origin).
    """
    import jax

    from ..robots import link_poses

    server = _server(host, port, server)
    scene, gui = server.scene, server.gui
    n_joint = len(robot.joint_names)
    lower, upper = np.asarray(robot.limits.lower, float), np.asarray(robot.limits.upper, float)
    if q is None:
        q = np.zeros(robot.n_q)
        both = np.isfinite(lower) & np.isfinite(upper)
        mid = np.zeros_like(lower)
        mid[both] = 0.5 * (lower[both] + upper[both])
        q[robot.n_q - n_joint :] = mid[-n_joint:] if len(mid) >= n_joint else 0.0
        if robot.floating_base:
            q[6] = 1.0  # identity quaternion (x, y, z, w)
    q = np.array(q, float)
    from ..kinematics import matrix_to_quat

    @jax.jit
    def poses(qq):  # link poses (L, 4, 4) and their rotations as (w, x, y, z) quaternions
        T = link_poses(robot, robot.params, qq)
        return T, jax.vmap(matrix_to_quat)(T[:, :3, :3])

    messages: list[str] = []
    frames = [
        scene.add_frame(f"/robot/{i}", axes_length=0.06, axes_radius=0.003)
        for i in range(len(robot.link_names))
    ]
    by_link = {name: i for i, name in enumerate(robot.link_names)}
    for k, v in enumerate(visuals):
        if v.link not in by_link:
            messages.append(f"visual of unknown link {v.link!r} skipped")
            continue
        mesh = _mesh(v, messages)
        if mesh is None:
            continue
        colour = tuple(int(255 * c) for c in (v.rgba or (0.7, 0.7, 0.75, 1.0))[:3])
        scene.add_mesh_simple(
            f"/robot/{by_link[v.link]}/visual_{k}",
            vertices=np.asarray(mesh.vertices, np.float32),
            faces=np.asarray(mesh.faces, np.uint32),
            color=colour,
            wxyz=_wxyz(v.origin[:3, :3]),
            position=tuple(v.origin[:3, 3].tolist()),
        )
    segments = np.array([(p, i) for i, p in enumerate(robot.link_parent) if p >= 0], int)
    _aim(server, np.asarray(poses(q)[0])[:, :3, 3], "z")
    rods = scene.add_line_segments(
        "/skeleton",
        np.zeros((len(segments), 2, 3)),
        (40, 40, 40),
        thickness=3.0,
        thickness_units="screen",
    )
    show_frames = gui.add_checkbox("link frames", initial_value=True)
    show_axes = gui.add_checkbox("joint axes", initial_value=False)
    axes = scene.add_line_segments(
        "/joint_axes",
        np.zeros((0, 2, 3)),
        (220, 30, 30),
        thickness=3.0,
        thickness_units="screen",
        visible=False,
    )
    if messages:
        gui.add_markdown(
            f"**{len(messages)} visual(s) not drawn** (the link frames and skeleton are); "
            "see the terminal. Meshes are looked for under --package-dir."
        )
    joint_links = []
    for b in robot.bodies[1:]:
        i = robot.link_joint.index(b.joint) if b.joint in robot.link_joint else -1
        joint_links.append((i, np.asarray(b.axis, float)))
    sliders = []
    first = robot.n_q - n_joint
    for j, name in enumerate(robot.joint_names):
        lo = lower[j] if np.isfinite(lower[j]) else -np.pi
        hi = upper[j] if np.isfinite(upper[j]) else np.pi
        s = gui.add_slider(
            name,
            min=float(lo),
            max=float(hi),
            step=1e-3,
            initial_value=float(np.clip(q[first + j], lo, hi)),
        )
        sliders.append(s)

    def draw() -> None:
        qq = q.copy()
        qq[first:] = [s.value for s in sliders]
        T, quats = (np.asarray(x) for x in poses(qq))
        for i, f in enumerate(frames):
            f.wxyz, f.position = tuple(quats[i].tolist()), tuple(T[i, :3, 3].tolist())
            f.show_axes = show_frames.value
        rods.points = T[segments][:, :, :3, 3].astype(np.float32)
        ends = [
            (T[i, :3, 3], T[i, :3, 3] + 0.12 * T[i, :3, :3] @ a) for i, a in joint_links if i >= 0
        ]
        axes.points = np.asarray(ends, np.float32).reshape(-1, 2, 3)
        axes.visible = show_axes.value

    for s in (*sliders, show_frames, show_axes):
        s.on_update(lambda _: draw())
    draw()
    return server, messages
