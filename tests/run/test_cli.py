"""The `rbx` command in-process: config errors exit 2 naming the key; run directories."""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import rbx
from rbx.run import _cli as cli

ROOT = Path(__file__).resolve().parents[2]
PEND = ROOT / "configs" / "pendulum_simulate.toml"
ARM = ROOT / "configs" / "planar_2r_simulate.toml"
FAST = ["--set", "duration=0.2", "--set", "dt=0.01", "--set", "save_every=1"]


def _run(capsys, *argv):
    code = cli.main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


def _write(tmp_path, text, name="cfg.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "overrides,key",
    [
        (["--set", "dtt=0.1"], "dtt"),  # unknown key
        (["--set", "system.params.masss=1.0"], "system.params.masss"),  # unknown nested key
        (["--set", "dt=fast"], "dt"),  # wrong type
        (["--set", "steps_per_plot=3"], "steps_per_plot"),
        (["--set", "dt=0"], "dt"),  # dt ≤ 0
        (["--set", "dt=-0.01"], "dt"),
        (["--set", "system.params.mass=-1.0"], "system.params.mass"),  # negative mass
        (["--set", "system.params.damping=[1, 2]"], "system.params.damping"),
        (["--set", "method=leapfrog"], "method"),
        (["--set", "q0=[1.0, 2.0]"], "q0"),  # wrong length for the pendulum
        (["--set", "precision=float16"], "precision"),
        (["--set", "seed=-1"], "seed"),
        (["--set", "save_every=7"], "save_every"),
        (["--set", "duration=0.0015"], "duration = 0.0015 is not a whole number of steps dt"),
        (["--set", "duration=0.0004"], "duration = 0.0004 is shorter than one step dt"),
        (["--set", "system.kind=triple_pendulum"], "system.kind"),
        (["--set", "experiment=nonexistent"], "nonexistent"),
        (["--set", "dt"], "dt"),  # bad --set syntax
        (["--set", "=3"], "empty key"),
    ],
)
def test_config_errors_exit_2_naming_the_key(capsys, tmp_path, overrides, key):
    code, out, err = _run(capsys, "run", PEND, *overrides, "--out", tmp_path)
    assert code == 2, err
    assert key in err
    assert "Traceback" not in err and "Traceback" not in out
    assert not list(tmp_path.rglob("metrics.json"))


@pytest.mark.parametrize(
    "experiment,overrides,message",
    [
        ("configs/planar_2r_tracking.toml", ["duration=0.5", "dt=0.003"], "duration = 0.5 is not"),
        ("configs/planar_2r_tracking.toml", ["duration=0.5", "save_every=3"], "save_every = 3"),
        ("configs/pendulum_lyapunov_sweep.toml", ["duration=1.01", "dt=0.02"], "duration = 1.01"),
        ("configs/trajopt_pendulum.toml", ["horizon=1.001"], "horizon = 1.001 is not a whole"),
        ("configs/swing_up_gains.toml", ["horizon=0.001"], "horizon = 0.001 is shorter"),
    ],
)
def test_every_time_grid_follows_one_rule(experiment, overrides, message):
    """duration (or horizon) = N dt with N ≥ 1 whole, and a multiple of save_every."""
    root = Path(__file__).resolve().parents[2]
    with pytest.raises(rbx.run.ConfigError, match=message.replace("(", r"\(")):
        cli.resolve(root / experiment, overrides)


def test_step_count():
    assert rbx.run.step_count(1.0, 0.1) == 10
    assert rbx.run.step_count(0.3, 0.1, save_every=3) == 3  # 0.3/0.1 = 2.9999999999999996
    for bad in ((float("inf"), 0.1), (1.0, float("nan")), (1.0, 0.0)):
        with pytest.raises(rbx.run.ConfigError):
            rbx.run.step_count(*bad)


def test_arm_range_and_unknown_key_errors(capsys, tmp_path):
    code, _, err = _run(capsys, "run", ARM, "--set", "system.params.zz2=-0.1", "--out", tmp_path)
    assert code == 2 and "system.params.zz2" in err
    code, _, err = _run(capsys, "run", ARM, "--set", "system.params.mass=1", "--out", tmp_path)
    assert code == 2 and "system.params.mass" in err and "allowed" in err


