"""What an experiment's ``compute`` gets besides its config: the run's context."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np


def _silent(message: str) -> None:
    del message


@dataclasses.dataclass(frozen=True)
class Context:
    """The run-wide settings and services of ``compute(config, context)``.

    ``Context()`` is a quiet float64 run with seed 0 and no checkpoints (tests and
    notebooks); the runner builds one from its :class:`~rbx.run.Run`
    (:meth:`~rbx.run.Run.context`).

    Attributes:
        dtype: the floating-point type of the run's arrays (``[run] precision``).
        seed: the seed of every random draw (``[run] seed``).
        log: ``log(message)`` prints a status line (silent by default).
        progress: ``progress(total, desc=, unit=)`` returns a
            :class:`~rbx.sim.Progress` display, or None for none.
        store: ``store(label)`` returns the checkpoint store of a sweep
            (:meth:`~rbx.run.Run.sweep_store`), or None to keep nothing.
    """

    dtype: np.dtype = np.dtype("float64")
    seed: int = 0
    log: Callable[[str], None] = _silent
    progress: Callable[..., Any] | None = None
    store: Callable[[str], Any] | None = None

    def __post_init__(self):
        object.__setattr__(self, "dtype", np.dtype(self.dtype))
        object.__setattr__(self, "seed", int(self.seed))
