"""Gradient-based identification of physical parameters from measured data.

The model is any :class:`~rbx.System` plus a *parameterisation*: a function
θ ↦ params from a flat vector θ (physical units) to the system's params
pytree (see :class:`Parameterization`). Two estimators:

**Equation error** (inverse dynamics). With q, q̇, q̈ from a differentiating
filter (:func:`rbx.identification.differentiate`),

    r_k = τ_k − τ̂(q_k, q̇_k, q̈_k; θ),   τ̂ = M(q) q̈ + C(q, q̇) q̇ + G(q) − Q_nc(q, q̇)

is minimised over θ. When τ̂ is linear in θ, τ̂ = Y(q, q̇, q̈) θ + τ̂₀ with the
regressor Y = ∂τ̂/∂θ (``jax.jacfwd``), and :func:`linear_least_squares`
gives the closed-form cross-check.

**Output error with multiple shooting.** The recording is cut into windows
of K sample intervals; in each the model is simulated from the measured
state (q, q̇)(t_s) under the measured torque held constant between samples
(zero-order hold, the sample intervals t_{k+1} − t_k may differ), and

    r = q_meas(t_k) − q_sim(t_k; θ)   (optionally also w (q̇_meas − q̇_sim))

is minimised by gradients through the integrator. Restarting each window at
a measured state keeps an unstable stretch (near the upright) from blowing
up the fit. Optionally the windows' initial states are estimated too
(``estimate_initial_states``), which removes the bias of noisy initial
states.

**Physical constraints** by reparameterisation: the optimiser works on z
with θ_i = s_i softplus(z_i) for positive entries (inertia, first moment,
damping, friction) and θ_i = s_i z_i otherwise (s_i a scale).

**Smooth Coulomb friction.** Gradient-based fits need σ(q̇) differentiable:
the systems' ``coulomb_velocity_scale`` v_s > 0 gives F_c tanh(q̇/v_s), which
reaches 0.96 F_c at q̇ = 2 v_s (F_c is then the kinetic friction level).

**Uncertainty** (Gauss–Newton approximation of the Fisher information): with
J = ∂r/∂θ at the optimum, N residuals and p parameters,

    σ̂² = ‖r‖² / (N − p),   Cov(θ̂) ≈ σ̂² (JᵀJ)⁻¹,   se_i = √Cov_ii,
    95 % interval θ̂_i ± 1.96 se_i,   Corr_ij = Cov_ij / (se_i se_j).

This assumes independent residuals of equal variance; equation-error
residuals of filtered data are correlated over the filter window, so their
intervals are optimistic (use output error with estimated initial states for
calibrated intervals). **Identifiability**: the singular values of the
column-normalised Jacobian J diag(|θ̂|) (relative sensitivities); a
near-zero one marks a combination of parameters that the data cannot
separate, given by the matching right singular vector (e.g. a pendulum
parameterised by m and l separately: only m·l enters the dynamics).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..core._dynamics import forward_dynamics, inverse_dynamics
from ..core._system import System
from ..core._types import Array, PyTree, State
from ..sim._integrators import INTEGRATORS
from ._data import DataError, Recording
from ._filters import savgol_filter

# ------------------------------------------------------------ parameterisation


@dataclasses.dataclass(frozen=True, eq=False)
class Parameterization:
    """A flat parameter vector θ (physical units) and its map to a system's params.

    Attributes:
        names: one name per entry of θ.
        to_params: ``to_params(theta) -> params``, θ of shape ``(p,)``; must be
            traceable (used under ``jit``/``grad``).
        initial: initial guess θ₀, length p (also the default scale).
        positive: which entries are constrained > 0 (softplus).
        scale: typical magnitudes s_i (default |θ₀|, 1 where θ₀ = 0).
    """

    names: tuple[str, ...]
    to_params: Callable[[Array], PyTree]
    initial: tuple[float, ...]
    positive: tuple[bool, ...] = ()
    scale: tuple[float, ...] = ()

    def __post_init__(self):
        p = len(self.names)
        if len(self.initial) != p:
            raise ValueError(f"initial has {len(self.initial)} values for {p} names")
        positive = tuple(self.positive) or (False,) * p
        if len(positive) != p:
            raise ValueError(f"positive has {len(positive)} flags for {p} names")
        scale = tuple(self.scale) or tuple(abs(v) if v != 0 else 1.0 for v in self.initial)
        if len(scale) != p or any(not s > 0 for s in scale):
            raise ValueError(f"scale must be {p} positive numbers, got {scale}")
        for n, v, pos in zip(self.names, self.initial, positive, strict=False):
            if pos and not v > 0:
                raise ValueError(f"initial value of positive parameter {n} must be > 0, got {v}")
        object.__setattr__(self, "positive", positive)
        object.__setattr__(self, "scale", scale)

    @property
    def size(self) -> int:
        return len(self.names)

    def theta0(self, dtype=None) -> Array:
        """θ₀ as an array."""
        return jnp.asarray(self.initial, dtype=dtype or jnp.result_type(float))

    def to_unconstrained(self, theta: Array) -> Array:
        """z with θ = s softplus(z) (positive entries) or θ = s z."""
        s = jnp.asarray(self.scale, theta.dtype)
        pos = np.asarray(self.positive)
        u = theta / s
        # softplus⁻¹(u) = u + log(−expm1(−u)), stable for u > 0
        inv = u + jnp.log(-jnp.expm1(-jnp.where(pos, jnp.maximum(u, 1e-12), 1.0)))
        return jnp.where(pos, inv, u)

    def from_unconstrained(self, z: Array) -> Array:
        """θ from z (inverse of :meth:`to_unconstrained`)."""
        s = jnp.asarray(self.scale, z.dtype)
        return s * jnp.where(np.asarray(self.positive), jax.nn.softplus(z), z)


def field_parameterization(
    base: PyTree,
    fields: tuple[str, ...],
    *,
    initial: tuple[float, ...] | None = None,
    positive: tuple[bool, ...] | None = None,
) -> Parameterization:
    """Identify named fields of a params dataclass; ``"damping[1]"`` picks one element.

    Args:
        base: params dataclass (with ``.replace``) holding every other value.
        fields: field names, ``name`` or ``name[i]`` for an array field.
        initial: θ₀ (default: the base values).
        positive: constraint flags (default: all positive).
    """
    specs = []
    for f in fields:
        name, idx = f, None
        if f.endswith("]") and "[" in f:
            name, rest = f[:-1].split("[", 1)
            idx = int(rest)
        if not hasattr(base, name):
            raise ValueError(f"{type(base).__name__} has no field {name!r}")
        specs.append((name, idx))

    def to_params(theta):
        changes: dict[str, Any] = {}
        for i, (name, idx) in enumerate(specs):
            if idx is None:
                changes[name] = theta[i]
            else:
                cur = changes.get(name, jnp.asarray(getattr(base, name), theta.dtype))
                changes[name] = cur.at[idx].set(theta[i])
        return base.replace(**changes)

    if initial is None:
        initial = tuple(
            float(getattr(base, n) if i is None else np.asarray(getattr(base, n))[i])
            for n, i in specs
        )
    positive = positive if positive is not None else (True,) * len(fields)
    return Parameterization(tuple(fields), to_params, tuple(initial), tuple(positive))


# ----------------------------------------------------------------- uncertainty


class Estimate(NamedTuple):
    """A parameter estimate with its Gauss–Newton uncertainty (a pytree of arrays).

    Attributes:
        theta: θ̂, shape ``(p,)``.
        std_error: standard errors √diag Cov, shape ``(p,)``.
        covariance: σ̂² (JᵀJ)⁺, shape ``(p, p)``.
        correlation: Cov_ij / (se_i se_j), shape ``(p, p)``.
        sigma2: residual variance σ̂² = ‖r‖²/(N − p').
        cost: mean squared residual ‖r‖²/N.
        singular_values: of J diag(|θ̂|), descending, shape ``(p,)``.
        singular_vectors: matching right singular vectors as rows, ``(p, p)``.
        n_residuals: N.
    """

    theta: Array
    std_error: Array
    covariance: Array
    correlation: Array
    sigma2: Array
    cost: Array
    singular_values: Array
    singular_vectors: Array
    n_residuals: Array


def gauss_newton_uncertainty(
    r: Array, J: Array, theta: Array, *, n_residuals=None, n_extra=None
) -> Estimate:
    """Gauss–Newton uncertainty from residuals ``r`` (N,) and Jacobian ``J`` (N, p + e).

    The first p columns of J belong to θ; trailing columns are nuisance
    parameters (estimated window initial states), marginalised by taking the
    θ block of the full covariance. A rank-deficient JᵀJ uses the
    pseudo-inverse (the unidentifiable directions show up as near-zero
    singular values).

    Args:
        n_residuals: the number of real residuals N (default ``len(r)``;
            smaller when zero-weight padding rows are included).
        n_extra: the number of real nuisance parameters (default ``J.shape[1] − p``).
    """
    p = theta.shape[0]
    N = r.shape[0] if n_residuals is None else n_residuals
    P = J.shape[1] if n_extra is None else p + n_extra
    sigma2 = jnp.sum(r**2) / jnp.maximum(N - P, 1)
    H = J.T @ J
    d = jnp.sqrt(jnp.maximum(jnp.diag(H), jnp.finfo(H.dtype).tiny))
    Hn = H / d[:, None] / d[None, :]
    cov_full = sigma2 * jnp.linalg.pinv(Hn, hermitian=True) / d[:, None] / d[None, :]
    cov = cov_full[:p, :p]
    se = jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0))
    corr = cov / jnp.maximum(se[:, None] * se[None, :], jnp.finfo(H.dtype).tiny)
    Jt = J[:, :p] * jnp.where(theta != 0, jnp.abs(theta), 1.0)[None, :]
    _, s, vt = jnp.linalg.svd(Jt, full_matrices=False)
    return Estimate(
        theta=theta,
        std_error=se,
        covariance=cov,
        correlation=corr,
        sigma2=sigma2,
        cost=jnp.sum(r**2) / N,
        singular_values=s,
        singular_vectors=vt,
        n_residuals=jnp.asarray(N),
    )


def confidence_interval(est: Estimate, level: float = 0.95):
    """Normal-approximation interval θ̂ ± z se, z = Φ⁻¹((1 + level)/2) (1.96 for 95 %)."""
    z = jax.scipy.special.ndtri(0.5 * (1.0 + level))
    z = jnp.asarray(z, est.theta.dtype)
    return est.theta - z * est.std_error, est.theta + z * est.std_error


def identifiable_combinations(est: Estimate, names, *, rtol: float = 1e-6) -> list[dict]:
    """Parameter combinations the data do not determine: relative singular value < rtol.

    Returns one dict per such direction: ``{"singular_value", "relative",
    "combination": {name: weight}}`` (weights of the unit right singular
    vector in relative units δθ_i/|θ_i|).
    """
    s = np.asarray(est.singular_values)
    vt = np.asarray(est.singular_vectors)
    out = []
    for i, si in enumerate(s):
        rel = si / s[0] if s[0] > 0 else 0.0
        if rel < rtol:
            out.append(
                dict(
                    singular_value=float(si),
                    relative=float(rel),
                    combination={n: float(w) for n, w in zip(names, vt[i], strict=False)},
                )
            )
    return out


# ----------------------------------------------------------- the minimisers


def _minimise(residual, z0, *, method: str, steps: int, learning_rate: float):
    """Minimise ½‖residual(z)‖²/N with a fixed number of iterations (jit/vmap-safe)."""

    def loss(z):
        r = residual(z)
        return 0.5 * jnp.mean(r**2)

    if method == "gauss_newton":
        # Levenberg–Marquardt with Marquardt's diagonal scaling.
        def body(carry, _):
            z, lam, f = carry
            r = residual(z)
            J = jax.jacfwd(residual)(z)
            H = J.T @ J
            g = J.T @ r
            D = jnp.diag(jnp.diag(H)) + 1e-12 * jnp.eye(z.shape[0], dtype=z.dtype)
            dz = -jnp.linalg.solve(H + lam * D, g)
            z_new = z + dz
            f_new = loss(z_new)
            ok = jnp.isfinite(f_new) & (f_new < f)
            z = jnp.where(ok, z_new, z)
            f = jnp.where(ok, f_new, f)
            lam = jnp.clip(jnp.where(ok, lam / 3.0, lam * 4.0), 1e-10, 1e10)
            return (z, lam, f), f

        f0 = loss(z0)
        (z, _, _), hist = jax.lax.scan(
            body, (z0, jnp.asarray(1e-3, z0.dtype), f0), None, length=steps
        )
        return z, hist

    if method == "lbfgs":
        opt = optax.lbfgs(learning_rate=None if learning_rate <= 0 else learning_rate)
        value_and_grad = optax.value_and_grad_from_state(loss)
    elif method == "adam":
        opt = optax.adam(learning_rate)
        value_and_grad = None
    else:
        raise ValueError(f"unknown method {method!r}; allowed: lbfgs, adam, gauss_newton")

    def step(carry, _):
        z, state, best_z, best_f = carry
        if value_and_grad is not None:
            f, g = value_and_grad(z, state=state)
            updates, state_new = opt.update(g, state, z, value=f, grad=g, value_fn=loss)
        else:
            f, g = jax.value_and_grad(loss)(z)
            updates, state_new = opt.update(g, state, z)
        z_new = optax.apply_updates(z, updates)
        finite = jnp.all(jnp.isfinite(z_new)) & jnp.isfinite(f)
        better = finite & (f < best_f)
        best_z = jnp.where(better, z, best_z)
        best_f = jnp.where(better, f, best_f)
        z_new = jnp.where(finite, z_new, best_z)
        state_new = jax.tree.map(lambda a, b: jnp.where(finite, a, b), state_new, state)
        return (z_new, state_new, best_z, best_f), f

    carry0 = (z0, opt.init(z0), z0, jnp.asarray(jnp.inf, z0.dtype))
    (z, _, best_z, best_f), hist = jax.lax.scan(step, carry0, None, length=steps)
    f_last = loss(z)
    z = jnp.where(f_last <= best_f, z, best_z)
    return z, hist


# --------------------------------------------------------------- equation error


class DerivativeData(NamedTuple):
    """q, q̇, q̈ and τ at the same instants, each of shape ``(T, n)``."""

    q: Array
    qd: Array
    qdd: Array
    tau: Array


def predicted_torque(system: System, param: Parameterization, theta, q, qd, qdd) -> Array:
    """τ̂_k = ID(q_k, q̇_k, q̈_k; θ) for every sample, shape ``(T, n)`` [N·m]."""
    params = param.to_params(theta)
    return jax.vmap(lambda a, b, c: inverse_dynamics(system, params, a, b, c))(q, qd, qdd)


def regressor(system: System, param: Parameterization, theta, q, qd, qdd) -> Array:
    """Y = ∂τ̂/∂θ by forward-mode autodiff, shape ``(T, n, p)``.

    For a model linear in θ, τ̂ = Y θ + τ̂(θ = 0) and Y does not depend on θ.
    """
    return jax.jacfwd(lambda th: predicted_torque(system, param, th, q, qd, qdd))(
        jnp.asarray(theta)
    )


def linear_least_squares(
    system: System, param: Parameterization, data: DerivativeData, *, theta=None
):
    """Closed-form least squares for a model linear in θ: θ = argmin ‖τ − Y θ − τ̂₀‖².

    Unconstrained (no positivity); solved by ``lstsq`` of the stacked
    regressor. Returns ``(theta, Y, nonlinearity)``, with ``nonlinearity`` the
    relative misfit ‖τ̂(2θ₀) − 2τ̂(θ₀) + τ̂(0)‖/‖τ̂(θ₀)‖ (≈ 0 when linear).
    """
    q, qd, qdd, tau = (jnp.asarray(getattr(data, k)) for k in DerivativeData._fields)
    th0 = param.theta0(q.dtype) if theta is None else jnp.asarray(theta, q.dtype)
    return _linear_least_squares(system, param, q, qd, qdd, tau, th0)


@functools.partial(jax.jit, static_argnames=("system", "param"))
def _linear_least_squares(system, param, q, qd, qdd, tau, th0):
    Y = regressor(system, param, th0, q, qd, qdd)
    t0 = predicted_torque(system, param, jnp.zeros_like(th0), q, qd, qdd)
    t1 = predicted_torque(system, param, th0, q, qd, qdd)
    t2 = predicted_torque(system, param, 2 * th0, q, qd, qdd)
    nonlin = jnp.linalg.norm(t2 - 2 * t1 + t0) / jnp.maximum(jnp.linalg.norm(t1), 1e-30)
    A = Y.reshape(-1, th0.shape[0])
    sol = jnp.linalg.lstsq(A, (tau - t0).reshape(-1))[0]
    return sol, Y, nonlin


def equation_error_solver(
    system: System,
    param: Parameterization,
    *,
    method: str = "lbfgs",
    steps: int = 200,
    learning_rate: float = 0.0,
):
    """A pure, jit/vmap-able ``solve(data, theta0) -> Estimate`` for the equation error.

    Args:
        system, param: the model.
        method: "lbfgs" (optax), "adam" (optax) or "gauss_newton"
            (Levenberg–Marquardt).
        steps: iterations.
        learning_rate: Adam's step, or L-BFGS's (0: its line search).
    """

    def solve(data: DerivativeData, theta0):
        def res_theta(theta):
            return (data.tau - predicted_torque(system, param, theta, *data[:3])).reshape(-1)

        z0 = param.to_unconstrained(theta0)
        z, _ = _minimise(
            lambda z: res_theta(param.from_unconstrained(z)),
            z0,
            method=method,
            steps=steps,
            learning_rate=learning_rate,
        )
        theta = param.from_unconstrained(z)
        return gauss_newton_uncertainty(res_theta(theta), jax.jacfwd(res_theta)(theta), theta)

    return solve


def fit_equation_error(
    system: System,
    param: Parameterization,
    data: DerivativeData,
    *,
    theta0=None,
    method: str = "lbfgs",
    steps: int = 200,
    learning_rate: float = 0.0,
) -> Estimate:
    """Minimise the inverse-dynamics residual τ − τ̂(q, q̇, q̈; θ) (see module docstring).

    Args:
        data: :class:`DerivativeData` (e.g. from :func:`rbx.identification.differentiate`).
        theta0: start (default ``param.initial``).
        method, steps, learning_rate: see :func:`equation_error_solver`.
    """
    data = DerivativeData(*(jnp.asarray(getattr(data, k)) for k in DerivativeData._fields))
    if data.q.ndim != 2 or data.q.shape[1] != system.n_q:
        raise DataError(f"data.q must have shape (T, {system.n_q}), got {data.q.shape}")
    if data.q.shape[0] * system.n_q <= param.size:
        raise DataError(
            f"{data.q.shape[0]} samples are too few to fit {param.size} parameters "
            "by equation error"
        )
    th0 = param.theta0(data.q.dtype) if theta0 is None else jnp.asarray(theta0, data.q.dtype)
    solve = _jitted(
        equation_error_solver,
        system,
        param,
        method=method,
        steps=steps,
        learning_rate=learning_rate,
    )
    return solve(data, th0)


# ---------------------------------------------------------------- output error


class Windows(NamedTuple):
    """Multiple-shooting windows cut from a recording (a pytree of arrays).

    Attributes:
        t: sample times, shape ``(W, K + 1)`` [s].
        q: measured positions, shape ``(W, K + 1, n)``.
        qd: velocities (measured or filtered), shape ``(W, K + 1, n)``.
        tau: torques, shape ``(W, K + 1, n)``; τ[:, k] acts on [t_k, t_{k+1}).
        weight: per-window weight, shape ``(W,)``; 0 drops a window (padding,
            trimmed outliers) without changing shapes (no recompilation).
    """

    t: Array
    q: Array
    qd: Array
    tau: Array
    weight: Array


def make_windows(
    rec: Recording,
    *,
    window: float,
    stride: float | None = None,
    velocity: str = "measured",
    filter_window: int = 11,
    filter_order: int = 3,
) -> Windows:
    """Cut a recording into shooting windows of K = round(window / median Δt) intervals.

    Args:
        rec: the recording.
        window: window length [s].
        stride: spacing of window starts [s] (default ``window``: contiguous).
        velocity: initial/compared velocities: "measured" (the recording's
            velocity column) or "filtered" (Savitzky–Golay derivative of q on
            the sample index; assumes near-uniform sampling).
        filter_window, filter_order: the SG filter for "filtered".

    Raises:
        DataError: fewer samples than one window, or no velocity column for
            ``velocity="measured"``.
    """
    if not window > 0:
        raise DataError(f"window must be > 0 s, got {window}")
    h = rec.median_dt
    K = max(1, int(round(window / h)))
    S = K if stride is None else max(1, int(round(stride / h)))
    T = rec.n_samples
    if T < K + 1:
        raise DataError(
            f"{rec.name}: {T} samples ({rec.duration:.3g} s) are too few for one shooting "
            f"window of {window} s ({K + 1} samples)"
        )
    if velocity == "measured":
        if rec.qd is None:
            raise DataError(f"{rec.name}: velocity='measured' but the recording has no velocity")
        qd = rec.qd
    elif velocity == "filtered":
        if T < filter_window:
            raise DataError(f"{rec.name}: {T} samples are too few for the filter window")
        qd = np.asarray(savgol_filter(rec.q, filter_window, filter_order, 1, dt=h))
    else:
        raise ValueError(f"velocity must be 'measured' or 'filtered', got {velocity!r}")
    starts = np.arange(0, T - K, S)
    idx = starts[:, None] + np.arange(K + 1)[None, :]
    return Windows(
        t=rec.t[idx], q=rec.q[idx], qd=qd[idx], tau=rec.tau[idx], weight=np.ones(len(starts))
    )


def simulate_zoh(
    system: System, params: PyTree, q0, qd0, t, tau, *, substeps: int = 1, method: str = "rk4"
):
    """Simulate from (q0, q̇0) at t[0] under τ held constant on each [t_k, t_{k+1}).

    Each interval (possibly of different length) is integrated by
    ``substeps`` steps of the chosen integrator.

    Args:
        q0, qd0: initial state, shape ``(n,)``.
        t: sample times, shape ``(K + 1,)`` [s].
        tau: torques, shape ``(K + 1, n)`` (the last row is unused).

    Returns:
        ``(q, qd)`` at the sample times, each ``(K + 1, n)`` (initial state first).
    """
    step = INTEGRATORS[method]
    dts = jnp.diff(t) / substeps

    def interval(state, inp):
        h, u = inp

        def accel(q, qd, _t):
            return forward_dynamics(system, params, q, qd, u)

        def sub(s, _):
            return step(accel, s, 0.0, h), None

        state, _ = jax.lax.scan(sub, state, None, length=substeps)
        return state, state

    _, (q, qd) = jax.lax.scan(interval, State(q0, qd0), (dts, tau[:-1]))
    return jnp.concatenate([q0[None], q], 0), jnp.concatenate([qd0[None], qd], 0)


@functools.partial(jax.jit, static_argnames=("system", "substeps", "method"))
def shooting_predictions(
    system: System, params: PyTree, windows: Windows, *, x0=None, substeps: int = 1, method="rk4"
):
    """Simulate every window from its measured (or given) initial state.

    Args:
        x0: optional initial states ``(q0, qd0)``, each ``(W, n)``.

    Returns:
        ``(q, qd)`` predictions, each of shape ``(W, K + 1, n)``.
    """
    q0, qd0 = (windows.q[:, 0], windows.qd[:, 0]) if x0 is None else x0
    sim = functools.partial(simulate_zoh, system, params, substeps=substeps, method=method)
    return jax.vmap(sim)(q0, qd0, windows.t, windows.tau)


@functools.partial(jax.jit, static_argnames=("system", "substeps", "method"))
def window_rmse(system, params, windows: Windows, *, substeps: int = 1, method="rk4"):
    """Position RMSE of each window's prediction from its measured state, shape ``(W,)`` [rad]."""
    q, _ = shooting_predictions(system, params, windows, substeps=substeps, method=method)
    return jnp.sqrt(jnp.mean((q[:, 1:] - windows.q[:, 1:]) ** 2, axis=(1, 2)))


def shooting_rmse(system, params, windows: Windows, *, substeps: int = 1, method="rk4"):
    """Position RMSE of the multiple-shooting predictions from measured states [rad].

    RMSE = √( Σ_w ω_w Σ_{k≥1} |q_meas − q_sim|² / (n K Σ_w ω_w) )   (ω the window weights)
    """
    e2 = window_rmse(system, params, windows, substeps=substeps, method=method) ** 2
    w = jnp.asarray(windows.weight, e2.dtype)
    return jnp.sqrt(jnp.sum(w * e2) / jnp.sum(w))


def output_error_solver(
    system: System,
    param: Parameterization,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    velocity_weight: float = 0.0,
    estimate_initial_states: bool = False,
    method: str = "lbfgs",
    steps: int = 100,
    learning_rate: float = 0.0,
):
    """A pure, jit/vmap-able ``solve(windows, theta0) -> Estimate`` for the output error.

    Residuals: q_meas − q_sim at every sample after each window's start
    (and, with ``estimate_initial_states``, at the start too), plus
    w (q̇_meas − q̇_sim) when ``velocity_weight`` w > 0 [rad, rad/s].

    Args:
        substeps: integrator steps per sample interval.
        integrator: one of :data:`rbx.sim.INTEGRATORS`.
        velocity_weight: w [s] (0: positions only).
        estimate_initial_states: also estimate each window's (q0, q̇0),
            initialised at the measured values (nuisance parameters,
            marginalised in the covariance).
        method, steps, learning_rate: see :func:`equation_error_solver`.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; allowed: {sorted(INTEGRATORS)}")

    def solve(windows: Windows, theta0):
        W, K1, n = windows.q.shape
        p = theta0.shape[0]
        first = 0 if estimate_initial_states else 1
        vscale = jnp.maximum(jnp.std(windows.qd), 1e-12)
        qscale = jnp.maximum(jnp.std(windows.q[:, 1:] - windows.q[:, :1]), 1e-12)

        def res(theta, dx):
            x0 = None
            if estimate_initial_states:
                dq, dqd = dx[: W * n].reshape(W, n), dx[W * n :].reshape(W, n)
                x0 = (windows.q[:, 0] + qscale * dq, windows.qd[:, 0] + vscale * dqd)
            q, qd = shooting_predictions(
                system, param.to_params(theta), windows, x0=x0, substeps=substeps, method=integrator
            )
            sw = jnp.sqrt(jnp.asarray(windows.weight, q.dtype))[:, None, None]
            r = (sw * (windows.q[:, first:] - q[:, first:])).reshape(-1)
            if velocity_weight > 0:
                rv = velocity_weight * sw * (windows.qd[:, first:] - qd[:, first:])
                r = jnp.concatenate([r, rv.reshape(-1)])
            return r

        n_extra = 2 * W * n if estimate_initial_states else 0

        def res_z(z):
            return res(param.from_unconstrained(z[:p]), z[p:])

        z0 = jnp.concatenate([param.to_unconstrained(theta0), jnp.zeros(n_extra, theta0.dtype)])
        z, _ = _minimise(res_z, z0, method=method, steps=steps, learning_rate=learning_rate)
        theta = param.from_unconstrained(z[:p])
        full = jnp.concatenate([theta, z[p:]])
        f = lambda v: res(v[:p], v[p:])
        per_window = (K1 - first) * n * (2 if velocity_weight > 0 else 1)
        n_res = jnp.sum(windows.weight > 0) * per_window
        active = jnp.sum(windows.weight > 0) * 2 * n if estimate_initial_states else 0
        return gauss_newton_uncertainty(
            f(full), jax.jacfwd(f)(full), theta, n_residuals=n_res, n_extra=active
        )

    return solve


def fit_output_error(
    system: System,
    param: Parameterization,
    windows: Windows,
    *,
    theta0=None,
    substeps: int = 1,
    integrator: str = "rk4",
    velocity_weight: float = 0.0,
    estimate_initial_states: bool = False,
    method: str = "lbfgs",
    steps: int = 100,
    learning_rate: float = 0.0,
) -> Estimate:
    """Multiple-shooting output-error fit (see :func:`output_error_solver`).

    Args:
        windows: from :func:`make_windows` (several recordings can be joined
            with :func:`concat_windows` if their K match).
        theta0: start (default ``param.initial``), e.g. the equation-error fit.
    """
    windows = Windows(*(jnp.asarray(x) for x in windows))
    W, K1, n = windows.q.shape
    if n != system.n_q:
        raise DataError(f"windows have {n} coordinates, {system.name} has {system.n_q}")
    if W * (K1 - 1) * n <= param.size:
        raise DataError(f"{W} window(s) of {K1} samples are too few for {param.size} parameters")
    th0 = param.theta0(windows.q.dtype) if theta0 is None else jnp.asarray(theta0, windows.q.dtype)
    solve = _jitted(
        output_error_solver,
        system,
        param,
        substeps=substeps,
        integrator=integrator,
        velocity_weight=velocity_weight,
        estimate_initial_states=estimate_initial_states,
        method=method,
        steps=steps,
        learning_rate=learning_rate,
    )
    return solve(windows, th0)


@functools.lru_cache(maxsize=32)
def _jitted_cached(factory, system, param, options):
    return jax.jit(factory(system, param, **dict(options)))


def _jitted(factory, system, param, **options):
    """``jax.jit(factory(system, param, **options))``, built once per static configuration.

    Repeated fits with the same model (cross-validation folds, seeds) then reuse
    one compiled solver instead of recompiling a fresh closure per call.
    """
    return _jitted_cached(factory, system, param, tuple(sorted(options.items())))


def concat_windows(*ws: Windows) -> Windows:
    """Join window sets of equal K along the window axis."""
    Ks = {w.q.shape[1] for w in ws}
    if len(Ks) != 1:
        raise DataError(f"cannot join windows of different lengths {sorted(Ks)}")
    return Windows(*(jnp.concatenate(parts, 0) for parts in zip(*ws, strict=False)))


def pad_windows(windows: Windows, n_windows: int) -> Windows:
    """Pad to ``n_windows`` windows with zero-weight copies (one compiled fit for all sizes)."""
    W = windows.q.shape[0]
    if n_windows < W:
        raise ValueError(f"cannot pad {W} windows down to {n_windows}")
    idx = np.concatenate([np.arange(W), np.zeros(n_windows - W, int)])
    padded = Windows(*(jnp.asarray(x)[idx] for x in windows))
    weight = jnp.concatenate([jnp.asarray(windows.weight), jnp.zeros(n_windows - W)])
    return padded._replace(weight=weight.astype(padded.q.dtype))


def trim_windows(
    system: System, params: PyTree, windows: Windows, *, factor: float, substeps=1, method="rk4"
):
    """Zero the weight of windows whose prediction RMSE exceeds ``factor`` × the median.

    A robust (trimmed) multiple-shooting step: a window whose prediction
    diverges (e.g. a fall from the upright decided by an unmeasured
    disturbance) says little about θ but dominates a least-squares fit.

    Returns:
        ``(windows, dropped)`` with the new weights and a boolean ``(W,)`` mask
        of the windows dropped now.
    """
    e = np.asarray(window_rmse(system, params, windows, substeps=substeps, method=method))
    w = np.asarray(windows.weight)
    med = np.median(e[w > 0])
    dropped = (w > 0) & (e > factor * med)
    new_w = np.where(dropped, 0.0, w).astype(np.asarray(windows.q).dtype)
    return windows._replace(weight=jnp.asarray(new_w)), dropped
