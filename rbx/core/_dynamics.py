"""Equations of motion derived from a System's energies by autodiff.

For a Lagrangian L(q, q̇) = T(q, q̇) − V(q) with T = ½ q̇ᵀ M(q) q̇:

    M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + Q_nc(q, q̇)

Every function here takes one example (``q``, ``qd`` of shape ``(n,)``);
batch with ``jax.vmap``. All are differentiable in ``params`` and the state
and keep the input dtype.

**On a manifold** (a :class:`~rbx.core.ConfigurationSpace`, a floating base) q has
n_q entries and the velocity v = ``qd`` has n_v; the equations are written in v,
M(q) v̇ + h(q, v) = τ + Q_nc, all of size n_v. They are the Euler–Lagrange equations
in the chart δ ↦ q ⊕ δ at δ = 0, where the chart velocity δ̇ and the velocity agree:
with v = J_r(δ) δ̇ (J_r(0) = 𝟙),

    T̃(δ, δ̇) = T(q ⊕ δ, J_r(δ) δ̇),   Ṽ(δ) = V(q ⊕ δ),
    M = ∂²T̃/∂δ̇²,   h = (∂²T̃/∂δ̇∂δ) δ̇ − ∂T̃/∂δ + ∂Ṽ/∂δ,   δ̈ = v̇ + ∂_δ(J_r⁻¹ v)[δ̇]

at δ = 0 (C in Christoffel form from ∂M̃/∂δ, M̃ = J_rᵀ M(q ⊕ δ) J_r). Only the first
derivatives of the chart enter, so these are exact, and J_r is taken as 2𝟙 − J_r⁻¹
(equal to first order, J_r⁻¹ from ``chart_rate``: no inverse is formed). The chart is a
Lie group's exponential one (J_r(δ) = 𝟙 − ½ ad_δ + O(δ²)), so J̇_r v = 0 and
:func:`coriolis_matrix` returns C = C̃ − M J̇_r: the same C v, with Ṁ − 2C skew for
Ṁ = dM(q(t))/dt.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._compiled import eager_jit
from ._linalg import _UNROLL_MAX, cholesky_solve, ldl_solve_scalars
from ._system import System
from ._types import Array, PyTree


@eager_jit
def kinetic_energy(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Kinetic energy T(q, q̇) [J]. ``q``, ``qd``: shape ``(n,)``."""
    return system.kinetic_energy(params, q, qd)


@eager_jit
def potential_energy(system: System, params: PyTree, q: Array) -> Array:
    """Potential energy V(q) [J]. ``q``: shape ``(n,)``."""
    return system.potential_energy(params, q)


@eager_jit
def total_energy(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Mechanical energy E = T(q, q̇) + V(q) [J]."""
    return system.kinetic_energy(params, q, qd) + system.potential_energy(params, q)


@eager_jit
def generalized_force(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Non-conservative generalized force Q_nc(q, q̇), shape ``(n,)`` (zero if none)."""
    if system.generalized_force is None:
        return jnp.zeros_like(qd)
    return jnp.asarray(system.generalized_force(params, q, qd), dtype=qd.dtype).reshape(qd.shape)


# Entry by entry (one scalar directional derivative per entry of M and h, then the
# unrolled L D Lᵀ) XLA fuses into one loop kernel under vmap; that pays while the
# kinetic energy is a small expression. Beyond, the n² + 3n passes through T cost more
# than the vector forms (one forward-over-reverse pass for M, one Jacobian-vector
# product of the momentum for h and τ), which compile and run faster. Measured by
# benchmarks/lagrangian_paths.py (docs/engine.md): the 2R arm's T, 55 equations, is
# 14× faster entry by entry; the double pendulum's URDF, 149, and the UR5, 337, are
# faster in vector form and compile in a fraction of the time.
_ENTRYWISE_MAX_EQUATIONS = 100


def _entrywise(system: System, params: PyTree, q: Array) -> bool:
    """True for the entry-by-entry derivation: n ≤ 6 and a kinetic energy of at most
    ``_ENTRYWISE_MAX_EQUATIONS`` top-level equations (traced on shapes only)."""
    if q.shape[-1] > _UNROLL_MAX:
        return False
    spec = lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x))
    jaxpr = jax.make_jaxpr(system.kinetic_energy)(*jax.tree.map(spec, (params, q, q)))
    return len(jaxpr.eqns) <= _ENTRYWISE_MAX_EQUATIONS


