"""Analysis of dynamical systems: Lyapunov rates and counterexample search."""

from ._lyapunov import Counterexamples as Counterexamples
from ._lyapunov import find_lyapunov_counterexamples as find_lyapunov_counterexamples
from ._lyapunov import lyapunov_rate as lyapunov_rate
