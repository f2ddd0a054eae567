"""Config-driven experiments: one module per experiment kind.

Each module defines a frozen dataclass ``Config`` (validated by
:func:`rbx.run.option` metadata) and three functions the runner calls in turn:
``compute(config, ctx) -> result`` (a typed result that tests call directly;
``ctx`` an :class:`rbx.run.Context`: dtype, seed, log, progress, checkpoint store),
``figures(result, run)`` (figures and arrays through an :class:`rbx.run.Run`) and
``summarize(result) -> metrics``. Shared pieces live in the private modules
(``_systems``, ``_control_common``, ``_plotting``, …); no experiment imports another.
"""