def _varying_axes(x: Array) -> frozenset:
    """The ``shard_map`` mesh axes that ``x`` varies along (empty outside shard_map)."""
    typeof = getattr(jax, "typeof", None)
    if typeof is None:  # a JAX without varying-axis types
        return frozenset()
    aval = typeof(x)
    mat = getattr(aval, "manual_axis_type", None)  # newer JAX; older: aval.vma
    return frozenset(mat.varying if mat is not None else getattr(aval, "vma", ()))


def _vary_like(x: Array, ref: Array) -> Array:
    """``x`` marked as varying along the ``shard_map`` axes that ``ref`` varies along
    (``jvp`` there needs primal and tangent alike); ``x`` itself outside shard_map, so
    the constant basis vectors stay constants that XLA folds."""
    axes = tuple(sorted(_varying_axes(ref) - _varying_axes(x)))
    if not axes:
        return x
    if hasattr(jax.lax, "pcast"):
        return jax.lax.pcast(x, axes, to="varying")
    return jax.lax.pvary(x, axes)


def _chart(system: System, params: PyTree, q: Array):
    """The energies and force of ``system`` in the chart δ ↦ q ⊕ δ (module docstring):
    ``(T̃(δ, δ̇), Ṽ(δ), Q̃(δ, δ̇), J_r(δ))``, with Q̃ = J_rᵀ Q_nc."""
    space = system.configuration_space

    def velocity(delta, rate):  # J_r(δ) δ̇ = 2 δ̇ − J_r(δ)⁻¹ δ̇ + O(δ²): exact to first order
        return 2.0 * rate - space.chart_rate(delta, rate)

    def jacobian(delta):
        n = delta.shape[0]
        return jax.vmap(lambda e: velocity(delta, e), out_axes=1)(jnp.eye(n, dtype=delta.dtype))

    def T(d, dd):
        return system.kinetic_energy(params, space.integrate(q, d), velocity(d, dd))

    def V(d):
        return system.potential_energy(params, space.integrate(q, d))

    def Q(d, dd):
        if system.generalized_force is None:
            return jnp.zeros_like(dd)
        J = jacobian(d)
        return J.T @ system.generalized_force(params, space.integrate(q, d), J @ dd)

    return T, V, Q, jacobian


def _chart_momentum_rate(system, params, q, v, vdot):
    """M v̇ + C v + G on a manifold: the Euler–Lagrange left side in the chart at δ = 0,
    with δ̇ = v and δ̈ = v̇ + ∂_δ(J_r⁻¹ v)[v] (module docstring)."""
    T, V, _, _ = _chart(system, params, q)
    space = system.configuration_space
    zero = jnp.zeros_like(v)
    _, dd_rate = jax.jvp(lambda d: space.chart_rate(d, v), (zero,), (v,))
    ddd = vdot + dd_rate

    def p(d, dd):
        return jax.grad(T, argnums=1)(d, dd)

    _, dp = jax.jvp(p, (zero, v), (v, ddd))
    return dp - jax.grad(T, argnums=0)(zero, v) + jax.grad(V)(zero)


def _mass_entries(system: System, params: PyTree, q: Array) -> list[list[Array]]:
    """M_ij = ∂²T/∂q̇_i∂q̇_j at q̇ = 0 as nested lists of scalars (forward-over-forward).

    One second-order directional derivative per entry of the upper triangle;
    under ``vmap`` these stay scalar-shaped and XLA fuses them into one loop.
    """
    n = q.shape[-1]
    T = system.kinetic_energy
    zero = _vary_like(jnp.zeros_like(q), q)
    eye = _vary_like(jnp.eye(n, dtype=q.dtype), q)
    M = [[None] * n for _ in range(n)]
    for i in range(n):

        def dT_i(v, i=i):
            return jax.jvp(lambda u: T(params, q, u), (v,), (eye[i],))[1]

        for j in range(i, n):
            M[i][j] = M[j][i] = jax.jvp(dT_i, (zero,), (eye[j],))[1]
    return M


