"""Figures of the identify experiment (predictions, estimates, identifiability, ablation)."""

from __future__ import annotations

import matplotlib
import numpy as np

import rbx

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

_FIXED = dict(identified="C0", equation_error="C4", published="C3", nominal="C2")


def _colors(keys):
    others = iter(c for c in (f"C{i}" for i in range(10)) if c not in _FIXED.values())
    return {k: _FIXED.get(k) or next(others, "0.3") for k in keys}


def _window_errors(pred, windows):
    w = rbx.identification.complete_windows(windows)
    m = np.asarray(w.mask)[:, 1:]
    se = np.sum((pred[:, 1:] - np.asarray(w.q)[:, 1:]) ** 2, axis=2)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.sqrt(np.sum(m * se, 1) / (pred.shape[2] * np.maximum(m.sum(1), 1)))


def predictions_figure(r, test: str):
    """Measured q with the models' window predictions, and their residuals."""
    rec, ew, preds = r.tests[test], r.eval_windows[test], r.predictions[test]
    n_w = ew.q.shape[0]
    pick = np.unique(np.linspace(0, n_w - 1, min(r.cfg.plot_windows, n_w)).astype(int))
    colors = _colors(preds)
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    axes[0].plot(rec.t, rec.q[:, 0], color="0.6", lw=1, label="measured")
    mask = np.asarray(rbx.identification.complete_windows(ew).mask) > 0
    res = {}
    for k, q in preds.items():
        for j, wi in enumerate(pick):
            m = mask[wi]
            axes[0].plot(
                ew.t[wi][m], q[wi, m, 0], color=colors[k], lw=1.4, label=k if j == 0 else None
            )
        res[k] = (q - np.asarray(ew.q))[:, :, 0][mask]
        axes[1].plot(
            np.asarray(ew.t)[mask],
            res[k],
            ".",
            ms=1.5,
            color=colors[k],
            label=f"{k} (RMSE {np.sqrt(np.mean(res[k] ** 2)):.3g} rad)",
        )
    q_lo, q_hi = float(np.min(rec.q[:, 0])), float(np.max(rec.q[:, 0]))
    pad = 0.25 * max(q_hi - q_lo, 1e-3)
    axes[0].set_ylim(q_lo - pad, q_hi + pad)  # diverging predictions leave the frame
    axes[0].set_ylabel(r"$q_1$ [rad]")
    axes[0].set_title(
        f"{test}: {r.cfg.eval_window:g} s predictions from measured states "
        f"({len(pick)} of {n_w} windows shown)"
    )
    axes[0].legend(fontsize=8, ncol=2)
    finite = {k: v for k, v in res.items() if np.all(np.isfinite(v))}
    best = min(finite or res, key=lambda k: float(np.mean(res[k] ** 2)))
    spread = float(np.nanpercentile(np.abs(res[best]), 99)) or 1e-3
    axes[1].set_ylim(-3 * spread, 3 * spread)  # the best model's 99th percentile, ×3
    axes[1].set_ylabel(r"$q_{sim} - q_{meas}$ [rad]")
    axes[1].set_xlabel("time [s]")
    axes[1].set_title("prediction residuals (all windows)")
    axes[1].legend(fontsize=8, markerscale=6)
    for a in axes:
        a.grid(alpha=0.3)
    return fig


def window_rmse_figure(r, test: str):
    ew, preds = r.eval_windows[test], r.predictions[test]
    colors = _colors(preds)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for k, q in preds.items():
        ax.semilogy(
            np.asarray(ew.t[:, 0]), _window_errors(q, ew), "o-", ms=3, color=colors[k], label=k
        )
    ax.set_xlabel("window start [s]")
    ax.set_ylabel("window RMSE [rad]")
    ax.set_title(f"{test}: per-window prediction error")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def sweep_figure(r):
    cfg, names, sweep, truth = r.cfg, r.model.param.names, r.sweep, r.model.truth
    fws = [int(k) for k in sweep]
    th = np.array([[sweep[str(f)]["theta"][n] for n in names] for f in fws])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    if truth is not None:
        ref = truth
    else:
        ref = th[fws.index(cfg.filter_window)] if cfg.filter_window in fws else th[-1]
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
        [f for f, v in zip(fws, rm, strict=True) if v is not None],
        [v for v in rm if v is not None],
        "o-",
    )
    axes[1].set_xscale("log")
    axes[1].set_xlabel("Savitzky–Golay window [samples]")
    axes[1].set_ylabel(f"{cfg.eval_window:g} s prediction RMSE [rad]")
    axes[1].set_title(f"prediction on {next(iter(r.folds))} with the LS estimate")
    for a in axes:
        a.grid(alpha=0.3)
    return fig


