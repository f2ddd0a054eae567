"""The static description of a mechanical system: its energies and forces."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax

from ._configuration import ConfigurationSpace
from ._types import Array, PyTree


@dataclasses.dataclass(frozen=True)
class System:
    """A mechanical system given by its energies: L(q, q̇) = T(q, q̇) − V(q).

    The equations of motion

        d/dt ∂L/∂q̇ − ∂L/∂q = τ + Q_nc(q, q̇)

    are derived by autodiff from these callables (see :func:`rbx.mass_matrix`
    and friends); no term is written by hand.

    A ``System`` is static structure only: it is hashable and compares by the
    identity of its callables, so it can be closed over or passed as a static
    argument of ``jax.jit``. Every number lives in the ``params`` pytree that
    each callable receives first.

    Attributes:
        kinetic_energy: ``T(params, q, qd) -> scalar`` [J]; must be quadratic
            in ``qd`` (T = ½ q̇ᵀ M(q) q̇) for the derived M, C to be exact.
        potential_energy: ``V(params, q) -> scalar`` [J].
        n_q: number of generalized coordinates n.
        coordinate_names: names of the coordinates, length n.
        generalized_force: optional ``Q_nc(params, q, qd) -> (n,)``, the
            non-conservative generalized force (damping, friction) [N·m or N];
            ``None`` means zero.
        name: a short human-readable name.
        forward_dynamics: optional ``q̈(params, q, qd, tau) -> (n,)``, the same
            accelerations computed by another exact route (a recursive
            algorithm, say). When given, :func:`rbx.forward_dynamics` — and so
            every rollout, sweep and trajectory optimiser — calls it instead of
            solving the derived M q̈ = τ + Q_nc − C q̇ − G. The energies stay
            the definition: M, C and G are still derived from them, and the
            route must agree with them (a robot's recursive path is tested
            against its Lagrangian one).
        inverse_dynamics: optional ``τ(params, q, qd, qdd) -> (n,)`` returning
            M q̈ + C q̇ + G − Q_nc by another exact route, used by
            :func:`rbx.inverse_dynamics` likewise.
        mass_matrix: optional ``M(params, q) -> (n, n)`` by another exact route
            (a composite-rigid-body algorithm, say), used by :func:`rbx.mass_matrix`
            and so by :func:`rbx.coriolis_matrix` (whose Christoffel symbols
            differentiate M once instead of the energies three times).
        bias_force: optional ``h(params, q, qd) -> (n,)`` = C q̇ + G by another exact
            route (Newton–Euler at q̈ = 0, say), used by :func:`rbx.bias_force`.
            G stays derived from the potential energy.
        configuration_space: optional :class:`~rbx.core.ConfigurationSpace` when q lives
            on a manifold (a floating base): q has ``n_q`` entries, the velocity ``qd``
            (then v, the twist of the base and the joint rates), τ and every force have
            ``configuration_space.n_v``; M, C, G are in those velocity coordinates.
            ``None``: q ∈ ℝⁿ, q̇ its velocity.

    :meth:`without_shortcuts` drops the four optional routes: every term then
    comes from the energies alone.
    """

    kinetic_energy: Callable[[PyTree, Array, Array], Array]
    potential_energy: Callable[[PyTree, Array], Array]
    n_q: int
    coordinate_names: tuple[str, ...] = ()
    generalized_force: Callable[[PyTree, Array, Array], Array] | None = None
    name: str = "system"
    forward_dynamics: Callable[[PyTree, Array, Array, Array], Array] | None = None
    inverse_dynamics: Callable[[PyTree, Array, Array, Array], Array] | None = None
    mass_matrix: Callable[[PyTree, Array], Array] | None = None
    bias_force: Callable[[PyTree, Array, Array], Array] | None = None
    configuration_space: ConfigurationSpace | None = None

    @property
    def n_v(self) -> int:
        """Entries of a velocity (and of τ): ``n_q`` unless q lives on a manifold."""
        space = self.configuration_space
        return self.n_q if space is None else space.n_v

    def __post_init__(self):
        if not isinstance(self.n_q, int) or self.n_q < 1:
            raise ValueError(f"System.n_q must be a positive int, got {self.n_q!r}")
        names = tuple(self.coordinate_names) or tuple(f"q{i + 1}" for i in range(self.n_q))
        if len(names) != self.n_q:
            raise ValueError(
                f"System.coordinate_names has {len(names)} names for n_q={self.n_q} coordinates"
            )
        object.__setattr__(self, "coordinate_names", names)
        space = self.configuration_space
        if space is not None and space.n_q != self.n_q:
            raise ValueError(
                f"System.configuration_space has n_q={space.n_q}, the system n_q={self.n_q}"
            )

    def replace(self, **changes) -> System:
        """Return a copy with some fields replaced (e.g. an extra energy term)."""
        return dataclasses.replace(self, **changes)

    def without_shortcuts(self) -> System:
        """The same system with M, h, forward and inverse dynamics derived from the energies."""
        return self.replace(
            forward_dynamics=None, inverse_dynamics=None, mass_matrix=None, bias_force=None
        )


def param(
    default,
    *,
    ge=None,
    gt=None,
    le=None,
    lt=None,
    allow_inf: bool = False,
    doc: str = "",
):
    """A field of a params dataclass with its allowed range and meaning.

    The metadata is the single source of truth for a parameter: configs
    (``[system.params]`` tables read by :mod:`rbx.run`) validate against it,
    with errors naming the key, the value and the bound; the engine does not
    check it (values may be traced). Numbers must be finite unless
    ``allow_inf`` (for limits, where inf means "no limit")::

        @rbx.params_dataclass
        class Params:
            mass: float = rbx.core.param(1.0, gt=0, doc="m [kg]")

    Args:
        default: the default value (a list becomes a tuple).
        ge, gt, le, lt: numeric bounds, applied elementwise to tuples.
        allow_inf: accept ±inf.
        doc: one line with the symbol and units.
    """
    if isinstance(default, list):
        default = tuple(default)
    meta = dict(ge=ge, gt=gt, le=le, lt=lt, allow_inf=allow_inf, doc=doc)
    return dataclasses.field(default=default, metadata=meta)


def params_dataclass(cls):
    """Make ``cls`` a frozen dataclass registered as a JAX pytree.

    Every field is a data field (a leaf or subtree seen by ``jit``, ``vmap``
    and ``grad``); use it for parameter containers, with :func:`param` for
    fields whose range and units configs should know::

        @rbx.params_dataclass
        class Params:
            mass: float = rbx.core.param(1.0, gt=0, doc="m [kg]")
            length: float = 1.0
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    cls.replace = replace
    return cls