def _bias_entries(system: System, params: PyTree, q: Array, qd: Array) -> list[Array]:
    """h_i = (∂²T/∂q̇_i∂q) q̇ − ∂T/∂q_i + ∂V/∂q_i as a list of scalars (forward mode)."""
    n = q.shape[-1]
    T, V = system.kinetic_energy, system.potential_energy
    eye_q = _vary_like(jnp.eye(n, dtype=q.dtype), q)
    eye_v = _vary_like(jnp.eye(n, dtype=qd.dtype), qd)
    qd_q = qd.astype(q.dtype)
    h = []
    for i in range(n):

        def p_i(q_, i=i):  # generalized momentum p_i = ∂T/∂q̇_i
            return jax.jvp(lambda v: T(params, q_, v), (qd,), (eye_v[i],))[1]

        dp = jax.jvp(p_i, (q,), (qd_q,))[1]
        dT = jax.jvp(lambda q_: T(params, q_, qd), (q,), (eye_q[i],))[1]
        dV = jax.jvp(lambda q_: V(params, q_), (q,), (eye_q[i],))[1]
        h.append(dp - dT + dV)
    return h


def _momentum_rate(system: System, params: PyTree, q: Array, qd: Array, qdd: Array) -> Array:
    """d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q = M q̈ + C q̇ + G, shape ``(n,)``: one
    Jacobian-vector product of the momentum p(q, q̇) = ∂T/∂q̇ along (q̇, q̈)."""
    T = system.kinetic_energy
    qd_q = qd.astype(q.dtype)

    def p(q_, v):
        return jax.grad(T, argnums=2)(params, q_, v)

    _, dp = jax.jvp(p, (q, qd), (qd_q, qdd))
    dT_dq = jax.grad(T, argnums=1)(params, q, qd)
    return dp - dT_dq + gravity_vector(system, params, q)


@eager_jit
def mass_matrix(system: System, params: PyTree, q: Array) -> Array:
    """Mass (inertia) matrix M(q) = ∂²T/∂q̇², shape ``(n, n)`` [kg·m² for revolute joints].

    T is quadratic in q̇, so the Hessian is taken at q̇ = 0 (``jax.hessian``: forward
    over reverse; entry by entry, forward over forward, for a small system: see
    ``_entrywise``). A system with a ``mass_matrix`` route (``System.mass_matrix``, e.g.
    a robot's composite-rigid-body algorithm) uses it.
    """
    if system.mass_matrix is not None:
        return jnp.asarray(system.mass_matrix(params, q), dtype=q.dtype)
    if system.configuration_space is None and _entrywise(system, params, q):
        return jnp.stack([jnp.stack(row) for row in _mass_entries(system, params, q)])
    qd0 = jnp.zeros(system.n_v, q.dtype)
    return jax.hessian(system.kinetic_energy, argnums=2)(params, q, qd0)


