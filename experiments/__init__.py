"""Config-driven experiments: one module per experiment kind.

Each module defines a frozen dataclass ``Config`` (validated by
:func:`rbx.run.option` metadata) and ``run(config, run) -> metrics``, where
``run`` is an :class:`rbx.run.Run` that writes figures, arrays and JSON.
"""
