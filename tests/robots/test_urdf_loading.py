"""URDF loading: the tree it builds, and a clear error (naming the culprit) for bad input."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from _robot_models import BRANCHED_MIMIC, MASSLESS_FRAME, SHIPPED, SKEW_CHAIN, joint, link, urdf

import rbx.robots as rr


def test_tree_structure_of_the_panda():
    robot = rr.load_urdf(SHIPPED["panda"])
    assert robot.joint_names[:7] == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert robot.joint_names[7] == "panda_finger_joint1"
    assert robot.moving_joint_names[-1] == "panda_finger_joint2"
    assert len(robot.link_names) == 13 and robot.link_names[0] == "panda_link0"
    # panda_link8, panda_hand and panda_hand_tcp are welded to panda_link7's body
    b7 = robot.link_body[robot.link_index("panda_link7")]
    for name in ("panda_link8", "panda_hand", "panda_hand_tcp"):
        assert robot.link_body[robot.link_index(name)] == b7
    np.testing.assert_allclose(
        robot.limits.upper[:7], [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    )
    np.testing.assert_allclose(robot.params.damping[-2:], [0.3, 0.3])
    E = robot.mimic_matrix()
    assert E.shape == (9, 8) and E[8, 7] == 1.0


def test_mimic_multiplier_and_offset_move_the_follower_exactly():
    robot = rr.load_urdf(BRANCHED_MIMIC)
    free = rr.load_urdf(BRANCHED_MIMIC, mimic=False)
    assert "r1" not in robot.joint_names and "r1" in free.joint_names
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, robot.n_q)
    qf = np.zeros(free.n_q)
    for i, n in enumerate(robot.joint_names):
        qf[free.joint_names.index(n)] = q[i]
    qf[free.joint_names.index("r1")] = -1.5 * q[robot.joint_names.index("l1")] + 0.2
    np.testing.assert_allclose(
        rr.link_poses(robot, robot.params, q), rr.link_poses(free, free.params, qf), atol=1e-15
    )


def test_continuous_joint_is_unbounded_and_rpy_origin_read():
    robot = rr.load_urdf(SKEW_CHAIN)
    i = robot.joint_names.index("spin")
    assert robot.limits.lower[i] == -np.inf and robot.limits.upper[i] == np.inf
    assert robot.limits.lower[robot.joint_names.index("slide")] == -2.0


def test_mesh_references_are_ignored(tmp_path):
    text = urdf(
        "meshy",
        [
            '<link name="base"><visual><geometry><mesh filename="package://nope/base.dae"/>'
            "</geometry></visual></link>",
            link("arm"),
            joint("j", "revolute", "base", "arm"),
            '<gazebo reference="arm"><material>Gazebo/Grey</material></gazebo>',
        ],
    )
    path = tmp_path / "meshy.urdf"
    path.write_text(text)
    assert rr.load_urdf(path).joint_names == ("j",)


def _two_links(joint_kind="revolute", inertial=None, extra=""):
    arm = inertial if inertial is not None else link("arm")
    return urdf(
        "t", ['<link name="base"/>', arm, joint("j", joint_kind, "base", "arm", extra=extra)]
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("<robot><link name='a'>", "malformed XML"),
        (
            urdf(
                "t",
                [
                    link("base"),
                    link("arm"),
                    link("hand"),
                    joint("j", "revolute", "base", "arm"),
                    joint("f", "floating", "arm", "hand"),
                ],
            ),
            "joint 'f' has type 'floating' below the root",
        ),
        (_two_links("planar"), "joint 'j' has type 'planar'"),
        (_two_links("screw"), "joint 'j' has unknown type 'screw'"),
        (_two_links(inertial='<link name="arm"/>'), "joint 'j' moves no mass"),
        (_two_links(inertial=link("arm", -1.0)), "link 'arm': mass must be ≥ 0"),
        (_two_links(inertial=link("arm", 1.0, I=(1, 0, 0, 1, 0, 3))), "link 'arm'.*triangle"),
        (_two_links(inertial=link("arm", 1.0, I=(-1, 0, 0, 1, 0, 1))), "link 'arm'.*negative"),
        (_two_links(inertial=link("arm", 0.0)), "link 'arm': mass 0 with a non-zero inertia"),
        (
            _two_links(inertial=link("arm", 0.0, I=(0, 0, 0, 0, 0, 0))),
            "joint 'j' moves no mass",
        ),
        (
            _two_links(extra='<mimic joint="ghost"/>'),
            "joint 'j' mimics unknown moving joint 'ghost'",
        ),
        (
            urdf(
                "t", ['<link name="base"/>', link("arm"), joint("j", "revolute", "base", "elbow")]
            ),
            "joint 'j' refers to unknown link 'elbow'",
        ),
        (urdf("t", [link("a"), link("b")]), "exactly one root link"),
        (
            urdf(
                "t",
                [
                    '<link name="base"/>',
                    link("arm"),
                    joint("j", "revolute", "base", "arm", axis="0 0 0"),
                ],
            ),
            "joint 'j': axis .* zero length",
        ),
        (
            urdf(
                "t",
                [
                    '<link name="base"/>',
                    link("arm"),
                    joint("j", "revolute", "base", "arm", xyz="1 x 0"),
                ],
            ),
            "joint 'j': xyz='1 x 0' is not a list of numbers",
        ),
    ],
)
def test_bad_models_raise_a_clear_error(text, match):
    with pytest.raises(rr.ModelError, match=match):
        rr.load_urdf(text)


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.urdf"):
        rr.load_urdf(tmp_path / "nothere.urdf")


def test_unknown_link_name_lists_the_links():
    robot = rr.load_urdf(SHIPPED["ur5"])
    with pytest.raises(ValueError, match="no link 'hand'.*tool0"):
        rr.link_pose(robot, robot.params, jnp.zeros(6), "hand")


def test_float32_params_and_kinematics_keep_dtype():
    robot = rr.load_urdf(SHIPPED["ur5"], dtype=jnp.float32)
    assert robot.params.mass.dtype == jnp.float32
    q = jnp.zeros(6, jnp.float32)
    assert rr.link_pose(robot, robot.params, q, "tool0").dtype == jnp.float32
    assert rr.crba(robot, robot.params, q).dtype == jnp.float32
    assert rr.link_jacobian(robot, robot.params, q, "tool0", frame="body").dtype == jnp.float32


def test_duplicate_joint_names_are_refused_as_pinocchio_does():
    """Two joints named 'j': Pinocchio (urdfdom) refuses the file; so does rbx, naming it."""
    import pinocchio as pin

    text = urdf(
        "dup",
        [
            '<link name="base"/>',
            link("a"),
            link("b"),
            joint("j", "revolute", "base", "a"),
            joint("j", "revolute", "a", "b", xyz="0.3 0 0"),
        ],
    )
    with pytest.raises(ValueError):
        pin.buildModelFromXML(text)
    with pytest.raises(rr.ModelError, match="joint 'j' is defined twice"):
        rr.load_urdf(text)


def test_joint_order_of_a_branched_tree_is_pinocchios():
    """Siblings declared out of name order, a fixed joint between a link and its
    children, upper- and lower-case names: the joints come depth first with each
    link's child joints by name, exactly Pinocchio's ``model.names[1:]``."""
    import pinocchio as pin

    parts = ['<link name="base"/>'] + [
        link(n) for n in ("t", "z", "a", "m", "za", "zb", "aa", "ab", "f", "g")
    ]
    parts += [
        joint("jt", "revolute", "base", "t"),
        joint("zz", "revolute", "t", "z", xyz="0.1 0 0"),
        joint("aa", "prismatic", "t", "a", xyz="0 0.1 0", axis="1 0 0"),
        joint("Mm", "revolute", "t", "m", xyz="0 0 0.1"),
        joint("_weld", "fixed", "t", "f", xyz="0.2 0 0"),
        joint("g1", "revolute", "f", "g", axis="0 1 0"),
        joint("z2", "revolute", "z", "zb", axis="1 0 0"),
        joint("z1", "revolute", "z", "za", axis="0 1 0"),
        joint("a2", "revolute", "a", "ab"),
        joint("a1", "revolute", "a", "aa", axis="1 0 0"),
    ]
    text = urdf("branches", parts)
    model = pin.buildModelFromXML(text)
    robot = rr.load_urdf(text)
    assert robot.joint_names == tuple(model.names[1:])
    assert robot.joint_names == ("jt", "Mm", "g1", "aa", "a1", "a2", "zz", "z1", "z2")
    # the kinematics agree joint for joint in this order
    q = np.linspace(-0.8, 0.9, robot.n_q)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    T = rr.link_poses(robot, robot.params, q)
    for i, name in enumerate(robot.link_names):
        np.testing.assert_allclose(
            T[i], data.oMf[model.getFrameId(name, pin.BODY)].homogeneous, atol=1e-12, err_msg=name
        )


def _one_joint(kind, limit, name="j", extra=""):
    return (
        f'<robot name="t"><link name="base"/>{link("a")}<joint name="{name}" type="{kind}">'
        f'<parent link="base"/><child link="a"/><axis xyz="0 0 1"/>{limit}{extra}</joint></robot>'
    )


@pytest.mark.parametrize(
    ("kind", "limit"),
    [
        ("prismatic", '<limit upper="0.5" effort="3" velocity="2"/>'),
        ("prismatic", '<limit lower="-0.25" effort="3" velocity="2"/>'),
        ("prismatic", '<limit lower="0" upper="0" effort="3" velocity="2"/>'),
        ("revolute", '<limit lower="0" upper="0" effort="3" velocity="2"/>'),
        ("revolute", '<limit effort="3" velocity="2"/>'),
        ("revolute", '<limit upper="1.5" effort="3" velocity="2"/>'),
        ("revolute", '<limit lower="-1" upper="2" effort="0" velocity="0"/>'),
    ],
)
def test_position_limits_default_to_zero_as_the_urdf_spec_and_pinocchio(kind, limit):
    """A missing lower or upper is 0 (URDF spec); lower = upper = 0 is a locked joint
    [0, 0], not an unlimited one: the limits Pinocchio reads from the same file."""
    import pinocchio as pin

    text = _one_joint(kind, limit)
    model = pin.buildModelFromXML(text)
    lim = rr.load_urdf(text).limits
    np.testing.assert_array_equal(lim.lower, model.lowerPositionLimit)
    np.testing.assert_array_equal(lim.upper, model.upperPositionLimit)
    np.testing.assert_array_equal(lim.velocity, model.velocityLimit)
    np.testing.assert_array_equal(lim.effort, model.effortLimit)


def test_continuous_joint_with_a_limit_element_stays_unbounded():
    lim = rr.load_urdf(
        _one_joint("continuous", '<limit lower="-1" upper="1" effort="3" velocity="2"/>')
    ).limits
    assert lim.lower[0] == -np.inf and lim.upper[0] == np.inf
    assert lim.effort[0] == 3.0 and lim.velocity[0] == 2.0


@pytest.mark.parametrize("attr", ["velocity", "effort"])
def test_negative_velocity_and_effort_limits_are_refused(attr):
    v = {"velocity": "2", "effort": "3", attr: "-1"}
    limit = f'<limit lower="-1" upper="1" effort="{v["effort"]}" velocity="{v["velocity"]}"/>'
    text = _one_joint("revolute", limit)
    with pytest.raises(rr.ModelError, match=f"joint 'j': {attr}='-1' of <limit> must be ≥ 0"):
        rr.load_urdf(text)


_NUMBERS = (
    '<robot name="t"><link name="base"/>'
    '<link name="arm"><inertial><origin xyz="{com}" rpy="{irpy}"/><mass value="{mass}"/>'
    '<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>'
    '<link name="hand"><inertial><mass value="0.5"/>'
    '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
    '<joint name="j" type="revolute"><parent link="base"/><child link="arm"/>'
    '<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
    '<limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="{velocity}"/>'
    '<dynamics damping="{damping}" friction="{friction}"/></joint>'
    '<joint name="k" type="revolute"><parent link="arm"/><child link="hand"/>'
    '<origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>'
    '<limit lower="-1" upper="1" effort="1" velocity="1"/>'
    '<mimic joint="j" multiplier="{multiplier}" offset="{offset}"/></joint></robot>'
)
_GOOD = dict(
    com="0.1 0 0",
    irpy="0 0 0",
    mass="1",
    ixx="0.01",
    xyz="0 0 0.1",
    rpy="0 0 0",
    axis="0 0 1",
    lower="-1",
    upper="1",
    effort="5",
    velocity="2",
    damping="0.1",
    friction="0.05",
    multiplier="1",
    offset="0",
)


def test_the_number_template_loads():
    assert rr.load_urdf(_NUMBERS.format(**_GOOD)).joint_names == ("j",)


@pytest.mark.parametrize(
    ("attr", "value", "match"),
    [
        ("xyz", "0 nan 0.1", "joint 'j': xyz='0 nan 0.1' of <origin>"),
        ("rpy", "0 inf 0", "joint 'j': rpy='0 inf 0' of <origin>"),
        ("axis", "0 0 nan", "joint 'j': xyz='0 0 nan' of <axis>"),
        ("lower", "-inf", "joint 'j': lower='-inf' of <limit>"),
        ("upper", "nan", "joint 'j': upper='nan' of <limit>"),
        ("effort", "inf", "joint 'j': effort='inf' of <limit>"),
        ("velocity", "nan", "joint 'j': velocity='nan' of <limit>"),
        ("damping", "nan", "joint 'j': damping='nan' of <dynamics>"),
        ("friction", "inf", "joint 'j': friction='inf' of <dynamics>"),
        ("multiplier", "nan", "joint 'k': multiplier='nan' of <mimic>"),
        ("offset", "-inf", "joint 'k': offset='-inf' of <mimic>"),
        ("mass", "nan", "link 'arm': value='nan' of <mass>"),
        ("ixx", "inf", "link 'arm': ixx='inf' of <inertia>"),
        ("com", "0 0 nan", "link 'arm': xyz='0 0 nan' of <origin>"),
        ("irpy", "nan 0 0", "link 'arm': rpy='nan 0 0' of <origin>"),
    ],
)
def test_non_finite_numbers_are_refused_naming_element_attribute_and_value(attr, value, match):
    text = _NUMBERS.format(**{**_GOOD, attr: value})
    with pytest.raises(rr.ModelError, match=match + ".* finite"):
        rr.load_urdf(text)


def test_a_link_without_inertial_is_a_massless_frame_as_in_pinocchio():
    """A link with no <inertial> between two moving joints (valid URDF): massless, and
    the dynamics of the tree match Pinocchio's, which loads it the same way."""
    import pinocchio as pin

    text = MASSLESS_FRAME
    robot = rr.load_urdf(text)
    i = robot.link_index("bare")
    assert float(robot.params.mass[i]) == 0.0
    assert not np.any(robot.params.inertia[i]) and not np.any(robot.params.com[i])
    model = pin.buildModelFromXML(text)
    data = model.createData()
    q = np.array([0.3, -0.5, 0.8])
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(rr.crba(robot, robot.params, q), M, atol=1e-12)


