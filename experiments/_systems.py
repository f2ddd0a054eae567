"""The ``[system]`` table shared by experiments: which system, which params.

``[system.params]`` is read straight into the system's own ``Params``
dataclass: its fields' :func:`rbx.core.param` metadata (bounds, finiteness,
units) is the only declaration of what a parameter may be, so an error names
``system.params.<field>`` with the bound the system itself states.
"""

from __future__ import annotations

import dataclasses

from rbx.run import ConfigError, from_dict, option
from rbx.systems import pendulum, planar_2r


def _check_planar_2r(p: planar_2r.Params):
    """M(q) is positive definite for every q iff zz2 (zz1 + m2 l1²) > (mx2 l1)²."""
    if p.zz2 * (p.zz1 + p.m2 * p.l1**2) <= (p.mx2 * p.l1) ** 2:
        raise ConfigError(
            "system.params: zz2 (zz1 + m2 l1²) must exceed (mx2 l1)² for a positive "
            f"definite mass matrix (zz1 = {p.zz1}, zz2 = {p.zz2}, m2 = {p.m2}, "
            f"mx2 = {p.mx2}, l1 = {p.l1})"
        )


SYSTEMS = {
    "pendulum": (pendulum, None),
    "planar_2r": (planar_2r, _check_planar_2r),
}
"""kind → (system module with ``system`` and ``Params``, cross-field check or None)."""


def read_params(kind: str, table: dict):
    """``Params`` of system ``kind`` from a ``[system.params]`` table, validated."""
    module, check = SYSTEMS[kind]
    params = from_dict(module.Params, table, prefix="system.params.")
    if check is not None:
        check(params)
    return params


@dataclasses.dataclass(frozen=True)
class SystemConfig:
    """``[system]``: ``kind`` and a ``[system.params]`` table for that kind."""

    kind: str = option("pendulum", choices=tuple(SYSTEMS), doc="which system")
    params: dict = option({}, doc="parameters of that system (fields of its Params)")

    def __post_init__(self):
        parsed = read_params(self.kind, self.params)
        resolved = {f.name: getattr(parsed, f.name) for f in dataclasses.fields(parsed)}
        object.__setattr__(self, "params", resolved)

    @property
    def module(self):
        return SYSTEMS[self.kind][0]

    @property
    def system(self):
        return self.module.system

    def build_params(self):
        return read_params(self.kind, self.params)
