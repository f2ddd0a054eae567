"""Concrete systems. Each module exposes ``system`` (an :class:`rbx.System`) and ``Params``."""