def _rounded_inertia_link(I):
    ixx, ixy, ixz, iyy, iyz, izz = (repr(float(x)) for x in I)
    return (
        '<link name="arm"><inertial><origin xyz="0.1 0 0"/><mass value="0.8"/>'
        f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>'
        "</inertial></link>"
    )


def _tensor(I):
    ixx, ixy, ixz, iyy, iyz, izz = I
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def test_a_rounded_inertia_is_projected_with_a_warning_naming_the_link():
    """Smallest principal moment −3.5e-8 kg·m² (a published file's rounding), within
    the tolerance max(1e-6 λ_max, 1e-7): accepted with an InertiaWarning; the tensor
    used is the nearest physical one (same axes, moments projected onto the set)."""
    R = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    lam = np.array([-3.5e-8, 0.004, 0.004])  # a thin rod, rounded
    I = R @ np.diag(lam) @ R.T
    vals = (I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2])
    text = _two_links(inertial=_rounded_inertia_link(vals))
    with pytest.warns(rr.InertiaWarning, match="link 'arm'.*nearest physical tensor"):
        robot = rr.load_urdf(text)
    got = np.asarray(robot.params.inertia[robot.link_index("arm")])
    ev = np.linalg.eigvalsh(got)
    assert ev[0] >= -1e-17 and ev[0] + ev[1] >= ev[2] - 1e-17
    # both faces λ1 + λ2 ≥ λ3 and λ1 + λ3 ≥ λ2 are violated; the nearest point of
    # their intersection (λ1 = 0, λ2 = λ3) is (0, 0.004, 0.004), which is physical
    np.testing.assert_allclose(got, R @ np.diag([0.0, 0.004, 0.004]) @ R.T, atol=1e-15)
    # a valid file loads without any warning
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rr.load_urdf(_two_links())