def test_file_errors_exit_2(capsys, tmp_path):
    code, _, err = _run(capsys, "run", tmp_path / "missing.toml", "--out", tmp_path)
    assert code == 2 and "missing.toml" in err and "Traceback" not in err
    bad = _write(tmp_path, "experiment = simulate\n")  # invalid TOML
    code, _, err = _run(capsys, "run", bad, "--out", tmp_path)
    assert code == 2 and "invalid TOML" in err
    noexp = _write(tmp_path, "dt = 0.1\n", "noexp.toml")
    code, _, err = _run(capsys, "run", noexp, "--out", tmp_path)
    assert code == 2 and "experiment" in err
    wrong = _write(tmp_path, 'experiment = "simulate"\ndt = "0.1"\n', "wrong.toml")
    code, _, err = _run(capsys, "run", wrong, "--out", tmp_path)
    assert code == 2 and "dt" in err and "number" in err


def test_list_shows_experiments_and_configs(capsys):
    code, out, _ = _run(capsys, "list")
    assert code == 0
    assert "simulate" in out
    assert "pendulum_simulate.toml" in out and "planar_2r_simulate.toml" in out


def _run_dirs(out):
    return sorted(p for p in (out / "simulate").iterdir() if not p.name.startswith("."))


def test_run_directory_contents_and_no_overwrite(capsys, tmp_path):
    code, _, err = _run(capsys, "run", ARM, *FAST, "--set", "seed=3", "--out", tmp_path)
    assert code == 0, err
    code, _, err = _run(capsys, "run", ARM, *FAST, "--set", "seed=3", "--out", tmp_path)
    assert code == 0, err
    runs = _run_dirs(tmp_path)
    assert len(runs) == 2 and runs[0] != runs[1]
    assert all(r.name.endswith(("planar_2r_simulate", "planar_2r_simulate-2")) for r in runs)
    first = runs[0]
    names = {p.name for p in first.iterdir()}
    expected = {
        "config.toml",
        "metrics.json",
        "provenance.json",
        "trajectory.npz",
        "trajectory.png",
        "energy.png",
        "end_effector_path.png",
        "motion.npz",
        "index.html",
    }
    assert expected <= names
    assert not [n for n in names if n.endswith(".tmp")]
    for png in first.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cfg = tomllib.loads((first / "config.toml").read_text())
    assert cfg["experiment"] == "simulate" and cfg["seed"] == 3 and cfg["duration"] == 0.2
    assert cfg["system"]["kind"] == "planar_2r"
    prov = json.loads((first / "provenance.json").read_text())
    assert prov["rbx_version"] == rbx.__version__
    import jax

    assert prov["jax_version"] == jax.__version__
    assert prov["precision"] == "float64" and prov["seed"] == 3
    assert "commit" in prov["git"]
    metrics = json.loads((first / "metrics.json").read_text())
    assert metrics["steps"] == 20
    assert 0 <= metrics["energy_drift_undamped_relative"] < 1e-3
    arrays = np.load(first / "trajectory.npz")
    assert arrays["q"].shape == (21, 2) and arrays["q"].dtype == np.float64
    assert arrays["end_effector"].shape == (21, 2)
    np.testing.assert_allclose(arrays["q"][0], [0.3, 0.8])
    assert sorted(prov["files"]) == sorted(names)
    # the report: the run's final name, its status, figures embedded, the motion playable
    page = (first / "index.html").read_text()
    assert f"simulate / {first.name}</h1>" in page and "<td>status</td><td>done</td>" in page
    assert page.count("data:image/png;base64,") == 3 and 'id="rbx-motion"' in page
    motion = rbx.viz.load_motion(first / "motion.npz")
    assert motion.shape == (2, 21, 3) and motion.labels == ("damped", "undamped")
    np.testing.assert_allclose(motion.points[0, :, 2, :2], arrays["end_effector"], atol=1e-6)


def test_set_overrides_take_effect(capsys, tmp_path):
    code, _, err = _run(
        capsys,
        "run",
        PEND,
        *FAST,
        "--set",
        "q0=[0.5]",
        "--set",
        "system.params.damping=0.0",
        "--set",
        "name=custom",
        "--out",
        tmp_path,
    )
    assert code == 0, err
    (run,) = _run_dirs(tmp_path)
    assert run.name.endswith("-custom")
    cfg = tomllib.loads((run / "config.toml").read_text())
    assert cfg["q0"] == [0.5] and cfg["system"]["params"]["damping"] == 0.0
    arrays = np.load(run / "trajectory.npz")
    np.testing.assert_allclose(arrays["q"][0], [0.5])
    np.testing.assert_allclose(arrays["q"], arrays["q_undamped"], atol=1e-15)  # no damping


