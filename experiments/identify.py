"""Identify inertia, damping and friction (equation error + multiple-shooting output error)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import rbx
from rbx.run import option
from rbx.systems import pendulum, planar_2r

from ._systems import SystemConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

_REPO = Path(__file__).resolve().parent.parent


@dataclasses.dataclass(frozen=True)
class Config:
    mode: str = option("synthetic", choices=("synthetic", "recordings"), doc="data source")
    system: SystemConfig = option(SystemConfig(), doc="truth (synthetic) or fixed values")
    initial: dict = option({}, doc="initial guesses by parameter name (default: system.params)")
    # recordings
    train_files: tuple[str, ...] = option((), doc="CSV recordings to fit (repo- or cwd-relative)")
    test_files: tuple[str, ...] = option((), doc="held-out CSVs; each fitted on train minus itself")
    references: dict = option({}, doc="reference parameter sets: name -> {param: value, ...}")
    # synthetic data
    duration: float = option(10.0, gt=0, doc="synthetic recording length [s]")
    sample_dt: float = option(0.005, gt=0, doc="synthetic sample interval [s]")
    time_jitter: float = option(0.1, ge=0, lt=0.5, doc="sample-time jitter, fraction of dt")
    position_noise: float = option(1e-3, ge=0, doc="σ of position noise [rad]")
    velocity_noise: float = option(0.02, ge=0, doc="σ of velocity noise [rad/s]")
    torque_amplitude: tuple[float, ...] = option((1.0,), gt=0, doc="per-joint amplitude [N·m]")
    frequencies: tuple[float, ...] = option((0.2, 0.45, 0.9, 1.7), gt=0, doc="sines [Hz]")
    # equation error
    filter_window: int = option(15, ge=5, doc="Savitzky–Golay window [samples, odd]")
    filter_order: int = option(3, ge=2, doc="Savitzky–Golay polynomial degree")
    filter_sweep: tuple[int, ...] = option((5, 9, 15, 25, 41, 61), ge=5, doc="windows to compare")
    ee_steps: int = option(200, ge=1, doc="equation-error optimiser iterations")
    ee_method: str = option("lbfgs", choices=("lbfgs", "adam", "gauss_newton"))
    # output error
    window: float = option(0.25, gt=0, doc="multiple-shooting window for the fit [s]")
    eval_window: float = option(0.25, gt=0, doc="prediction window for held-out RMSE [s]")
    substeps: int = option(2, ge=1, doc="integrator steps per sample interval")
    integrator: str = option("rk4", choices=("euler", "semi_implicit_euler", "verlet", "rk4"))
    initial_velocity: str = option("filtered", choices=("filtered", "measured"), doc="window q̇0")
    trim_factor: float = option(5.0, ge=0, doc="drop windows with RMSE > factor·median (0: off)")
    estimate_initial_states: bool = option(False, doc="also estimate each window's (q0, q̇0)")
    oe_method: str = option("gauss_newton", choices=("lbfgs", "adam", "gauss_newton"))
    oe_steps: int = option(15, ge=1, doc="output-error optimiser iterations")
    plot_windows: int = option(6, ge=1, doc="prediction windows drawn per test file")

    def __post_init__(self):
        if self.filter_window % 2 == 0 or any(w % 2 == 0 for w in self.filter_sweep):
            raise rbx.run.ConfigError("filter_window and filter_sweep must be odd")
        if self.filter_window <= self.filter_order:
            raise rbx.run.ConfigError("filter_window must exceed filter_order")
        if self.system.params.get("coulomb_velocity_scale", 0.0) <= 0:
            raise rbx.run.ConfigError(
                "system.params.coulomb_velocity_scale must be > 0 (smooth tanh Coulomb law)"
            )
        if self.mode == "recordings" and not (self.train_files and self.test_files):
            raise rbx.run.ConfigError("mode = 'recordings' needs train_files and test_files")


# ----------------------------------------------------------------- helpers


def _parameterization(cfg: Config, base):
    try:
        if cfg.system.kind == "pendulum":
            return pendulum.parameterization(base, initial=cfg.initial or None)
        return planar_2r.parameterization(base, initial=cfg.initial or None)
    except ValueError as e:
        raise rbx.run.ConfigError(f"initial: {e}") from e


def _resolve(path: str, key: str) -> Path:
    for p in (Path(path), Path.cwd() / path, _REPO / path):
        if p.is_file():
            return p
    raise rbx.run.ConfigError(f"{key}: recording {path!r} not found (relative to cwd or {_REPO})")


def _load(path: str, key: str, n_q: int, min_samples: int) -> rbx.identification.Recording:
    try:
        return rbx.identification.load_recording(
            _resolve(path, key), n_q=n_q, min_samples=min_samples
        )
    except rbx.identification.DataError as e:
        raise rbx.run.ConfigError(f"{key}: {e}") from e


def _reference_model(cfg: Config, base, param, name: str, table: dict):
    """System and params of a fixed reference set (pendulum: optional atan Coulomb law)."""
    table = dict(table)
    law = table.pop("coulomb_law", "tanh")
    scale = float(table.pop("coulomb_scale", 0.0))
    unknown = sorted(set(table) - set(param.names))
    if unknown:
        raise rbx.run.ConfigError(f"references.{name}: unknown parameter(s) {unknown}")
    theta = np.array(param.initial, float)
    for k, v in table.items():
        theta[param.names.index(k)] = float(v)
    params = param.to_params(jnp.asarray(theta))
    system = cfg.system.system
    if law == "atan":
        if cfg.system.kind != "pendulum":
            raise rbx.run.ConfigError(f"references.{name}: coulomb_law='atan' is pendulum-only")

        def gf(p, q, qd):
            del q
            return -p.damping * qd - p.coulomb_friction * jnp.arctan(scale * qd) - p.torque_offset

        system = system.replace(generalized_force=gf, name="pendulum_atan")
    elif law != "tanh":
        raise rbx.run.ConfigError(f"references.{name}.coulomb_law must be 'tanh' or 'atan'")
    return system, params, theta


def _synthetic(cfg: Config, key, truth, system):
    """Simulated recording: ZOH sum-of-sines torque, jittered sample times, noise."""
    n = system.n_q
    k1, k2, k3, k4 = jax.random.split(key, 4)
    N = int(round(cfg.duration / cfg.sample_dt))
    jit = cfg.time_jitter * cfg.sample_dt * jax.random.uniform(k1, (N + 1,), minval=-1, maxval=1)
    t = np.asarray(cfg.sample_dt * jnp.arange(N + 1) + jit.at[0].set(0.0))
    amp = np.broadcast_to(np.asarray(cfg.torque_amplitude), (n,))
    phase = np.asarray(jax.random.uniform(k2, (n, len(cfg.frequencies)), maxval=2 * np.pi))
    f = np.asarray(cfg.frequencies)
    tau = np.sum(np.sin(2 * np.pi * f[None, None, :] * t[:, None, None] + phase[None]), -1)
    tau = amp * tau / np.sqrt(len(f))
    q0 = np.zeros(n) if cfg.system.kind == "pendulum" else np.array([-np.pi / 2, 0.0])
    q, qd = rbx.identification.simulate_zoh(
        system, truth, jnp.asarray(q0), jnp.zeros(n), jnp.asarray(t), jnp.asarray(tau), substeps=8
    )
    qn = q + cfg.position_noise * jax.random.normal(k3, q.shape)
    qdn = qd + cfg.velocity_noise * jax.random.normal(k4, qd.shape)
    return rbx.identification.make_recording(
        t, np.asarray(qn), tau, np.asarray(qdn), name="synthetic"
    )


def _estimate_table(names, est) -> dict:
    lo, hi = rbx.identification.confidence_interval(est)
    return {
        n: {
            "value": float(est.theta[i]),
            "std_error": float(est.std_error[i]),
            "ci95": [float(lo[i]), float(hi[i])],
        }
        for i, n in enumerate(names)
    }


def _stack(datas):
    return rbx.identification.DerivativeData(
        *(
            np.concatenate([getattr(d, k) for d in datas])
            for k in rbx.identification.DerivativeData._fields
        )
    )


# ------------------------------------------------------------------ run


def run(cfg: Config, run: rbx.run.Run) -> dict:
    t_start = time.perf_counter()
    system = cfg.system.system
    base = cfg.system.build_params()
    param = _parameterization(cfg, base)
    names = param.names
    dtype = run.dtype
    oe_kw = dict(substeps=cfg.substeps, method=cfg.integrator)
    min_samples = max(cfg.filter_window + 2 * (cfg.filter_window // 2), 3)

    if cfg.mode == "synthetic":
        truth_theta = np.array(param.initial, float)
        # start from a perturbed point (1.5 × truth) unless initial guesses are given
        init = dict(
            zip(names, truth_theta * np.where(np.asarray(param.positive), 1.5, 1.0), strict=False)
        )
        init.update(cfg.initial or {})
        param_fit = rbx.identification.Parameterization(
            names,
            param.to_params,
            tuple(float(init[n]) if init[n] != 0 else 0.01 for n in names),
            param.positive,
        )
        rec = _synthetic(cfg, jax.random.PRNGKey(run.seed), base, system)
        train = {"synthetic": rec}
        folds = {"synthetic": ["synthetic"]}
        tests = {"synthetic": rec}
    else:
        param_fit = param
        truth_theta = None
        train = {
            Path(p).stem: _load(p, f"train_files[{i}]", system.n_q, min_samples)
            for i, p in enumerate(cfg.train_files)
        }
        tests = {
            Path(p).stem: _load(p, f"test_files[{i}]", system.n_q, min_samples)
            for i, p in enumerate(cfg.test_files)
        }
        folds = {}
        for name in tests:
            use = [k for k in train if k != name]
            if not use:
                raise rbx.run.ConfigError(
                    f"test_files: no training recording left when {name} is held out"
                )
            folds[name] = use

    # ---- windows and data checks (bad data -> ConfigError naming the file)
    def windows_of(rec, length):
        try:
            return rbx.identification.make_windows(
                rec,
                window=length,
                velocity=cfg.initial_velocity,
                filter_window=cfg.filter_window,
                filter_order=cfg.filter_order,
            )
        except rbx.identification.DataError as e:
            raise rbx.run.ConfigError(f"window/eval_window: {e}") from e

    fit_windows = {k: windows_of(r, cfg.window) for k, r in train.items()}
    eval_windows = {k: windows_of(r, cfg.eval_window) for k, r in tests.items()}

    def filtered(rec, window):
        try:
            return rbx.identification.differentiate(rec, window=window, order=cfg.filter_order)
        except rbx.identification.DataError as e:
            raise rbx.run.ConfigError(f"filter_window: {e}") from e

    # ---- one compiled output-error solver for every fold (zero-weight padding)
    fold_sets = {
        k: rbx.identification.concat_windows(*(fit_windows[u] for u in v)) for k, v in folds.items()
    }
    w_max = max(w.q.shape[0] for w in fold_sets.values())
    solve_oe = jax.jit(
        rbx.identification.output_error_solver(
            system,
            param_fit,
            substeps=cfg.substeps,
            integrator=cfg.integrator,
            estimate_initial_states=cfg.estimate_initial_states,
            method=cfg.oe_method,
            steps=cfg.oe_steps,
        )
    )
    th0 = jnp.asarray(param_fit.initial, dtype)
    fits, results = {}, {}
    prog = run.progress(len(folds), desc="identify", unit="fold")
    for test_name, use in folds.items():
        key = "+".join(use)
        if key in fits:
            results[test_name] = fits[key]
            prog.update()
            continue
        ee_data = _stack([filtered(train[u], cfg.filter_window) for u in use])
        ee = rbx.identification.fit_equation_error(
            system, param_fit, ee_data, method=cfg.ee_method, steps=cfg.ee_steps
        )
        ls, _, nonlin = rbx.identification.linear_least_squares(system, param_fit, ee_data)
        w = rbx.identification.pad_windows(fold_sets[test_name], w_max)
        w = rbx.identification.Windows(*(jnp.asarray(x, dtype) for x in w))
        # Output error starts from the configured guess or the equation-error estimate,
        # whichever predicts the training windows better (the latter is often much closer
        # on clean data and useless on real, quantised data).
        starts = {"initial": th0, "equation_error": jnp.asarray(ee.theta, dtype)}
        start_rmse = {
            k: float(rbx.identification.shooting_rmse(system, param_fit.to_params(v), w, **oe_kw))
            for k, v in starts.items()
        }
        start = min(
            start_rmse, key=lambda k: start_rmse[k] if np.isfinite(start_rmse[k]) else np.inf
        )
        oe = solve_oe(w, starts[start])
        dropped = 0
        if cfg.trim_factor > 0:
            w, drop = rbx.identification.trim_windows(
                system, param_fit.to_params(oe.theta), w, factor=cfg.trim_factor, **oe_kw
            )
            dropped = int(drop.sum())
            if dropped:
                oe = solve_oe(w, oe.theta)
        fits[key] = results[test_name] = dict(
            ee=ee,
            ls=np.asarray(ls),
            nonlin=float(nonlin),
            oe=oe,
            dropped=dropped,
            use=use,
            start=start,
        )
        prog.update()
    prog.close()
    fit_time = time.perf_counter() - t_start

    # ---- references and held-out predictions
    models = {}
    for name, table in cfg.references.items():
        if not isinstance(table, dict):
            raise rbx.run.ConfigError(f"references.{name}: expected a table")
        models[name] = _reference_model(cfg, base, param, name, table)
    heldout, heldout_med, per_fold = {}, {}, {}
    for test_name, res in results.items():
        if test_name not in tests:
            continue
        ew = eval_windows[test_name]
        sets = {"identified": (system, param_fit.to_params(res["oe"].theta))}
        sets["equation_error"] = (system, param_fit.to_params(res["ee"].theta))
        sets.update({k: (s, p) for k, (s, p, _) in models.items()})
        heldout[test_name] = {
            k: float(rbx.identification.shooting_rmse(s, p, ew, **oe_kw))
            for k, (s, p) in sets.items()
        }
        heldout_med[test_name] = {
            k: float(np.median(rbx.identification.window_rmse(s, p, ew, **oe_kw)))
            for k, (s, p) in sets.items()
        }
        per_fold[test_name] = dict(
            trained_on=res["use"],
            output_error=_estimate_table(names, res["oe"]),
            equation_error=_estimate_table(names, res["ee"]),
            linear_least_squares=dict(zip(names, map(float, res["ls"]), strict=False)),
            model_nonlinearity=res["nonlin"],
            windows_trimmed=res["dropped"],
            output_error_start=res["start"],
            oe_residual_rms=float(np.sqrt(res["oe"].cost)),
        )
        _plot_predictions(run, cfg, test_name, tests[test_name], ew, sets, oe_kw)

    # ---- filter-window sweep (equation error by linear LS) on the first fold
    first = next(iter(folds))
    sweep = {}
    for fw in cfg.filter_sweep:
        d = _stack([filtered(train[u], fw) for u in folds[first]])
        th, _, _ = rbx.identification.linear_least_squares(system, param_fit, d)
        p_ = param_fit.to_params(th)
        ok = bool(np.all(np.asarray(th)[np.asarray(param_fit.positive)] > 0))
        rm = (
            float(rbx.identification.shooting_rmse(system, p_, eval_windows[first], **oe_kw))
            if ok
            else None
        )
        sweep[str(fw)] = dict(theta=dict(zip(names, map(float, th), strict=False)), heldout_rmse=rm)
    _plot_sweep(run, cfg, names, sweep, truth_theta, first)

    res0 = results[first]
    _plot_torque_decomposition(
        run, cfg, system, param_fit, res0["oe"].theta, filtered(tests[first], cfg.filter_window)
    )
    _plot_estimates(run, names, fits, folds, truth_theta)
    _plot_identifiability(run, cfg, system, base, res0)
    est0 = res0["oe"]
    metrics = dict(
        mode=cfg.mode,
        parameter_names=list(names),
        fit_time_s=fit_time,
        folds=per_fold,
        correlation=np.asarray(est0.correlation).tolist(),
        relative_singular_values=(
            np.asarray(est0.singular_values) / float(est0.singular_values[0])
        ).tolist(),
        filter_sweep=sweep,
    )
    if cfg.mode == "recordings":
        metrics["heldout_rmse"] = heldout
        metrics["heldout_median_window_rmse"] = heldout_med
        metrics["references"] = {
            k: dict(zip(names, map(float, th), strict=False)) for k, (_, _, th) in models.items()
        }
    else:
        lo, hi = rbx.identification.confidence_interval(est0)
        metrics["truth"] = dict(zip(names, map(float, truth_theta), strict=False))
        metrics["inside_ci95"] = {
            n: bool(lo[i] <= truth_theta[i] <= hi[i]) for i, n in enumerate(names)
        }
        metrics["relative_error"] = {
            n: float(abs(est0.theta[i] - truth_theta[i]) / max(abs(truth_theta[i]), 1e-12))
            for i, n in enumerate(names)
        }
        metrics["prediction_rmse"] = heldout["synthetic"]
    run.save_json("estimates.json", per_fold)
    run.log(f"fit (data load to estimates) took {fit_time:.1f} s")
    return metrics


# ----------------------------------------------------------------- figures


def _plot_predictions(run, cfg, test_name, rec, ew, sets, oe_kw):
    n_w = ew.q.shape[0]
    errs = {
        k: np.asarray(rbx.identification.window_rmse(s, p, ew, **oe_kw))
        for k, (s, p) in sets.items()
    }
    pick = np.unique(np.linspace(0, n_w - 1, min(cfg.plot_windows, n_w)).astype(int))
    n = rec.n_q
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    ax = axes[0]
    ax.plot(rec.t, rec.q[:, 0], color="0.6", lw=1, label="measured")
    fixed = dict(identified="C0", equation_error="C4", published="C3", nominal="C2")
    others = iter(c for c in (f"C{i}" for i in range(10)) if c not in fixed.values())
    colors = {k: fixed.get(k) or next(others) for k in sets}
    residuals = {}
    q_lo, q_hi = float(np.min(rec.q[:, 0])), float(np.max(rec.q[:, 0]))
    pad = 0.25 * max(q_hi - q_lo, 1e-3)
    for k, (s, p) in sets.items():
        q, _ = rbx.identification.shooting_predictions(s, p, ew, **oe_kw)
        q = np.asarray(q)
        for j, wi in enumerate(pick):
            ax.plot(
                ew.t[wi],
                q[wi, :, 0],
                color=colors[k],
                lw=1.4,
                label=k if j == 0 else None,
            )
        res = (q - np.asarray(ew.q))[:, :, 0]
        residuals[k] = res
        axes[1].plot(
            np.asarray(ew.t).ravel(),
            res.ravel(),
            ".",
            ms=1.5,
            color=colors[k],
            label=f"{k} (RMSE {np.sqrt(np.mean(res**2)):.3g} rad)",
        )
    ax.set_ylim(q_lo - pad, q_hi + pad)  # diverging predictions leave the frame
    ax.set_ylabel(r"$q_1$ [rad]")
    ax.set_title(
        f"{test_name}: {cfg.eval_window:g} s predictions from measured states "
        f"({len(pick)} of {n_w} windows shown)" + ("" if n == 1 else ", joint 1")
    )
    ax.legend(fontsize=8, ncol=2)
    best = min(residuals, key=lambda k: float(np.mean(residuals[k] ** 2)))
    spread = float(np.percentile(np.abs(residuals[best]), 99)) or 1e-3
    axes[1].set_ylim(-3 * spread, 3 * spread)  # the best model's 99th percentile, ×3
    axes[1].set_ylabel(r"$q_{sim} - q_{meas}$ [rad]")
    axes[1].set_xlabel("time [s]")
    axes[1].set_title("prediction residuals (all windows)")
    axes[1].legend(fontsize=8, markerscale=6)
    for a in axes:
        a.grid(alpha=0.3)
    run.save_figure(fig, f"predictions_{test_name}.png")
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for k, e in errs.items():
        ax.semilogy(np.asarray(ew.t[:, 0]), e, "o-", ms=3, color=colors[k], label=k)
    ax.set_xlabel("window start [s]")
    ax.set_ylabel("window RMSE [rad]")
    ax.set_title(f"{test_name}: per-window prediction error")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    run.save_figure(fig, f"window_rmse_{test_name}.png")


def _plot_sweep(run, cfg, names, sweep, truth, fold):
    fws = [int(k) for k in sweep]
    th = np.array([[sweep[str(f)]["theta"][n] for n in names] for f in fws])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ref = (
        truth
        if truth is not None
        else th[fws.index(cfg.filter_window)]
        if cfg.filter_window in fws
        else th[-1]
    )
    for i, n in enumerate(names):
        axes[0].plot(fws, th[:, i] / (ref[i] if ref[i] != 0 else 1.0), "o-", label=n)
    axes[0].set_xscale("log")
    axes[0].set_xlabel("Savitzky–Golay window [samples]")
    axes[0].set_ylabel(
        "estimate / " + ("truth" if truth is not None else f"value at W={cfg.filter_window}")
    )
    axes[0].set_title("equation-error (linear LS) estimates vs filter window")
    axes[0].legend(fontsize=8)
    rm = [sweep[str(f)]["heldout_rmse"] for f in fws]
    axes[1].plot(
        [f for f, r in zip(fws, rm, strict=False) if r is not None],
        [r for r in rm if r is not None],
        "o-",
    )
    axes[1].set_xscale("log")
    axes[1].set_xlabel("Savitzky–Golay window [samples]")
    axes[1].set_ylabel(f"{cfg.eval_window:g} s prediction RMSE [rad]")
    axes[1].set_title(f"prediction on {fold} with the LS estimate")
    for a in axes:
        a.grid(alpha=0.3)
    run.save_figure(fig, "filter_window_sweep.png")


def _plot_torque_decomposition(run, cfg, system, param, theta, d):
    """τ = M q̈ + (C q̇ + G) − Q_nc split by parameter group (regressor columns × θ)."""
    Y = np.asarray(rbx.identification.regressor(system, param, theta, d.q, d.qd, d.qdd))[:, 0, :]
    th = np.asarray(theta)
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(d.t, d.tau[:, 0], color="0.6", lw=1.2, label="measured τ (SG-smoothed)")
    labels = {
        "J": "inertia J q̈",
        "ml": "gravity ml g sin q",
        "b": "viscous b q̇",
        "Fc": "Coulomb F_c tanh(q̇/v_s)",
        "tau0": "offset τ₀",
    }
    for i, n in enumerate(param.names):
        ax.plot(d.t, Y[:, i] * th[i], lw=1, label=labels.get(n, n))
    ax.plot(d.t, Y @ th + 0 * d.t, "k--", lw=0.8, label="model total")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque, joint 1 [N·m]")
    ax.set_title("torque decomposition of the identified model")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    run.save_figure(fig, "torque_decomposition.png")


def _plot_estimates(run, names, fits, folds, truth):
    fig, ax = plt.subplots(figsize=(9, 4))
    keys = list(dict.fromkeys("+".join(v) for v in folds.values()))
    x = np.arange(len(names))
    for j, k in enumerate(keys):
        est = fits[k]["oe"]
        ref = truth if truth is not None else np.asarray(est.theta)
        sc = np.where(np.abs(ref) > 0, np.abs(ref), 1.0)
        lo, hi = rbx.identification.confidence_interval(est)
        th = np.asarray(est.theta)
        ax.errorbar(
            x + 0.15 * j,
            th / sc,
            yerr=1.96 * np.asarray(est.std_error) / sc,
            fmt="o",
            capsize=3,
            label=f"output error, fit on {k} (95 % CI)",
        )
        ee = fits[k]["ee"]
        ax.plot(x + 0.15 * j + 0.05, np.asarray(ee.theta) / sc, "x", label=f"equation error, {k}")
    if truth is not None:
        ax.plot(x, np.sign(truth), "k_", ms=20, mew=2, label="truth")
    ax.set_xticks(x, names)
    ax.set_ylabel("estimate / " + ("|truth|" if truth is not None else "|output-error estimate|"))
    ax.set_title("identified parameters with Gauss–Newton 95 % intervals")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    run.save_figure(fig, "estimates.png")


def _plot_identifiability(run, cfg, system, base, res):
    est = res["oe"]
    s = np.asarray(est.singular_values) / float(est.singular_values[0])
    corr = np.asarray(est.correlation)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    axes[0].semilogy(np.arange(1, len(s) + 1), s, "o-")
    axes[0].set_xlabel("index")
    axes[0].set_ylabel("σ_i / σ_1 of J·diag|θ|")
    axes[0].set_title("identifiability (output-error Jacobian)")
    axes[0].grid(alpha=0.3)
    im = axes[1].imshow(corr, vmin=-1, vmax=1, cmap="RdBu_r")
    n = corr.shape[0]
    axes[1].set_xticks(range(n))
    axes[1].set_yticks(range(n))
    axes[1].set_title("parameter correlation")
    fig.colorbar(im, ax=axes[1])
    run.save_figure(fig, "identifiability.png")
