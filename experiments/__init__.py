"""Config-driven experiments: one module per experiment kind.

Each module defines a frozen dataclass ``Config`` (validated by
:func:`rbx.run.option` metadata), ``compute(config) -> result`` (a typed
result that tests call directly), ``summarize(result) -> metrics``,
``figures(result, run)`` and a short ``run(config, run) -> metrics`` wiring
them, where ``run`` is an :class:`rbx.run.Run` that writes figures, arrays
and JSON. Shared pieces live in the private modules (``_systems``,
``_control_common``, ``_plotting``, …); no experiment imports another.
"""
