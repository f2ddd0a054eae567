"""lyapunov_sweep: its claims on a small grid (with Coulomb friction), and rejected configs."""

import math
from pathlib import Path

import numpy as np
import pytest
from rbx_experiments import lyapunov_sweep

from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "pendulum_lyapunov_sweep.toml"
SMALL = [
    "grid=[21, 17]",
    "candidate_grid=[11, 9]",
    "ascent_steps=5",
    "max_candidates=8",
    "duration=10.0",
    "samples=1",
    "damping=[0.5, 1.0]",
    "system.params.coulomb_friction=0.2",
]
MGL = 9.81  # m = l = 1


@pytest.fixture(scope="module")
def sweep():
    _, _, cfg = cli.resolve(CONFIG, SMALL)
    r = lyapunov_sweep.compute(cfg)
    return r, lyapunov_sweep.summarize(r)


@pytest.mark.slow
def test_equilibrium_and_barrier_are_computed(sweep):
    r, m = sweep
    assert m["stable_equilibrium"] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert m["energy_barrier_J"] == pytest.approx(2 * MGL, rel=1e-12)


@pytest.mark.slow
def test_vdot_is_non_positive_and_matches_the_closed_form(sweep):
    """V̇ = −bθ̇² − F_c|θ̇| ≤ 0 along every rollout, and autodiff V̇ equals it."""
    _, m = sweep
    assert m["vdot_le_0_holds"] is True
    for per in m["per_damping"].values():
        assert per["max_vdot_error_vs_analytic_W"] < 1e-9
        assert per["max_vdot_W"] <= m["vdot_tolerance_W"]


@pytest.mark.slow
def test_starts_below_the_barrier_are_trapped_and_converge(sweep):
    r, m = sweep
    below = r.V0 < r.barrier
    assert below.sum() > 50
    for i in range(len(r.damping)):
        assert np.all(r.converged[i][below])
        # trapped in the well of its start: the final angle stays within (−π, π)
        assert np.all(np.abs(r.q_final[i, below, 0]) < math.pi)
    # the upright is not attractive: the probe ring around [π, 0] leaves it
    assert m["upright_is_stable"] is False
    assert m["upright_probe_converging_to_hanging"] == m["upright_probe_starts"]


@pytest.mark.slow
def test_candidates(sweep):
    _, m = sweep
    c = m["candidates"]
    assert c["energy"]["valid_lyapunov_on_box"] is True
    # kinetic energy alone: V̇ = −bθ̇² − F_c|θ̇| − m g l θ̇ sin θ > 0 where θ̇ sin θ < 0
    assert c["kinetic"]["valid_lyapunov_on_box"] is False
    assert c["kinetic"]["max_vdot_refined"] > 0


@pytest.mark.parametrize(
    "override,key",
    [
        ("system.params.torque_offset=0.5", "system.params.torque_offset"),
        ("system.params.gravity=0", "system.params.gravity"),
        ("system.kind=planar_2r", "system.kind"),
    ],
)
def test_configs_it_cannot_analyse_are_rejected(capsys, tmp_path, override, key):
    sets = ["--set", override] + (["--set", "system.params={}"] if "kind" in override else [])
    code = cli.main(["run", str(CONFIG), *sets, "--out", str(tmp_path)])
    assert code == 2
    assert key in capsys.readouterr().err
    assert not list(tmp_path.rglob("metrics.json"))