def torque_decomposition_figure(r):
    """τ = M q̈ + (C q̇ + G) − Q_nc split by parameter group (regressor columns × θ)."""
    test, use = next(iter(r.folds.items()))
    param, system = r.model.param, r.model.system
    theta = r.equation_error["+".join(use)].estimate.theta
    fit = r.fits[("identified", "+".join(use))].estimate.theta
    ident = r.variants["identified"].param
    held = r.variants["identified"].fixed
    for i, n in enumerate(param.names):  # the output-error values where the model has them
        if n in ident.names:
            theta = theta.at[i].set(fit[ident.names.index(n)])
        elif n in held:
            theta = theta.at[i].set(held[n])
    d = rbx.identification.differentiate(
        r.tests[test], window=r.cfg.filter_window, order=r.cfg.filter_order
    )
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
    ax.plot(d.t, Y @ th, "k--", lw=0.8, label="model total")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque, joint 1 [N·m]")
    ax.set_title(f"torque decomposition of the identified model on {test} (rigid-body part)")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    return fig


def estimates_figure(r):
    names = r.variants["identified"].param.names
    truth = r.model.truth
    fig, ax = plt.subplots(figsize=(max(9, 0.8 * len(names)), 4))
    x = np.arange(len(names))
    keys = list(dict.fromkeys(k for (v, k) in r.fits if v == "identified"))
    for j, k in enumerate(keys):
        est = r.fits[("identified", k)].estimate
        th = np.asarray(est.theta)
        ref = th.copy()
        if truth is not None:
            for n, v in zip(r.model.param.names, truth, strict=True):
                if n in names:
                    ref[names.index(n)] = v
        sc = np.where(np.abs(ref) > 0, np.abs(ref), 1.0)
        ax.errorbar(
            x + 0.15 * j,
            th / sc,
            yerr=1.96 * np.asarray(est.std_error) / sc,
            fmt="o",
            capsize=3,
            label=f"output error, fit on {k} (95 % CI)",
        )
        ee = np.asarray(r.equation_error[k].estimate.theta)
        ee_x = [i for i, n in enumerate(names) if n in r.model.param.names]
        ee_v = [ee[r.model.param.names.index(names[i])] / sc[i] for i in ee_x]
        ax.plot(np.asarray(ee_x) + 0.15 * j + 0.05, ee_v, "x", label=f"equation error, {k}")
    if truth is not None:
        tx = [names.index(n) for n in r.model.param.names if n in names]
        tv = [np.sign(v) for n, v in zip(r.model.param.names, truth, strict=True) if n in names]
        ax.plot(tx, tv, "k_", ms=20, mew=2, label="truth")
    ax.set_xticks(x, names, rotation=30)
    ax.set_ylabel("estimate / " + ("|truth|" if truth is not None else "|output-error estimate|"))
    ax.set_title("identified parameters with Gauss–Newton 95 % intervals")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def identifiability_figure(r):
    use = next(iter(r.folds.values()))
    est = r.fits[("identified", "+".join(use))].estimate
    names = r.variants["identified"].param.names
    s = np.asarray(est.singular_values) / float(est.singular_values[0])
    corr = np.asarray(est.correlation)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    axes[0].semilogy(np.arange(1, len(s) + 1), s, "o-")
    axes[0].set_xlabel("index")
    axes[0].set_ylabel("σ_i / σ_1 of J·diag|θ|")
    axes[0].set_title("identifiability (output-error Jacobian)")
    axes[0].grid(alpha=0.3)
    im = axes[1].imshow(corr, vmin=-1, vmax=1, cmap="RdBu_r")
    axes[1].set_xticks(range(len(names)), names, rotation=60, fontsize=7)
    axes[1].set_yticks(range(len(names)), names, fontsize=7)
    axes[1].set_title("parameter correlation")
    fig.colorbar(im, ax=axes[1])
    return fig


