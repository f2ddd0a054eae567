"""Analysis of dynamical systems: equilibria and energy barriers, Lyapunov rates and
counterexample search."""

from ._equilibria import energy_barrier as energy_barrier
from ._equilibria import stable_equilibrium as stable_equilibrium
from ._lyapunov import Counterexamples as Counterexamples
from ._lyapunov import find_lyapunov_counterexamples as find_lyapunov_counterexamples
from ._lyapunov import lyapunov_rate as lyapunov_rate