def test_float32_precision_run(capsys, tmp_path):
    try:
        code, _, err = _run(
            capsys, "run", PEND, *FAST, "--set", "precision=float32", "--out", tmp_path
        )
    finally:
        import jax

        jax.config.update("jax_enable_x64", True)  # the runner switched x64 off
    assert code == 0, err
    (run,) = _run_dirs(tmp_path)
    arrays = np.load(run / "trajectory.npz")
    assert arrays["q"].dtype == np.float32 and arrays["energy"].dtype == np.float32
    prov = json.loads((run / "provenance.json").read_text())
    assert prov["precision"] == "float32" and prov["x64_enabled"] is False


@pytest.mark.parametrize(
    "config",
    sorted(p.name for p in (Path(__file__).resolve().parents[2] / "configs").glob("*.toml")),
)
def test_resolved_config_round_trips(tmp_path, config):
    """A run's written config.toml re-reads to the same resolved config (runs can be redone)."""
    from rbx.run._config import dumps_toml

    path = Path(__file__).resolve().parents[2] / "configs" / config
    settings, _, cfg = cli.resolve(path)
    written = tmp_path / "config.toml"
    written.write_text(dumps_toml({**rbx.run.to_dict(settings), **rbx.run.to_dict(cfg)}))
    settings2, _, cfg2 = cli.resolve(written)
    assert settings2 == settings
    assert rbx.run.to_dict(cfg2) == rbx.run.to_dict(cfg)


# ------------------------------------------------------------ non-finite input


@pytest.mark.parametrize(
    "override,key",
    [
        ("system.params.mass=inf", "system.params.mass"),
        ("system.params.length=inf", "system.params.length"),
        ("system.params.gravity=inf", "system.params.gravity"),
        ("system.params.inertia=inf", "system.params.inertia"),
        ("dt=inf", "dt"),
        ("duration=inf", "duration"),
        ("system.params.mass=nan", "system.params.mass"),
        ("system.params.damping=nan", "system.params.damping"),
        ("q0=[nan]", "q0[0]"),
    ],
)
def test_non_finite_physical_values_exit_2_naming_the_key(capsys, tmp_path, override, key):
    """inf means "no limit" only where a field says so; masses, lengths, g, dt must be finite."""
    code, out, err = _run(capsys, "run", PEND, *FAST, "--set", override, "--out", tmp_path)
    assert code == 2, err
    assert key in err and ("finite" in err or "nan" in err)
    assert "Traceback" not in err + out
    assert not list(tmp_path.rglob("metrics.json"))


def test_nan_inside_a_free_form_table_exits_2(capsys, tmp_path):
    cfg = ROOT / "configs" / "identify_synthetic_pendulum.toml"
    code, _, err = _run(capsys, "run", cfg, "--set", "initial.J=nan", "--out", tmp_path)
    assert code == 2 and "initial.J" in err and "Traceback" not in err


def test_inf_is_accepted_where_it_means_no_limit():
    cfg = ROOT / "configs" / "pendulum_swing_up.toml"
    _, _, c = cli.resolve(cfg, ["motor.kind=line", "motor.speed_limit=inf"])
    assert c.motor.speed_limit == float("inf")
    with pytest.raises(rbx.run.ConfigError, match="motor.gear_ratio"):
        cli.resolve(cfg, ["motor.gear_ratio=inf"])


def test_params_bounds_come_from_the_system_params_fields():
    """[system.params] is validated by the metadata of the system's own Params fields."""
    import dataclasses

    from rbx.systems import pendulum

    meta = {f.name: f.metadata for f in dataclasses.fields(pendulum.Params)}
    assert meta["mass"]["gt"] == 0 and "kg" in meta["mass"]["doc"]
    with pytest.raises(rbx.run.ConfigError, match=r"system.params.mass = -1.0 .* must be > 0"):
        cli.resolve(PEND, ["system.params.mass=-1.0"])


# ------------------------------------------------------------ run directories


def test_same_second_same_name_runs_are_both_kept(tmp_path):
    """Two runs with the same stamp and name: the second gets a suffix, nothing is overwritten."""
    from rbx.run._rundir import Run

    a = Run(tmp_path, "simulate", "same")
    b = Run(tmp_path, "simulate", "same")
    b._final_stem = a._final_stem  # as if started in the same second
    a.save_text("who.txt", "a")
    b.save_text("who.txt", "b")
    pa, pb = a.finish(), b.finish()
    assert pa != pb and pa.is_dir() and pb.is_dir()
    assert pb.name == pa.name + "-2"
    assert (pa / "who.txt").read_text() == "a" and (pb / "who.txt").read_text() == "b"