@eager_jit
def coriolis_matrix(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Coriolis/centrifugal matrix in Christoffel form, shape ``(n, n)``.

        C_ij = Σ_k Γ_ijk q̇_k,   Γ_ijk = ½ (∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i)

    With this choice Ṁ − 2C is skew-symmetric and C q̇ equals the velocity part
    of :func:`bias_force`. On a manifold, shape ``(n_v, n_v)``, from the chart (module
    docstring), with the same two properties in the velocity coordinates.
    """
    space = system.configuration_space
    if space is None:
        dM = jax.jacfwd(mass_matrix, argnums=2)(system, params, q)  # dM[i, j, k] = ∂M_ij/∂q_k
    else:  # ∂M̃/∂δ in the chart at δ = 0, M̃(δ) = J_rᵀ M(q ⊕ δ) J_r
        _, _, _, jacobian = _chart(system, params, q)

        def chart_mass(d):
            J = jacobian(d)
            return J.T @ mass_matrix(system, params, space.integrate(q, d)) @ J

        zero = jnp.zeros(system.n_v, q.dtype)
        dM = jax.jacfwd(chart_mass)(zero)
    C = 0.5 * (
        jnp.einsum("ijk,k->ij", dM, qd)
        + jnp.einsum("ikj,k->ij", dM, qd)
        - jnp.einsum("jki,k->ij", dM, qd)
    )
    if space is None:
        return C
    # C̃ − M J̇_r (J̇_r = ∂J_r/∂δ[v]): the same C v (J̇_r v = −½ ad_v v = 0 on a group)
    # with Ṁ − 2C skew for Ṁ = dM(q(t))/dt, the derivative in the velocity coordinates
    J_dot = jax.jvp(jacobian, (zero,), (qd.astype(q.dtype),))[1]
    return C - mass_matrix(system, params, q) @ J_dot


@eager_jit
def gravity_vector(system: System, params: PyTree, q: Array) -> Array:
    """Gravity (potential) force G(q) = ∂V/∂q, shape ``(n,)`` [N·m or N] (on a manifold,
    ∂V(q ⊕ δ)/∂δ at δ = 0, shape ``(n_v,)``)."""
    if system.configuration_space is not None:
        _, V, _, _ = _chart(system, params, q)
        return jax.grad(V)(jnp.zeros(system.n_v, q.dtype))
    return jax.grad(system.potential_energy, argnums=1)(params, q)


@eager_jit
def bias_force(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Bias force h = C(q, q̇) q̇ + G(q), shape ``(n,)``, without building C.

        h = (∂²T/∂q̇∂q) q̇ − ∂T/∂q + ∂V/∂q

    (one Jacobian-vector product of the momentum ∂T/∂q̇ along q̇). A system with a
    ``bias_force`` route (``System.bias_force``) uses it.
    """
    if system.bias_force is not None:
        return jnp.asarray(system.bias_force(params, q, qd), dtype=qd.dtype)
    if system.configuration_space is not None:
        return _chart_momentum_rate(system, params, q, qd, jnp.zeros_like(qd))
    if _entrywise(system, params, q):
        return jnp.stack(_bias_entries(system, params, q, qd))
    return _momentum_rate(system, params, q, qd, jnp.zeros_like(qd))


@eager_jit
def forward_dynamics(system: System, params: PyTree, q: Array, qd: Array, tau: Array) -> Array:
    """Joint accelerations q̈ from M q̈ = τ + Q_nc − C q̇ − G, shape ``(n,)``.

    M (:func:`mass_matrix`) and the bias C q̇ + G (:func:`bias_force`) from the
    energies, then M q̈ = rhs solved by Cholesky (square-root-free L D Lᵀ, unrolled,
    for n ≤ 6; LAPACK beyond); no inverse is formed. A system that carries its own exact route
    (``System.forward_dynamics``, e.g. a robot's recursive algorithm) uses it.

    Args:
        q, qd: state, shape ``(n,)``.
        tau: applied generalized force, shape ``(n,)`` (a scalar broadcasts).
    """
    tau = jnp.broadcast_to(jnp.asarray(tau, dtype=qd.dtype), qd.shape)
    if system.forward_dynamics is not None:
        return system.forward_dynamics(params, q, qd, tau).astype(qd.dtype)
    Q = generalized_force(system, params, q, qd)
    if system.configuration_space is None and _entrywise(system, params, q):
        M = _mass_entries(system, params, q)
        h = _bias_entries(system, params, q, qd)
        rhs = [tau[i] + Q[i] - h[i] for i in range(q.shape[-1])]
        return jnp.stack(ldl_solve_scalars(M, rhs)).astype(qd.dtype)
    rhs = tau + Q - bias_force(system, params, q, qd)
    return cholesky_solve(mass_matrix(system, params, q), rhs).astype(qd.dtype)


@eager_jit
def inverse_dynamics(system: System, params: PyTree, q: Array, qd: Array, qdd: Array) -> Array:
    """Generalized force τ = M q̈ + C q̇ + G − Q_nc that produces ``qdd``, shape ``(n,)``.

        τ = d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q − Q_nc

    with d/dt ∂T/∂q̇ one Jacobian-vector product of the momentum along (q̇, q̈): M is
    never formed. A system with an ``inverse_dynamics`` route uses it; one with a
    ``mass_matrix`` or ``bias_force`` route gets M q̈ + h from them.
    """
    if system.inverse_dynamics is not None:
        return system.inverse_dynamics(params, q, qd, qdd).astype(qd.dtype)
    Q = generalized_force(system, params, q, qd)
    routes = system.mass_matrix is not None or system.bias_force is not None
    if system.configuration_space is not None and not routes:
        tau = _chart_momentum_rate(system, params, q, qd, qdd.astype(qd.dtype))
    elif system.configuration_space is None and _entrywise(system, params, q):
        n = q.shape[-1]
        M = _mass_entries(system, params, q)
        h = _bias_entries(system, params, q, qd)
        tau = jnp.stack([sum(M[i][j] * qdd[j] for j in range(n)) + h[i] for i in range(n)])
    elif routes:  # their routes
        tau = mass_matrix(system, params, q) @ qdd + bias_force(system, params, q, qd)
    else:
        tau = _momentum_rate(system, params, q, qd, qdd.astype(qd.dtype))
    return (tau - Q).astype(qd.dtype)