def ablation_figure(r, selection: dict):
    """Held-out RMSE of every model variant on every held-out recording (+ references)."""
    tests = list(r.folds)
    rows = list(selection)
    refs = [k for k in r.predictions[tests[0]] if k in r.references]
    fig, ax = plt.subplots(figsize=(max(8, 0.9 * (len(rows) + len(refs))), 4.5))
    width = 0.8 / max(len(tests), 1)
    labels = [k.removeprefix("variant:") for k in rows] + refs
    for j, t in enumerate(tests):
        vals = [selection[k]["heldout_rmse"][t] for k in rows]
        vals += [
            float(np.sqrt(np.nanmean(_window_errors(r.predictions[t][k], r.eval_windows[t]) ** 2)))
            for k in refs
        ]
        ax.bar(np.arange(len(labels)) + j * width, vals, width, label=t)
    ax.set_xticks(
        np.arange(len(labels)) + 0.4 - width / 2, labels, rotation=30, ha="right", fontsize=8
    )
    ax.set_yscale("log")
    ax.set_ylabel(f"held-out {r.cfg.eval_window:g} s prediction RMSE [rad]")
    ax.set_title("model selection: held-out error of each variant (leave-one-recording-out)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    return fig


def disturbances_figure(r, test: str):
    """A recording, its disturbed spans, and the torque its motion needs vs the measured one."""
    det = r.heldout_detections[test]
    d = det.recordings[test]
    rec = r.tests[test]
    n = d.needed.shape[1]
    fig, axes = plt.subplots(1 + n, 1, figsize=(11, 3 + 2.5 * n), sharex=True)
    axes[0].plot(rec.t, rec.q, color="0.3", lw=1)
    axes[0].set_ylabel("q [rad]")
    band = d.threshold
    for j in range(n):
        ax = axes[1 + j]
        ax.plot(d.t, d.needed[:, j], color="C3", lw=1, label="needed: ID(q, q̇, q̈; θ)")
        ax.plot(d.t, d.measured[:, j], color="C0", lw=1, label="measured τ")
        lo, hi = d.centre[j] - band * d.scale[j], d.centre[j] + band * d.scale[j]
        ax.fill_between(
            d.t,
            d.measured[:, j] + lo,
            d.measured[:, j] + hi,
            color="C0",
            alpha=0.15,
            lw=0,
            label=f"measured + c ± {band:g} s (s = {d.scale[j]:.3g} N·m)",
        )
        ax.set_ylabel(f"τ_{j + 1} [N·m]")
        ax.legend(loc="lower left", fontsize=8)
    for ax in axes:
        for a, b, _ in d.spans:
            ax.axvspan(a, b, color="C1", alpha=0.3, lw=0)
    n_flag = int(np.sum(r.disturbed[test]))
    axes[0].set_title(
        f"{test}: {len(d.spans)} disturbance(s) shaded, {n_flag} of "
        f"{r.disturbed[test].shape[0]} prediction windows flagged\n(torque imbalance beyond "
        f"{band:g} robust σ for ≥ {1e3 * d.min_duration:g} ms; model fitted on the training data)"
    )
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def all_figures(r, run, selection: dict | None = None):
    for test in r.folds:
        run.save_figure(predictions_figure(r, test), f"predictions_{test}.png")
        run.save_figure(window_rmse_figure(r, test), f"window_rmse_{test}.png")
        if test in r.heldout_detections:
            run.save_figure(disturbances_figure(r, test), f"disturbances_{test}.png")
    run.save_figure(sweep_figure(r), "filter_window_sweep.png")
    run.save_figure(torque_decomposition_figure(r), "torque_decomposition.png")
    run.save_figure(estimates_figure(r), "estimates.png")
    run.save_figure(identifiability_figure(r), "identifiability.png")
    if selection:
        run.save_figure(ablation_figure(r, selection), "model_selection.png")
    plt.close("all")