def test_metrics_json_represents_non_finite_values():
    from rbx.run._rundir import metrics_to_json

    m = {"t": float("inf"), "a": {"b": float("nan"), "c": [1.0, -np.inf]}, "ok": 2.0}
    out = metrics_to_json(m)
    assert out["t"] is None and out["a"]["b"] is None and out["a"]["c"] == [1.0, None]
    assert out["ok"] == 2.0
    assert out["non_finite"] == {"t": "inf", "a.b": "nan", "a.c[1]": "-inf"}
    assert "non_finite" not in metrics_to_json({"x": 1.0})
    json.dumps(out, allow_nan=False)


# ------------------------------------------------------------ a user's own experiment kind

PLUGIN = '''
"""A user's experiment kind (test plugin)."""
import dataclasses
import math

from rbx.run import option


@dataclasses.dataclass(frozen=True)
class Config:
    x: float = option(1.0, gt=0, doc="a number")
    limit: float = option(math.inf, gt=0, allow_inf=True, doc="a limit; inf: none")
    table: dict = option({}, doc="free-form")


def compute(cfg, ctx=None):
    return cfg


def figures(cfg, run):
    run.save_text("note.txt", f"x = {cfg.x}")


def summarize(cfg):
    return {"x": cfg.x, "limit": cfg.limit, "ratio": cfg.x / cfg.limit if cfg.limit else 0.0,
            "nested": {"nan": math.nan, "values": [1.0, -math.inf]}}
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """Install a package that adds the kind ``my_kind`` through the entry-point group."""
    import importlib

    site = tmp_path / "site"
    (site / "my_rbx_plugin").mkdir(parents=True)
    (site / "my_rbx_plugin" / "__init__.py").write_text(PLUGIN)
    info = site / "my_rbx_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-rbx-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[rbx.experiments]\nmy_kind = my_rbx_plugin\n")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    yield _write(tmp_path, 'experiment = "my_kind"\nx = 3.0\n', "mine.toml")
    sys.modules.pop("my_rbx_plugin", None)


def test_a_users_package_adds_an_experiment_kind(capsys, tmp_path, plugin):
    assert "my_kind" in cli.experiment_names()
    code, out, _ = _run(capsys, "list")
    assert code == 0 and "my_kind" in out and "test plugin" in out
    code, _, err = _run(capsys, "run", plugin, "--set", "x=-1", "--out", tmp_path / "runs")
    assert code == 2 and "x" in err
    code, _, err = _run(capsys, "run", plugin, "--set", "table.a=nan", "--out", tmp_path / "runs")
    assert code == 2 and "table.a" in err


def test_a_run_with_non_finite_metrics_is_written(capsys, tmp_path, plugin):
    """inf / NaN metrics are kept: null in metrics.json plus a non_finite map naming them."""
    code, out, err = _run(capsys, "run", plugin, "--out", tmp_path / "runs")
    assert code == 0, err
    (run_dir,) = (tmp_path / "runs" / "my_kind").iterdir()
    assert (run_dir / "note.txt").read_text() == "x = 3.0"
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["x"] == 3.0 and m["limit"] is None and m["ratio"] == 0.0
    assert m["nested"] == {"nan": None, "values": [1.0, None]}
    assert m["non_finite"] == {"limit": "inf", "nested.nan": "nan", "nested.values[1]": "-inf"}
    assert json.loads(out)["non_finite"]["limit"] == "inf"
    cfg = tomllib.loads((run_dir / "config.toml").read_text())
    assert cfg["limit"] == float("inf")


def test_out_under_a_regular_file_exits_2_naming_the_path(capsys, tmp_path, plugin):
    (tmp_path / "afile").write_text("not a directory\n")
    for out, what in [
        (tmp_path / "afile" / "sub", f"lies under {tmp_path / 'afile'}, which is a file"),
        (tmp_path / "afile", "is a file"),
    ]:
        code, out_, err = _run(capsys, "run", plugin, "--out", out)
        assert code == 2, err
        assert f"--out {out}: {what}" in err
        assert "Traceback" not in err + out_
    assert (tmp_path / "afile").read_text() == "not a directory\n"


def _snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _failed_run(capsys, tmp_path, config) -> Path:
    """A finished run renamed as a failed one (what a crash leaves), to resume."""
    code, _, err = _run(capsys, "run", config, "--out", tmp_path / "runs")
    assert code == 0, err
    (done,) = [p for p in (tmp_path / "runs").glob("*/*") if p.is_dir()]
    return done.rename(done.with_name(done.name + "-failed"))


def test_resume_after_config_toml_was_edited_exits_2_naming_the_keys(capsys, tmp_path, plugin):
    """The run keeps the config it started with: an edited config.toml is refused (exit 2,
    each differing key with both values) before anything in the run directory changes;
    with the edit undone the run resumes."""
    failed = _failed_run(capsys, tmp_path, plugin)
    config = failed / "config.toml"
    original = config.read_text()
    config.write_text(original.replace("x = 3.0", "x = 4.0"))
    before = _snapshot(failed)
    code, out, err = _run(capsys, "run", "--resume", failed)
    assert code == 2, err
    assert "config.toml was edited after the run started" in err
    assert "x: 3.0 when the run started, 4.0 in its config.toml" in err
    assert "Traceback" not in err + out
    assert _snapshot(failed) == before  # nothing deleted, renamed or written
    code, _, err = _run(capsys, "run", plugin, "--set", "x=4.0", "--resume", failed)
    assert code == 2 and "x: 3.0 when the run started, 4.0 in its config.toml" in err
    config.write_text(original)
    code, _, err = _run(capsys, "run", "--resume", failed)
    assert code == 0, err
    final = failed.with_name(failed.name.removesuffix("-failed"))
    assert (final / "note.txt").read_text() == "x = 3.0"
    assert not (final / ".resume-previous").exists()


SWEEP_PLUGIN = '''
"""A user's experiment with a checkpointed sweep (test plugin)."""
import dataclasses

