"""The identify experiment: many recordings of different rates, leave-one-out and explicit
splits, the synthetic truth and start, model selection, and its error handling."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from rbx_experiments import identify

import rbx
from rbx.run._cli import main

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "identification"))
import scipy_reference as ref  # noqa: E402

SMALL = [
    "--set",
    "filter_sweep=[9]",
    "--set",
    "ee_steps=30",
    "--set",
    "oe_steps=10",
    "--set",
    "filter_window=9",
    "--set",
    "substeps=4",
    "--set",
    "trim_factor=0.0",
]


def _write(path, t, q, qd, tau):
    rows = np.stack([t, q, qd, tau], 1)
    np.savetxt(path, rows, delimiter=",", header="time,position,velocity,torque", comments="")
    return path


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    """Three solve_ivp recordings at 100, 154 and 125 Hz of different lengths."""
    d = tmp_path_factory.mktemp("recs")
    specs = [(200, 0.01, 1, 0.0), (260, 0.0065, 2, 0.4), (180, 0.008, 3, -0.3)]
    return [
        _write(d / f"rec{i}.csv", *ref.pendulum_recording(T=T, dt=dt, seed=s, q0=q0))
        for i, (T, dt, s, q0) in enumerate(specs)
    ]


def _config(tmp_path, files, test_files=None, extra=""):
    cfg = tmp_path / "c.toml"
    lines = [
        'experiment = "identify"',
        'mode = "recordings"',
        'precision = "float64"',
        f"train_files = {json.dumps([str(f) for f in files])}",
        'initial_velocity = "measured"',
        "window = 0.25",
        "eval_window = 0.25",
    ]
    if test_files is not None:
        lines.append(f"test_files = {json.dumps([str(f) for f in test_files])}")
    lines += [
        extra,
        "[system]",
        'kind = "pendulum"',
        "[system.params]",
        "mass = 1.0",
        "length = 0.5",
        "coulomb_velocity_scale = 0.05",
        "[initial]",
        "J = 0.2",
        "ml = 0.35",
        "b = 0.1",
        "Fc = 0.05",
        "tau0 = 0.0",
        "[references.nominal]",
        "J = 0.25",
        "ml = 0.5",
        "b = 0.0",
        "Fc = 0.0",
    ]
    cfg.write_text("\n".join(lines) + "\n")
    return cfg


def _run(tmp_path, cfg, *args):
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out), *SMALL, *args]) in (0, None)
    (run,) = (out / "identify").iterdir()
    return run, json.loads((run / "metrics.json").read_text())


def _rel(values):
    return {n: abs(values[n]["value"] / ref.PENDULUM[n] - 1) for n in ref.PENDULUM}


@pytest.mark.slow
def test_leave_one_out_over_three_recordings_of_different_rates(tmp_path, three):
    """Default evaluation: each recording predicted by a fit on the other two (whose
    sample rates differ), plus a joint fit and a model-selection table."""
    cfg = _config(tmp_path, three, extra='joint_fit = true\nmodel_selection = ["stribeck"]')
    run, m = _run(tmp_path, cfg)
    assert set(m["folds"]) == {"rec0", "rec1", "rec2"}
    assert m["folds"]["rec0"]["trained_on"] == ["rec1", "rec2"]
    for fold in m["folds"].values():  # noise-free data, RK4 at 4 substeps: ~1e-6
        assert max(_rel(fold["output_error"]).values()) < 1e-5, fold["output_error"]
    assert max(_rel(m["joint"]["output_error"]).values()) < 1e-5
    for held in m["heldout_rmse"].values():
        assert held["identified"] < 1e-6 < 1e-3 < held["nominal"]
    sel = m["model_selection"]
    assert set(sel) == {"identified", "variant:stribeck"}
    assert {"aic", "bic", "n", "k"} <= set(sel["variant:stribeck"]["joint_criteria"])
    assert sel["variant:stribeck"]["n_parameters"] == 7
    for f in (
        "model_selection.png",
        "estimates.png",
        "identifiability.png",
        "predictions_rec1.png",
    ):
        assert (run / f).is_file()


@pytest.mark.slow
def test_explicit_train_and_test_files(tmp_path, three):
    cfg = _config(tmp_path, three[:2], test_files=three[2:])
    _, m = _run(tmp_path, cfg)
    assert list(m["folds"]) == ["rec2"] and m["folds"]["rec2"]["trained_on"] == ["rec0", "rec1"]
    assert max(_rel(m["folds"]["rec2"]["output_error"]).values()) < 1e-5
    assert m["heldout_rmse"]["rec2"]["identified"] < 1e-6


def test_synthetic_truth_from_system_params_and_every_start_perturbed():
    cfg = identify.Config(
        system=identify.SystemConfig(
            kind="pendulum",
            params=dict(
                mass=0.5,
                length=0.5,
                inertia=0.14,
                damping=0.05,
                coulomb_friction=0.15,
                torque_offset=-0.05,
                coulomb_velocity_scale=0.05,
            ),
        ),
        initial={"J": 0.3},
    )
    model = identify._model(cfg, seed=0)
    truth = dict(zip(model.param.names, model.truth, strict=True))
    assert truth == pytest.approx(dict(J=0.14, ml=0.25, b=0.05, Fc=0.15, tau0=-0.05), rel=1e-15)
    start = dict(zip(model.param.names, model.param.initial, strict=True))
    assert start["J"] == 0.3  # the configured guess is the start, not the truth
    for n in ("ml", "b", "Fc", "tau0"):
        assert 0.15 < abs(start[n] / truth[n] - 1) < 0.45, (n, start[n], truth[n])
    other = identify._model(cfg.__class__(system=cfg.system), seed=1)
    assert other.param.initial != identify._model(cfg.__class__(system=cfg.system), 0).param.initial
    arm = identify.Config(
        system=identify.SystemConfig(
            kind="planar_2r",
            params=dict(
                mx1=0.4,
                mx2=0.25,
                zz1=0.15,
                zz2=0.08,
                damping=[0.1, 0.05],
                coulomb_friction=[0.2, 0.1],
                coulomb_velocity_scale=0.05,
            ),
        )
    )
    am = identify._model(arm, seed=0)
    for n, s, t in zip(am.param.names, am.param.initial, am.truth, strict=True):
        assert abs(s - t) > 0.1 * abs(t), (n, s, t)  # the first moments MX1R, mx2 included


def test_integrator_substeps_keep_every_step_within_max_step():
    """substeps per sample interval: the configured number, raised until the median
    interval is cut into steps of at most max_step (a 50 Hz recording: 8 of 2.5 ms)."""
    system = identify.SystemConfig(kind="pendulum", params=dict(coulomb_velocity_scale=0.05))
    ws = {}
    for dt in (0.005, 0.02):
        t = dt * np.arange(200)
        rec = rbx.identification.make_recording(t, np.sin(t), np.zeros_like(t), np.cos(t))
        ws[dt] = rbx.identification.make_windows(rec, window=0.5, velocity="measured")
    cfg = identify.Config(system=system)  # substeps 2, max_step 2.5 ms
    assert identify._substeps(cfg, ws[0.005]) == 2 and identify._substeps(cfg, ws[0.02]) == 8
    assert identify._substeps(cfg, ws[0.005], ws[0.02]) == 8
    assert identify._substeps(identify.Config(system=system, max_step=0.0), ws[0.02]) == 2
    assert identify._substeps(identify.Config(system=system, substeps=10), ws[0.02]) == 10


@pytest.mark.slow
def test_synthetic_pendulum_run(tmp_path):
    """Every parameter within 4 standard errors of the truth (a calibrated interval misses
    that by chance with probability 6e-5 per parameter: not a lucky seed)."""
    cfg = REPO / "configs" / "identify_synthetic_pendulum.toml"
    out = tmp_path / "out"
    rc = main(
        [
            "run",
            str(cfg),
            "--out",
            str(out),
            "--set",
            "duration=4.0",
            "--set",
            "filter_sweep=[9, 15]",
            "--set",
            "ee_steps=50",
            "--set",
            "oe_steps=12",
        ]
    )
    assert rc in (0, None)
    (run,) = (out / "identify").iterdir()
    m = json.loads((run / "metrics.json").read_text())
    assert m["truth"] == pytest.approx(dict(J=0.14, ml=0.25, b=0.05, Fc=0.15, tau0=-0.05))
    est = m["folds"]["synthetic"]["output_error"]
    for n, v in m["truth"].items():
        assert abs(est[n]["value"] - v) < 4 * est[n]["std_error"], (n, est[n], v)
        assert m["start"][n] != v
    for f in ("estimates.png", "torque_decomposition.png", "filter_window_sweep.png"):
        assert (run / f).is_file()


@pytest.mark.slow
def test_torque_gain_recovered_with_one_parameter_fixed(tmp_path):
    """solve_ivp recordings under a torque gain g = 0.8: with m·l held (``fixed``) and, in
    a model-selection variant, with J held, the gain and the free parameters come back."""
    g, d = 0.8, tmp_path / "recs"
    d.mkdir()
    files = [
        _write(d / f"g{i}.csv", *ref.pendulum_recording(T=T, seed=s, q0=q0, gain=g))
        for i, (T, s, q0) in enumerate([(250, 4, 0.2), (200, 5, -0.4)])
    ]
    extra = 'effects = ["gain"]\nfixed = { ml = 0.25 }\nmodel_selection = ["gain|J=0.14"]'
    cfg = _config(tmp_path, files, test_files=files[1:], extra=extra)
    _, m = _run(tmp_path, cfg)
    assert m["fixed"] == {"ml": 0.25} and "ml" not in m["parameter_names"]
    est = m["folds"]["g1"]["output_error"]
    truth = {**ref.PENDULUM, "gain": g}
    for n, e in est.items():
        assert abs(e["value"] / truth[n] - 1) < 1e-4, (n, e, truth[n])
    row = m["model_selection"]["variant:gain|J=0.14"]
    assert row["fixed"] == {"J": 0.14} and row["n_parameters"] == 5
    for n, v in row["estimate_by_fold"]["g1"].items():
        assert abs(v / truth[n] - 1) < 1e-4, (n, v, truth[n])
    worst = m["heldout_worst_window"]["g1"]["nominal"]  # a model far from the truth
    assert worst["rmse"] >= m["heldout_rmse"]["g1"]["nominal"] and 0 < worst["share"] < 1


def test_bad_recording_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    rows = [f"{0.01 * k},0,0,0" for k in range(60)]
    rows[30] = "0.1,0,0,0"  # time goes backwards
    bad.write_text("time,position,velocity,torque\n" + "\n".join(rows) + "\n")
    cfg = tmp_path / "c.toml"
    text = (REPO / "configs" / "identify_dfki_pendulum.toml").read_text()
    text = text.replace('"data/dfki_pendulum/dircol_swingup_measured.csv"', f'"{bad}"', 1)
    cfg.write_text(text)
    assert main(["run", str(cfg), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "train_files[0]" in err and "not strictly increasing at sample 30" in err


@pytest.mark.parametrize(
    "setting, message",
    [
        ('test_files=["data/dfki_pendulum/nope.csv"]', "not found"),
        ('model_selection=["delay+warp"]', "model_selection[0]"),
        ('effects=["delay", "delay"]', "effects"),
        ("recording_weights.nope=1.0", "recording_weights"),
        ("references.published.coulomb_scale=0.0", "coulomb_scale"),
        ("fixed.mll=0.3", "fixed.mll: unknown parameter 'mll'; allowed: J, ml, b, Fc, tau0"),
        ("fixed.ml=0.0", "fixed.ml: ml must be a finite number > 0"),
        (
            'model_selection=["gain|mll=0.3"]',
            "model_selection[0]: unknown parameter 'mll'; allowed: J, ml, b, Fc, tau0, gain",
        ),
        ('model_selection=["gain|ml"]', "model_selection[0]: 'ml' in 'gain|ml' is not name=value"),
        (
            'model_selection=["base@l1"]',
            "model_selection[0]: 'l1' after '@' in 'base@l1' is not a fitting choice; allowed: "
            "squared, all, huber, cauchy",
        ),
        ("disturbance_threshold=-1.0", "disturbance_threshold"),
        ("disturbance_duration=2.0", "disturbance_duration"),
        ('fitting="l1"', "fitting"),
    ],
)
def test_bad_settings_exit_2(tmp_path, capsys, setting, message):
    rc = main(
        [
            "run",
            str(REPO / "configs" / "identify_dfki_pendulum.toml"),
            "--out",
            str(tmp_path),
            "--set",
            setting,
        ]
    )
    assert rc == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_a_push_is_left_out_of_the_fit_and_of_the_second_score(tmp_path):
    """solve_ivp recordings at 200 Hz in encoder steps of 1 mrad; one of them pushed (a 3 N·m,
    150 ms half-sine its measured torque does not contain). The rule finds the push in the
    training data (those windows are left out of the fit, which stays at the truth) and in
    the held-out recording (the second score leaves those windows out); the clean recording
    has none. A Huber fit on every window is compared in the model-selection table, and
    cross-validation selects a variant and says why."""
    d = tmp_path / "recs"
    d.mkdir()
    push = (1.6, 0.15, 3.0)
    files = []
    for i, pushes in enumerate([(), (push,)]):
        t, q, qd, tau = ref.pendulum_recording(
            T=700, dt=0.005, seed=11 + i, amplitude=0.6, pushes=pushes, rtol=1e-10
        )
        files.append(_write(d / f"p{i}.csv", t, 0.001 * np.round(q / 0.001), qd, tau))
    cfg = _config(tmp_path, files, extra='model_selection = ["base@huber"]')
    run, m = _run(tmp_path, cfg, "--set", "filter_window=15")
    dist = m["disturbances"]
    assert dist["rule"] == dict(threshold=4.0, min_duration=0.05, filter_window=15, filter_order=3)
    ((span,),) = dist["training"]["p1"]["spans"].values()
    assert push[0] - 0.03 < span["start"] < span["end"] < push[0] + push[1] + 0.03
    assert dist["training"]["p1"]["windows_excluded"] >= 1
    assert dist["training"]["p0"]["windows_excluded"] == 0
    assert not dist["heldout"]["p0"]["spans"] and dist["heldout"]["p0"]["windows_flagged"] == 0
    ((span,),) = [dist["heldout"]["p1"]["spans"]]
    assert push[0] - 0.03 < span["start"] < push[0] + push[1] + 0.03
    assert dist["heldout"]["p1"]["windows_flagged"] >= 1
    und, raw = m["heldout_rmse_undisturbed"]["p1"], m["heldout_rmse"]["p1"]
    assert und["identified"] < 0.2 * raw["identified"]
    assert m["heldout_rmse_undisturbed"]["p0"] == m["heldout_rmse"]["p0"]
    # the fit on the pushed recording (predicting p0) stays at the truth
    for n, e in m["folds"]["p0"]["output_error"].items():
        assert abs(e["value"] / ref.PENDULUM[n] - 1) < 0.05, (n, e)
    row = m["model_selection"]["variant:base@huber"]
    assert row["loss"] == "huber" and row["disturbed_windows_left_out"] is False
    sel = m["selected_model"]
    assert sel["folds"] == ["p0", "p1"] and sel["variant"] in sel["within_tolerance"]
    assert sel["score"] <= 1.02 * sel["best_score"] and sel["variant"] in sel["why"]
    assert (run / "disturbances_p1.png").is_file()