def test_a_triangle_violation_within_tolerance_is_projected_onto_the_face():
    lam = np.array([0.001, 0.002, 0.003 + 5e-8])  # I1 + I2 < I3 by 5e-8
    text = _two_links(inertial=_rounded_inertia_link((lam[0], 0, 0, lam[1], 0, lam[2])))
    with pytest.warns(rr.InertiaWarning, match="link 'arm'"):
        robot = rr.load_urdf(text)
    got = np.diag(np.asarray(robot.params.inertia[robot.link_index("arm")]))
    # Euclidean projection onto the face λ3 = λ1 + λ2: move along (1, 1, −1)/√3
    np.testing.assert_allclose(got, lam + 5e-8 / 3 * np.array([1, 1, -1]), rtol=0, atol=1e-15)


@pytest.mark.parametrize("lam", [(-2e-7, 0.01, 0.01), (-1e-4, 0.1, 0.1), (0.001, 0.002, 0.0032)])
def test_inertias_beyond_the_rounding_tolerance_are_refused(lam):
    text = _two_links(inertial=_rounded_inertia_link((lam[0], 0, 0, lam[1], 0, lam[2])))
    with pytest.raises(rr.ModelError, match="link 'arm': inertia tensor .*tolerance"):
        rr.load_urdf(text)


