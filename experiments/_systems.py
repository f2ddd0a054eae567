"""The ``[system]`` table shared by experiments: which system, which params.

``[system.params]`` is read straight into the system's own ``Params``
dataclass: its fields' :func:`rbx.core.param` metadata (bounds, finiteness,
units) is the only declaration of what a parameter may be, so an error names
``system.params.<field>`` with the bound the system itself states.
"""

from __future__ import annotations

import dataclasses

import rbx.viz
from rbx.run import ConfigError, from_dict, option
from rbx.systems import pendulum, planar_2r

SYSTEMS = {"pendulum": pendulum, "planar_2r": planar_2r}
"""kind → the system module: ``system``, ``Params`` and the facts experiments read
(:data:`FACTS`)."""

FACTS = {
    "check_params": "check_params(params): ValueError for params the system is not defined for",
    "with_damping": "with_damping(params, b): the params with viscous damping b on every joint",
    "hanging_configuration": "hanging_configuration(params): the stable equilibrium q",
    "parameterization": "parameterization(params): its identifiable (base) parameters",
}
"""What an experiment may ask of a system module, by name."""


def system_motion(module, params, t, q, *, labels=()) -> rbx.viz.Motion:
    """The stick drawing of a shipped system along q ``(T, n)`` or ``(B, T, n)``: its
    ``points`` joined in order, the last one marked."""
    names = module.POINT_NAMES
    return rbx.viz.points_motion(
        lambda qi: module.points(params, qi),
        t,
        q,
        names=names,
        segments=[(i, i + 1) for i in range(len(names) - 1)],
        labels=labels,
        marked=len(names) - 1,
    )


def read_params(kind: str, table: dict):
    """``Params`` of system ``kind`` from a ``[system.params]`` table, validated (its
    fields' bounds, then the module's ``check_params``)."""
    module = SYSTEMS[kind]
    params = from_dict(module.Params, table, prefix="system.params.")
    check = getattr(module, "check_params", None)
    if check is not None:
        try:
            check(params)
        except ValueError as e:
            raise ConfigError(f"system.params: {e}") from None
    return params


@dataclasses.dataclass(frozen=True)
class SystemConfig:
    """``[system]``: ``kind`` and a ``[system.params]`` table for that kind."""

    kind: str = option("pendulum", choices=tuple(SYSTEMS), doc="which system")
    params: dict = option({}, doc="parameters of that system (fields of its Params)")

    def __post_init__(self):
        parsed = read_params(self.kind, self.params)
        resolved = {f.name: getattr(parsed, f.name) for f in dataclasses.fields(parsed)}
        object.__setattr__(self, "params", resolved)  # what config.toml records
        object.__setattr__(self, "_parsed", parsed)  # not a field: kept, not parsed again

    @property
    def module(self):
        return SYSTEMS[self.kind]

    @property
    def system(self):
        return self.module.system

    def build_params(self):
        """The parsed ``Params`` (read once, when the config was)."""
        return self._parsed

    def require(self, experiment: str, *facts: str) -> None:
        """ConfigError unless the system module provides every fact (:data:`FACTS`)
        that ``experiment`` reads, naming the missing ones and the systems that have them."""
        missing = [f for f in facts if not hasattr(self.module, f)]
        if missing:
            having = [k for k, m in SYSTEMS.items() if all(hasattr(m, f) for f in facts)]
            raise ConfigError(
                f"system.kind = {self.kind!r}: {experiment} needs "
                + "; ".join(FACTS[f] for f in missing)
                + f", which rbx.systems.{self.kind} does not define (systems that do: "
                + f"{', '.join(having) or 'none'})"
            )
