"""Every shipped robot and two unseen trees against Pinocchio, 1,000 random states each.

Pinocchio (``buildModelFromUrdf`` / ``buildModelFromXML`` on the same text)
is an independent implementation: M (crba), C q̇ + G and G (rnea), forward
dynamics (aba, or M⁻¹(τ − h) for mimic models), inverse dynamics (rnea),
and every link's pose and space/body Jacobian. Coordinates are mapped by
joint name; a continuous joint is (cos θ, sin θ) in Pinocchio's q. Every rbx
path is checked: the autodiff Lagrangian (``rbx.mass_matrix`` etc. on the
energies of ``robot.system``), the recursive one unrolled and looped
(``rbx.robots.crba``/``rnea``/``recursive_forward_dynamics`` with
``method="unrolled"`` / ``"looped"``: the articulated-body algorithm), and
``robot.system``'s own forward and inverse dynamics (the recursive shortcut).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin  # the test extra installs it; never skipped
import pytest
from _robot_models import SHIPPED, UNSEEN, random_states

import rbx
import rbx.robots as rr

N_STATES = 1000
TOL = 1e-10

CASES = [
    ("ur5", False),
    ("panda", True),  # the second finger mimics the first: 8 coordinates
    ("panda", False),  # the second finger as its own coordinate: 9
    ("double_pendulum", False),
    ("solo12", False),
    ("skew_chain", False),
    ("branched_mimic", True),
    ("chain30", False),  # 30 random axes and origins, prismatic joints mid-chain
]
# The unrolled path compiles in time that grows with the number of bodies; it is
# checked on the trees of up to ``rr.UNROLLED_MAX_BODIES`` moving bodies, where
# ``method="auto"`` chooses it (mimic joints, prismatic joints and branches among them).
UNROLLED_CASES = [
    c for c in CASES if c[0] in ("ur5", "panda", "double_pendulum", "skew_chain", "branched_mimic")
]


def _load(name, mimic):
    if name in SHIPPED:
        text = SHIPPED[name].read_text()
    else:
        text = UNSEEN[name]
    robot = rr.load_urdf(text, mimic=mimic)
    model = pin.buildModelFromXML(text, mimic=True) if mimic else pin.buildModelFromXML(text)
    return robot, model


def _coordinate_map(robot, model):
    """For each rbx coordinate: (Pinocchio idx_q, idx_v, is continuous)."""
    out = []
    for name in robot.joint_names:
        j = model.joints[model.getJointId(name)]
        out.append((j.idx_q, j.idx_v, j.nq == 2))
    return out


def _pin_q(cmap, model, q):
    qp = np.zeros(model.nq)
    for (iq, _, cont), x in zip(cmap, q, strict=True):
        if cont:
            qp[iq : iq + 2] = np.cos(x), np.sin(x)
        else:
            qp[iq] = x
    return qp


def _pin_v(cmap, model, v):
    vp = np.zeros(model.nv)
    vp[[iv for _, iv, _ in cmap]] = v
    return vp


def _pinocchio_reference(robot, model, q, qd, qdd):
    data = model.createData()
    mimic = len(robot.bodies) - 1 != robot.n_q  # Pinocchio's aba has no mimic joints
    cmap = _coordinate_map(robot, model)
    iv = [c[1] for c in cmap]
    frames = [model.getFrameId(name) for name in robot.link_names]
    ref = {k: [] for k in ("M", "h", "G", "fd", "id", "poses", "Js", "Jb")}
    for x, xd, xdd in zip(q, qd, qdd, strict=True):
        if mimic:  # Pinocchio 4.1's crba on a mimic model leaves stale entries in a reused Data
            data = model.createData()
        qp, vp, ap = _pin_q(cmap, model, x), _pin_v(cmap, model, xd), _pin_v(cmap, model, xdd)
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.rnea(model, data, qp, vp, np.zeros(model.nv))
        tau = pin.rnea(model, data, qp, vp, ap)
        ref["M"].append(M[np.ix_(iv, iv)])
        ref["h"].append(h[iv])
        ref["G"].append(pin.computeGeneralizedGravity(model, data, qp)[iv])
        ref["id"].append(tau[iv])
        if mimic:
            ref["fd"].append(np.linalg.solve(M[np.ix_(iv, iv)], xdd - h[iv]))
        else:
            ref["fd"].append(pin.aba(model, data, qp, vp, _pin_v(cmap, model, xdd))[iv])
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)
        ref["poses"].append(np.stack([data.oMf[f].homogeneous for f in frames]))
        for key, rf in (("Js", pin.WORLD), ("Jb", pin.LOCAL)):
            J = np.stack([pin.getFrameJacobian(model, data, f, rf) for f in frames])
            ref[key].append(np.concatenate([J[:, 3:], J[:, :3]], axis=1)[:, :, iv])
    return {k: np.stack(v) for k, v in ref.items()}


def _recursive(robot, method, *, kinematics):
    """Recursive dynamics (and, with ``kinematics``, every link's pose and Jacobians):
    one jitted, vmapped call."""
    P = robot.params

    def one(q, qd, qdd):
        z = jnp.zeros_like(qd)
        # h = RNEA(q, q̇, 0), G = RNEA(q, 0, 0), ID = RNEA(q, q̇, q̈): one RNEA in the
        # program, mapped over the three (q̇, q̈) pairs (a third of its compile time)
        rnea = jax.vmap(lambda v, a: rr.rnea(robot, P, q, v, a, method=method))
        h, G, tau = rnea(jnp.stack([qd, z, qd]), jnp.stack([z, z, qdd]))
        out = {
            "M": rr.crba(robot, P, q, method=method),
            "h": h,
            "G": G,
            "fd": rr.recursive_forward_dynamics(robot, P, q, qd, qdd, method=method),
            "id": tau,
        }
        if kinematics:
            out["poses"] = rr.link_poses(robot, P, q, method=method)
            out["Js"] = rr.link_jacobians(robot, P, q, frame="space", method=method)
            out["Jb"] = rr.link_jacobians(robot, P, q, frame="body", method=method)
        return out

    return jax.jit(jax.vmap(one))


def _lagrangian(robot, keys):
    """The engine on the robot's energies alone (autodiff of the link-twist energies)."""
    sys_ = robot.system.without_shortcuts()
    P = robot.params
    fns = {
        "M": lambda q, qd, qdd: rbx.mass_matrix(sys_, P, q),
        "h": lambda q, qd, qdd: rbx.bias_force(sys_, P, q, qd),
        "G": lambda q, qd, qdd: rbx.gravity_vector(sys_, P, q),
        "fd": lambda q, qd, qdd: rbx.forward_dynamics(sys_, P, q, qd, qdd),
        "id": lambda q, qd, qdd: rbx.inverse_dynamics(sys_, P, q, qd, qdd),
    }
    return jax.jit(jax.vmap(lambda *a: {k: fns[k](*a) for k in keys}))


def _assert_close(name, path, got, ref):
    for key, want in ref.items():
        if key not in got:
            continue
        scale = max(1.0, float(np.abs(want).max()))
        err = float(np.abs(got[key] - want).max())
        assert err <= TOL * scale, f"{name}: {path} {key} error {err:.3g} (scale {scale:.3g})"


def _rigid(robot):
    """Params without joint damping/friction/armature (Pinocchio's rigid-body equations)."""
    z = jnp.zeros_like(robot.params.damping)
    return robot.replace(params=robot.params.replace(damping=z, friction=z, armature=z))


_CACHE = {}


def _compared(name, mimic):
    """(name, robot, states, Pinocchio's reference) per case, computed once."""
    if (name, mimic) not in _CACHE:
        robot, model = _load(name, mimic)
        robot = _rigid(robot)
        assert model.nv == robot.n_q
        states = random_states(robot, N_STATES, seed=sum(map(ord, name)))
        _CACHE[name, mimic] = name, robot, states, _pinocchio_reference(robot, model, *states)
    return _CACHE[name, mimic]


@pytest.fixture(scope="module", params=CASES, ids=[f"{n}-mimic{m}" for n, m in CASES])
def compared(request):
    return _compared(*request.param)


_ROUTES = {}


def _routes(name, robot, states):
    """Every route's values at the case's states, from one compiled program per case
    (XLA merges the system's route with the explicit path it takes, so it compiles once):
    ``"looped"`` and, on the unrolled cases, ``"unrolled"`` (dynamics and kinematics), and
    ``"system"`` (forward and inverse dynamics of ``robot.system``)."""
    key = name, robot.n_q  # the Panda with and without its mimic finger
    if key not in _ROUTES:
        sys_, P = robot.system, robot.params
        paths = {"looped": _recursive(robot, "looped", kinematics=True)}
        if name in {n for n, _ in UNROLLED_CASES}:
            paths["unrolled"] = _recursive(robot, "unrolled", kinematics=True)
        paths["system"] = jax.vmap(
            lambda q, qd, t: {
                "fd": rbx.forward_dynamics(sys_, P, q, qd, t),
                "id": rbx.inverse_dynamics(sys_, P, q, qd, t),
            }
        )
        _ROUTES[key] = jax.jit(lambda *s: {k: f(*s) for k, f in paths.items()})(*states)
    return _ROUTES[key]


def test_looped_dynamics_and_kinematics_match_pinocchio(compared):
    name, robot, states, ref = compared
    _assert_close(name, "looped/kinematics", _routes(name, robot, states)["looped"], ref)


@pytest.mark.slow
@pytest.mark.parametrize("case", UNROLLED_CASES, ids=[f"{n}-mimic{m}" for n, m in UNROLLED_CASES])
def test_unrolled_dynamics_and_kinematics_match_pinocchio(case):
    name, robot, states, ref = _compared(*case)
    _assert_close(name, "unrolled/kinematics", _routes(name, robot, states)["unrolled"], ref)


def test_robot_system_takes_the_recursive_route(compared):
    """``rbx.forward_dynamics`` / ``inverse_dynamics`` on ``robot.system`` (whose
    shortcut is the recursive path) against Pinocchio's aba and rnea."""
    name, robot, states, ref = compared
    _assert_close(name, "system", _routes(name, robot, states)["system"], ref)


@pytest.mark.slow
def test_lagrangian_matches_pinocchio(compared):
    """M, C q̇ + G and G from the energies by autodiff on every tree up to 12 joints (the
    engine's forward dynamics from them against both recursive routes in
    test_joint_terms_agree_across_paths; its inverse dynamics is M q̈ + h − Q_nc)."""
    name, robot, states, ref = compared
    if name == "chain30":  # 30 joints: the Lagrangian's compile grows as n³ (docs/robots.md)
        keys = ("G",)
    else:
        keys = ("M", "h", "G")
    _assert_close(name, "lagrangian", _lagrangian(robot, keys)(*states), ref)


def test_shipped_masses_and_sizes():
    """Total masses and coordinate counts as Pinocchio reads the same files."""
    expect = {
        "ur5": (6, 20.99),
        "panda": (8, 17.45),
        "double_pendulum": (2, 0.60),
        "solo12": (12, 2.50),
    }
    for name, (n, mass) in expect.items():
        robot = rr.load_urdf(SHIPPED[name])
        assert robot.n_q == n
        assert float(jnp.sum(robot.params.mass)) == pytest.approx(mass, abs=0.006)
        model = pin.buildModelFromUrdf(str(SHIPPED[name]), mimic=True)
        total = sum(model.inertias[i].mass for i in range(model.njoints))  # the base's too
        assert float(jnp.sum(robot.params.mass)) == pytest.approx(total, abs=1e-12)
    assert rr.load_urdf(SHIPPED["panda"], mimic=False).n_q == 9


def test_joint_terms_agree_across_paths():
    """Armature, damping and Coulomb friction (zero in the Pinocchio cases): the looped
    articulated-body FD and the unrolled FD against the engine on the energies, where
    the armature enters as ½ a θ̇² and the friction through Q_nc."""
    robot = rr.load_urdf(UNSEEN["skew_chain"])
    rng = np.random.default_rng(7)
    nm = robot.params.armature.shape
    P = robot.params.replace(
        armature=jnp.asarray(rng.uniform(0.01, 0.2, nm)),
        damping=jnp.asarray(rng.uniform(0.0, 0.3, nm)),
        friction=jnp.asarray(rng.uniform(0.0, 0.3, nm)),
    )
    q, qd, tau = random_states(robot, 8, seed=3)
    lag = robot.system.without_shortcuts()
    ref = jax.jit(jax.vmap(lambda q, qd, t: rbx.forward_dynamics(lag, P, q, qd, t)))(q, qd, tau)
    for method in ("looped", "unrolled"):
        fd = jax.vmap(
            lambda q, qd, t, m=method: rr.recursive_forward_dynamics(robot, P, q, qd, t, method=m)
        )
        got = jax.jit(fd)(q, qd, tau)
        err = float(jnp.abs(got - ref).max())
        assert err <= TOL * max(1.0, float(jnp.abs(ref).max())), (method, err)


@pytest.mark.parametrize("name", ["double_pendulum", "branched_mimic"])
def test_auto_forward_dynamics_has_the_unrolled_value_and_the_looped_derivative(name):
    """method="auto" returns the unrolled q̈ and differentiates the loops (forward and
    reverse mode, with respect to the state, the torque and the inertial parameters);
    both derivatives agree with central differences of the unrolled value."""
    text = SHIPPED[name].read_text() if name in SHIPPED else UNSEEN[name]
    robot = rr.load_urdf(text, mimic=True)
    P = robot.params.replace(damping=robot.params.damping + 0.1)
    q, qd, tau = (jnp.asarray(x[0]) for x in random_states(robot, 1, seed=4))

    def fd(method):
        return lambda q, qd, tau, P=P: rr.recursive_forward_dynamics(
            robot, P, q, qd, tau, method=method
        )

    # the routes that compute the same thing share one program each (XLA compiles the
    # common part once)
    auto, unrolled = jax.jit(lambda *x: (fd("auto")(*x), fd("unrolled")(*x)))(q, qd, tau)
    assert jnp.array_equal(auto, unrolled)
    # both derivatives are exact, so agreement alone cannot tell them apart: the value
    # has no loop in its program, the derivative has the loops' scans
    assert "scan" not in str(jax.make_jaxpr(fd("auto"))(q, qd, tau))
    assert "scan" in str(jax.make_jaxpr(jax.jacfwd(fd("auto")))(q, qd, tau))
    assert "scan" in str(jax.make_jaxpr(jax.grad(lambda q: fd("auto")(q, qd, tau)[0]))(q))

    def jacobians(*x):
        return (
            jax.jacfwd(fd("auto"), argnums=(0, 1, 2))(*x),
            jax.jacfwd(fd("looped"), argnums=(0, 1, 2))(*x),
            jax.jacrev(fd("auto"), argnums=(0, 1, 2))(*x),
        )

    J_auto, J_loop, J_rev = jax.jit(jacobians)(q, qd, tau)
    eps = 1e-6
    value = jax.jit(fd("unrolled"))
    for k, (a, lo, r) in enumerate(zip(J_auto, J_loop, J_rev, strict=True)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(lo), rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(r), np.asarray(a), rtol=0, atol=1e-10)
        x = [q, qd, tau]
        cols = []
        for i in range(x[k].shape[0]):
            xp, xm = list(x), list(x)
            xp[k] = x[k].at[i].add(eps)
            xm[k] = x[k].at[i].add(-eps)
            cols.append((value(*xp) - value(*xm)) / (2 * eps))
        scale = max(1.0, float(jnp.abs(a).max()))
        np.testing.assert_allclose(np.asarray(a), np.stack(cols, 1), rtol=0, atol=1e-7 * scale)

    # inertial parameters: reverse mode through the custom derivative
    def loss(method):
        return jax.grad(lambda m: jnp.sum(fd(method)(q, qd, tau, P.replace(mass=m)) ** 2))

    g, g_loop = jax.jit(lambda m: (loss("auto")(m), loss("looped")(m)))(P.mass)
    np.testing.assert_allclose(np.asarray(g), np.asarray(g_loop), rtol=1e-9, atol=1e-12)