_POINT = (0, 0, 0, 0, 0, 0)


@pytest.mark.parametrize(
    ("parts", "culprit"),
    [
        # a point mass on the axis of the only (revolute) joint
        ([link("a", 1.0, xyz="0 0 0.3", I=_POINT), joint("j", "revolute", "base", "a")], "j"),
        # a massless link, then a slide along the first joint's axis carrying a point
        # mass on that axis: the slide moves it, the revolute joint above does not
        (
            [
                link("a", 0.0, I=_POINT),
                link("b", 2.0, xyz="0 0 0.1", I=_POINT),
                joint("j1", "revolute", "base", "a", xyz="0.2 0.1 0", axis="0 0 1"),
                joint("j2", "prismatic", "a", "b", xyz="0 0 0.4", axis="0 0 1"),
            ],
            "j1",
        ),
        # a thin rod along the axis has inertia, but none about the axis
        (
            [
                link("a", 1.0, xyz="0 0 0.3", I=(0.01, 0, 0, 0.01, 0, 0)),
                joint("j", "revolute", "base", "a"),
            ],
            "j",
        ),
    ],
)
def test_a_joint_that_moves_no_inertia_about_its_axis_is_refused(parts, culprit):
    """Pinocchio loads these, and its mass matrix has a zero diagonal entry for the
    culprit (forward dynamics would divide by zero); rbx refuses them at load."""
    import pinocchio as pin

    text = urdf("singular", ['<link name="base"/>', *parts])
    model = pin.buildModelFromXML(text)
    M = pin.crba(model, model.createData(), pin.neutral(model))
    assert abs(M[model.getJointId(culprit) - 1, model.getJointId(culprit) - 1]) < 1e-15
    with pytest.raises(rr.ModelError, match=f"joint '{culprit}' moves no mass or inertia"):
        rr.load_urdf(text)


def test_a_point_mass_off_the_axis_loads_and_has_finite_dynamics():
    text = urdf(
        "pendulum",
        [
            '<link name="base"/>',
            link("a", 1.0, xyz="0.3 0 0", I=_POINT),
            joint("j", "revolute", "base", "a", axis="0 1 0"),
        ],
    )
    robot = rr.load_urdf(text)
    qdd = rr.recursive_forward_dynamics(
        robot, robot.params, jnp.zeros(1), jnp.zeros(1), jnp.zeros(1)
    )
    # a point pendulum at angle 0 (horizontal), g = 9.81 along −z: q̈ = g / l
    np.testing.assert_allclose(qdd, [9.81 / 0.3], rtol=1e-12)
