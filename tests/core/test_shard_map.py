"""The engine's equations of motion inside ``jax.shard_map`` equal the unsharded ones.

shard_map checks that the primal and tangent of every ``jvp`` vary along the same mesh
axes; both derivations (entry by entry for the pendulum and the 2R arm, vector form for
the double pendulum's URDF energies) must pass that check, on a one-device mesh as on many.
"""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.sharding import Mesh, PartitionSpec

import rbx
import rbx.robots as rr
from rbx.systems import pendulum, planar_2r

DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "robots"


def _systems():
    yield "pendulum", pendulum.system, pendulum.Params()
    yield "planar_2r", planar_2r.system, planar_2r.Params()
    robot = rr.load_urdf(DATA / "double_pendulum" / "double_pendulum_simple.urdf")
    yield "double_pendulum_energies", robot.system.without_shortcuts(), robot.params


FUNCTIONS = {
    "mass_matrix": lambda s, p, q, qd, a: rbx.mass_matrix(s, p, q),
    "bias_force": lambda s, p, q, qd, a: rbx.bias_force(s, p, q, qd),
    "forward_dynamics": lambda s, p, q, qd, a: rbx.forward_dynamics(s, p, q, qd, a),
    "inverse_dynamics": lambda s, p, q, qd, a: rbx.inverse_dynamics(s, p, q, qd, a),
}


CASES = list(_systems())


@pytest.mark.parametrize(("name", "system", "params"), CASES, ids=[c[0] for c in CASES])
def test_equations_of_motion_inside_shard_map(name, system, params):
    devices = jax.devices()
    mesh = Mesh(np.array(devices), ("b",))
    spec = PartitionSpec("b")
    rng = np.random.default_rng(0)
    X = [jnp.asarray(rng.standard_normal((4 * len(devices), system.n_q))) for _ in range(3)]
    for fname, fn in FUNCTIONS.items():
        one = lambda q, qd, a, fn=fn: fn(system, params, q, qd, a)
        sharded = jax.jit(
            jax.shard_map(
                lambda *a, one=one: jax.vmap(one)(*a), mesh=mesh, in_specs=spec, out_specs=spec
            )
        )
        got, want = sharded(*X), jax.jit(jax.vmap(one))(*X)
        scale = max(1.0, float(jnp.abs(want).max()))
        assert float(jnp.abs(got - want).max()) <= 1e-12 * scale, (name, fname)
