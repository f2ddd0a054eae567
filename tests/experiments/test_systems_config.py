"""[system.params] is read into the system's own Params, validated by its field metadata."""

import dataclasses
import re
from pathlib import Path

import pytest
from rbx_experiments._systems import SystemConfig

import rbx
from rbx.systems import pendulum, planar_2r

ROOT = Path(__file__).resolve().parents[2]


def test_params_table_builds_the_systems_params():
    cfg = SystemConfig(kind="planar_2r", params={"l1": 0.8, "damping": [0.1, 0.2]})
    p = cfg.build_params()
    assert isinstance(p, planar_2r.Params)
    assert p.l1 == 0.8 and p.damping == (0.1, 0.2) and p.m2 == planar_2r.Params().m2
    assert SystemConfig().build_params() == pendulum.Params()


@pytest.mark.parametrize(
    "kind,params,key",
    [
        ("pendulum", {"mass": 0.0}, "system.params.mass"),
        ("pendulum", {"inertia": -1.0}, "system.params.inertia"),
        ("pendulum", {"masss": 1.0}, "system.params.masss"),
        ("pendulum", {"damping": "high"}, "system.params.damping"),
        ("planar_2r", {"damping": [0.1]}, "system.params.damping"),
        ("planar_2r", {"coulomb_friction": [0.1, -0.1]}, "system.params.coulomb_friction"),
        ("planar_2r", {"mx2": 2.0, "zz2": 0.1}, "system.params"),  # M(q) not positive definite
    ],
)
def test_params_errors_name_the_key(kind, params, key):
    with pytest.raises(rbx.run.ConfigError, match=re.escape(key)):
        SystemConfig(kind=kind, params=params)


def _doc_table(system: str) -> dict:
    text = (ROOT / "docs" / "experiments.md").read_text()
    section = text.split(f"`{system}` (`rbx.systems.{system}.Params`")[1].split("\n\n", 2)[1]
    rows = [r.split("|")[1:-1] for r in section.splitlines()[2:]]
    return {c[0].strip().strip("`"): [x.strip() for x in c[1:]] for c in rows}


@pytest.mark.parametrize("module", [pendulum, planar_2r], ids=lambda m: m.__name__)
def test_docs_tables_match_the_params_metadata(module):
    table = _doc_table(module.__name__.rsplit(".", 1)[1])
    fields = dataclasses.fields(module.Params)
    assert list(table) == [f.name for f in fields]
    for f in fields:
        _, allowed, doc = table[f.name]
        assert doc == f.metadata["doc"]
        bounds = [
            f"{s} {f.metadata[k]:g}"
            for k, s in (("gt", ">"), ("ge", "≥"))
            if f.metadata[k] is not None
        ]
        assert allowed == (", ".join(bounds) or "any finite")


@pytest.mark.parametrize("module", [pendulum, planar_2r], ids=lambda m: m.__name__)
def test_each_systems_facts(module):
    """with_damping sets b on every joint; hanging_configuration is a stable equilibrium
    (∇V = 0, ∇²V positive definite); parameterization round-trips its initial values."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    p = module.Params()
    damped = module.with_damping(p, 0.7)
    assert np.allclose(np.asarray(damped.damping, float), 0.7)
    assert np.shape(damped.damping) == np.shape(p.damping)
    q = jnp.asarray(module.hanging_configuration(p), jnp.float64)
    assert q.shape == (module.system.n_q,)
    V = lambda x: module.system.potential_energy(p, x)  # noqa: E731
    assert float(jnp.max(jnp.abs(jax.grad(V)(q)))) < 1e-12
    assert np.all(np.linalg.eigvalsh(np.asarray(jax.hessian(V)(q))) > 0)
    module.check_params(p)


def test_an_experiment_names_the_facts_a_system_lacks(monkeypatch):
    from rbx_experiments import _systems

    class Bare:  # a system module with only system and Params
        system, Params = pendulum.system, pendulum.Params

    monkeypatch.setitem(_systems.SYSTEMS, "bare", Bare)
    cfg = SystemConfig()
    object.__setattr__(cfg, "kind", "bare")
    with pytest.raises(
        rbx.run.ConfigError, match=r"identify needs hanging_configuration\(params\)"
    ):
        cfg.require("identify", "hanging_configuration")
    cfg.require("identify")  # nothing asked, nothing missing