import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import option
from rbx.systems import pendulum

LEVEL = 0.1  # a number the reduction's code names: part of the sweep's fingerprint


@dataclasses.dataclass(frozen=True)
class Config:
    damping: float = option(0.2, ge=0, doc="b [N·m·s/rad]")


def peak_above(params, carry, state, t):
    return jnp.maximum(carry, jnp.abs(state.qd[0]) - LEVEL)


def compute(cfg, ctx=None):
    s = rbx.sim.grid_states([-1.0, 1.0], [0.0, 0.0], (4, 1))
    return rbx.sweep(
        pendulum.system, pendulum.Params(damping=cfg.damping), s.q, s.qd, dt=0.01, steps=20,
        reduce=peak_above, init=jnp.zeros(()), chunk_size=2, checkpoint=ctx.store("s"),
    )


def figures(res, run):
    run.save_arrays("peaks", peak=np.asarray(res.carry))


def summarize(res):
    return {"peak": float(np.max(res.carry))}
'''


@pytest.fixture
def sweep_plugin(tmp_path, monkeypatch):
    """Install the kind ``my_sweep`` (a sweep checkpointed in the run directory)."""
    import importlib

    site = tmp_path / "site_sweep"
    (site / "my_sweep_plugin").mkdir(parents=True)
    (site / "my_sweep_plugin" / "__init__.py").write_text(SWEEP_PLUGIN)
    info = site / "my_sweep_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-sweep-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[rbx.experiments]\nmy_sweep = my_sweep_plugin\n")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    yield _write(tmp_path, 'experiment = "my_sweep"\n', "sweep.toml")
    sys.modules.pop("my_sweep_plugin", None)


def test_resume_whose_sweep_store_holds_another_sweep_exits_2_and_keeps_the_run(
    capsys, tmp_path, sweep_plugin
):
    """Between the run and its resume the experiment's code changed (a number its reduction
    names): the store refuses the sweep. Exit 2 naming the store's input and the run
    directory as it is, no traceback, and the earlier outputs are put back unchanged."""
    failed = _failed_run(capsys, tmp_path, sweep_plugin)
    before = _snapshot(failed)
    sys.modules["my_sweep_plugin"].LEVEL = 0.2
    code, out, err = _run(capsys, "run", "--resume", failed)
    assert code == 2, err
    assert f"{failed}/sweeps/s holds chunks of a different sweep: inputs.reduce was" in err
    assert f"the run is kept unchanged in {failed}" in err
    assert "Traceback" not in err + out
    assert _snapshot(failed) == before
    sys.modules["my_sweep_plugin"].LEVEL = 0.1
    code, _, err = _run(capsys, "run", "--resume", failed)
    assert code == 0, err
    assert any("result complete on disk, nothing to compute" in line for line in err.splitlines())
