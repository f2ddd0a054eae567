"""The simulation names that rbx's own packages use: the rollout (public as
``rbx.simulate``) and the multi-process set-up of sharded sweeps."""

from ._distributed import initialize as initialize
from ._distributed import process_count as process_count
from ._rollout import simulate as simulate
