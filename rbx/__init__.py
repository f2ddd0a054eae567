"""rbx: differentiable robotics in JAX.

A system is its kinetic and potential energy plus non-conservative forces;
M(q), C(q, q̇), G(q), forward and inverse dynamics follow by autodiff. The top
level holds that engine, ``simulate`` and ``sweep``; everything else lives in
one topic namespace each:

    rbx.core            type aliases, callable contracts, linear algebra, trigonometry
    rbx.sim             integrators, rollouts, sweeps, progress
    rbx.kinematics      SO(3)/SE(3), forward kinematics, Jacobians, rotations, units, IK
    rbx.actuation       motors, gearboxes, friction
    rbx.control         feedback laws, references, LQR
    rbx.analysis        Lyapunov analysis
    rbx.identification  recordings, filters, parameter fits, excitation design
    rbx.systems         the shipped systems (pendulum, planar_2r, rrp_leg, slider_crank)
    rbx.robots          robots from URDF/MJCF: link kinematics, recursive dynamics, pose IK
    rbx.contact         compliant contact: spheres against a plane and each other
    rbx.viz             motion records, run reports (index.html), a 3-D viewer
    rbx.run             configs, run directories, the ``rbx`` command

``core`` and ``sim`` load with ``import rbx``; the other namespaces on first use.
"""

# ruff: noqa: I001  (the engine first, then the namespaces, lowest layer first)

__version__ = "0.2.0"

from .core._types import State as State
from .core._system import System as System
from .core._system import params_dataclass as params_dataclass
from .core._configuration import difference as difference
from .core._configuration import integrate as integrate
from .core._configuration import neutral_configuration as neutral_configuration
from .core._dynamics import bias_force as bias_force
from .core._dynamics import coriolis_matrix as coriolis_matrix
from .core._dynamics import forward_dynamics as forward_dynamics
from .core._dynamics import generalized_force as generalized_force
from .core._dynamics import gravity_vector as gravity_vector
from .core._dynamics import inverse_dynamics as inverse_dynamics
from .core._dynamics import kinetic_energy as kinetic_energy
from .core._dynamics import mass_matrix as mass_matrix
from .core._dynamics import potential_energy as potential_energy
from .core._dynamics import total_energy as total_energy
from .sim._rollout import simulate as simulate
from .sim._sweep import sweep as sweep

from . import core as core
from . import sim as sim

# The other namespaces load on first use (``rbx.robots.load_urdf`` imports rbx.robots),
# so ``import rbx`` costs the engine's modules only.
_LAZY_NAMESPACES = (
    "kinematics",
    "actuation",
    "control",
    "analysis",
    "identification",
    "systems",
    "robots",
    "contact",
    "viz",
    "run",
)


def __getattr__(name: str):
    if name in _LAZY_NAMESPACES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'rbx' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY_NAMESPACES))
