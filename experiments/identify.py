"""Identify inertia, friction and actuator effects from recordings (equation error + multiple
shooting output error), with leave-one-recording-out evaluation and model selection."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.run import option

from . import _identify_figures
from ._systems import SystemConfig

_REPO = Path(__file__).resolve().parent.parent
EFFECTS = ("gain", "offset", "recording_offsets", "delay", "lag", "stribeck", "coulomb_asymmetry")
# Measured by benchmarks/precision.py against float64 (identify_dfki_pendulum).
FLOAT32_CAVEAT = (
    "float32 output-error fits are inaccurate: on the DFKI recordings the damping and torque "
    "offset estimates came out up to 5x off the float64 ones (52 of 207 metrics beyond 1e-3)"
)


def _check_variant(spec: str, key: str) -> tuple[tuple[str, ...], dict]:
    """``"delay+lag"`` → (effects, {}); ``"gain|ml=0.273"`` → (("gain",), {"ml": 0.273})."""
    effects, _, held = spec.partition("|")
    parts = () if effects == "base" else tuple(effects.split("+"))
    bad = [p for p in parts if p not in EFFECTS]
    if bad or len(set(parts)) != len(parts):
        raise rbx.run.ConfigError(
            f"{key}: {spec!r} is not 'base' or effects joined by '+' (each once) from {EFFECTS},"
            " optionally followed by '|name=value,...' (parameters held fixed)"
        )
    fixed = {}
    for item in filter(None, held.split(",")):
        name, eq, value = (x.strip() for x in item.partition("="))
        try:
            v = float(value)
        except ValueError:
            eq = ""
        if not eq or not name or name in fixed or not np.isfinite(v):
            raise rbx.run.ConfigError(
                f"{key}: {item!r} in {spec!r} is not name=value (a finite number, each name once)"
            )
        fixed[name] = v
    if held and not fixed:
        raise rbx.run.ConfigError(f"{key}: nothing after '|' in {spec!r} (expected name=value)")
    return parts, fixed


@dataclasses.dataclass(frozen=True)
class Config:
    mode: str = option("synthetic", choices=("synthetic", "recordings"), doc="data source")
    system: SystemConfig = option(SystemConfig(), doc="truth (synthetic) or fixed values")
    initial: dict = option({}, doc="initial guesses by parameter name (default: see docs)")
    # recordings
    train_files: tuple[str, ...] = option((), doc="CSV recordings to fit (repo- or cwd-relative)")
    test_files: tuple[str, ...] = option(
        (), doc="held-out CSVs, each fitted on train_files minus itself (default: train_files)"
    )
    recording_weights: dict = option({}, doc="weight of each recording's windows, by file stem")
    joint_fit: bool = option(False, doc="also fit on every train file and report it")
    references: dict = option({}, doc="reference parameter sets: name -> {param: value, ...}")
    # model: actuator and sensor effects, and the variants compared
    effects: tuple[str, ...] = option((), doc=f"effects of the identified model, from {EFFECTS}")
    fixed: dict = option({}, doc="identified model's parameters held, not fitted: name -> value")
    model_selection: tuple[str, ...] = option(
        (),
        doc="model variants compared: 'base' or effects joined by '+', e.g. 'delay+lag', "
        "optionally with held parameters, e.g. 'gain|ml=0.273'",
    )
    delay_history: float = option(0.05, gt=0, le=1.0, doc="torque kept before a window [s]")
    # synthetic data
    duration: float = option(10.0, gt=0, doc="synthetic recording length [s]")
    sample_dt: float = option(0.005, gt=0, doc="synthetic sample interval [s]")
    time_jitter: float = option(0.1, ge=0, lt=0.5, doc="sample-time jitter, fraction of dt")
    position_noise: float = option(1e-3, ge=0, doc="σ of position noise [rad]")
    velocity_noise: float = option(0.02, ge=0, doc="σ of velocity noise [rad/s]")
    torque_amplitude: tuple[float, ...] = option((1.0,), gt=0, doc="per-joint amplitude [N·m]")
    frequencies: tuple[float, ...] = option((0.2, 0.45, 0.9, 1.7), gt=0, doc="sines [Hz]")
    start_perturbation: float = option(
        0.3, ge=0, lt=0.9, doc="synthetic start: every parameter off the truth by ±(1 ± ⅓)×this"
    )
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
    oe_steps: int = option(
        15,
        ge=1,
        doc="output-error optimiser iterations (gauss_newton: the most, it stops when converged)",
    )
    plot_windows: int = option(6, ge=1, doc="prediction windows drawn per test file")

    def __post_init__(self):
        self.system.require("identify", "parameterization", "hanging_configuration")
        if self.filter_window % 2 == 0 or any(w % 2 == 0 for w in self.filter_sweep):
            raise rbx.run.ConfigError("filter_window and filter_sweep must be odd")
        if self.filter_window <= self.filter_order:
            raise rbx.run.ConfigError("filter_window must exceed filter_order")
        if self.system.params.get("coulomb_velocity_scale", 0.0) <= 0:
            raise rbx.run.ConfigError(
                "system.params.coulomb_velocity_scale must be > 0 (smooth tanh Coulomb law)"
            )
        if self.mode == "recordings" and not self.train_files:
            raise rbx.run.ConfigError("mode = 'recordings' needs train_files")
        for i, v in enumerate(self.model_selection):
            _check_variant(v, f"model_selection[{i}]")
        if self.effects:
            _check_variant("+".join(self.effects), "effects")
        for k, v in self.fixed.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise rbx.run.ConfigError(f"fixed.{k}: must be a finite number, got {v!r}")
        for k, v in self.recording_weights.items():
            if not isinstance(v, int | float) or not (np.isfinite(v) and v >= 0):
                raise rbx.run.ConfigError(
                    f"recording_weights.{k}: must be a finite number >= 0, got {v!r}"
                )


# ------------------------------------------------------------ model and data


class Model(NamedTuple):
    """The system, its fixed params, its base parameterisation and (synthetic) the truth."""

    system: rbx.System
    base: object
    param: rbx.identification.Parameterization
    truth: np.ndarray | None


def _system_param(cfg: Config, base, names=None, initial=None):
    module = cfg.system.module
    kw = {} if names is None else dict(names=names)
    try:
        return module.parameterization(base, initial=initial or None, **kw)
    except ValueError as e:
        raise rbx.run.ConfigError(f"initial: {e}") from e


def _perturbed_start(param, truth: np.ndarray, cfg: Config, seed: int) -> tuple[float, ...]:
    """Every parameter off the truth by a seed-determined ±(0.67…1.33)·perturbation."""
    rng = np.random.default_rng(seed)
    u = cfg.start_perturbation * rng.uniform(2 / 3, 4 / 3, truth.shape)
    sign = rng.choice([-1.0, 1.0], truth.shape)
    scale = np.maximum(np.abs(truth), np.asarray(param.scale))
    start = np.where(param.positive, truth * (1 + sign * u), truth + sign * u * scale)
    start = np.where(np.asarray(param.positive) & ~(start > 0), scale * 0.1, start)
    out = dict(zip(param.names, map(float, start), strict=True))
    unknown = sorted(set(cfg.initial) - set(param.names))
    if unknown:
        raise rbx.run.ConfigError(f"initial: unknown parameter(s) {unknown}")
    out.update({k: float(v) for k, v in cfg.initial.items()})
    return tuple(out[n] for n in param.names)


def _model(cfg: Config, seed: int) -> Model:
    system, base = cfg.system.system, cfg.system.build_params()
    if cfg.mode == "recordings":
        return Model(system, base, _system_param(cfg, base, initial=cfg.initial), None)
    plain = _system_param(cfg, base)
    truth_d = cfg.system.module.base_parameters(base)
    truth = np.array([truth_d[n] for n in plain.names])
    start = _perturbed_start(plain, truth, cfg, seed)
    param = rbx.identification.Parameterization(
        plain.names, plain.to_params, start, plain.positive, plain.scale
    )
    return Model(system, base, param, truth)


def _resolve(path: str, key: str) -> Path:
    for p in (Path(path), Path.cwd() / path, _REPO / path):
        if p.is_file():
            return p
    raise rbx.run.ConfigError(f"{key}: recording {path!r} not found (relative to cwd or {_REPO})")


def _load(cfg: Config, key: str, files, n_q: int) -> dict:
    min_samples = max(cfg.filter_window + 2 * (cfg.filter_window // 2), 3)
    out = {}
    for i, p in enumerate(files):
        try:
            rec = rbx.identification.load_recording(
                _resolve(p, f"{key}[{i}]"), n_q=n_q, min_samples=min_samples
            )
        except rbx.identification.DataError as e:
            raise rbx.run.ConfigError(f"{key}[{i}]: {e}") from e
        if rec.name in out:
            raise rbx.run.ConfigError(f"{key}[{i}]: a second recording named {rec.name!r}")
        out[rec.name] = rec
    return out


def _synthetic(cfg: Config, key, model: Model):
    """Simulated recording: ZOH sum-of-sines torque, jittered sample times, noise."""
    n = model.system.n_q
    k1, k2, k3, k4 = jax.random.split(key, 4)
    N = int(round(cfg.duration / cfg.sample_dt))
    jit = cfg.time_jitter * cfg.sample_dt * jax.random.uniform(k1, (N + 1,), minval=-1, maxval=1)
    t = np.asarray(cfg.sample_dt * jnp.arange(N + 1) + jit.at[0].set(0.0))
    amp = np.broadcast_to(np.asarray(cfg.torque_amplitude), (n,))
    phase = np.asarray(jax.random.uniform(k2, (n, len(cfg.frequencies)), maxval=2 * np.pi))
    f = np.asarray(cfg.frequencies)
    tau = np.sum(np.sin(2 * np.pi * f[None, None, :] * t[:, None, None] + phase[None]), -1)
    tau = amp * tau / np.sqrt(len(f))
    q0 = np.asarray(cfg.system.module.hanging_configuration(model.base), float)
    q, qd = rbx.identification.simulate_zoh(
        model.system,
        model.base,
        jnp.asarray(q0),
        jnp.zeros(n),
        jnp.asarray(t),
        jnp.asarray(tau),
        substeps=8,
    )
    qn = q + cfg.position_noise * jax.random.normal(k3, q.shape)
    qdn = qd + cfg.velocity_noise * jax.random.normal(k4, qd.shape)
    return rbx.identification.make_recording(
        t, np.asarray(qn), tau, np.asarray(qdn), name="synthetic"
    )


def _recordings(cfg: Config, model: Model, seed: int) -> tuple[dict, dict]:
    if cfg.mode == "synthetic":
        rec = _synthetic(cfg, jax.random.PRNGKey(seed), model)
        return {"synthetic": rec}, {"synthetic": rec}
    n_q = model.system.n_q
    train = _load(cfg, "train_files", cfg.train_files, n_q)
    tests = _load(cfg, "test_files", cfg.test_files, n_q) if cfg.test_files else dict(train)
    unknown = sorted(set(cfg.recording_weights) - set(train))
    if unknown:
        raise rbx.run.ConfigError(f"recording_weights: no train file named {unknown}")
    return train, tests


def _folds(cfg: Config, train: dict, tests: dict) -> dict[str, tuple[str, ...]]:
    """Each test recording → the training recordings of its fit (train minus itself)."""
    if cfg.mode == "synthetic":
        return {"synthetic": ("synthetic",)}
    folds = {}
    for name in tests:
        use = tuple(k for k in train if k != name)
        if not use:
            raise rbx.run.ConfigError(
                f"test_files: no training recording left when {name} is held out"
            )
        folds[name] = use
    return folds


# ------------------------------------------------------------------ variants


class Variant(NamedTuple):
    """A model variant: its effects, its held parameters and θ = (system, effects) of the
    free ones (``n_system`` system entries first)."""

    name: str
    effects: tuple[str, ...]
    param: rbx.identification.Parameterization
    n_system: int
    fixed: dict = {}


def _held(variant: Variant, fixed: dict, key: str) -> Variant:
    """The variant with the entries of ``fixed`` held at their values (config key ``key``)."""
    if not fixed:
        return variant
    names = variant.param.names
    for k in fixed:
        if k not in names:
            raise rbx.run.ConfigError(
                f"{key}: unknown parameter {k!r}; allowed: {', '.join(names)}"
            )
    try:
        param = rbx.identification.fix_parameters(variant.param, fixed)
    except ValueError as e:
        raise rbx.run.ConfigError(f"{key}: {e}") from e
    n_sys = sum(n not in fixed for n in names[: variant.n_system])
    return variant._replace(param=param, n_system=n_sys, fixed=dict(fixed))


def _variant(cfg: Config, model: Model, name: str, effects, recordings) -> Variant:
    """The pendulum's own τ₀ is dropped when an offset effect takes its place."""
    param = model.param
    if "tau0" in param.names and {"offset", "recording_offsets"} & set(effects):
        names = tuple(n for n in param.names if n != "tau0")
        idx = [param.names.index(n) for n in names]
        sub = _system_param(cfg, model.base, names=names)
        param = rbx.identification.Parameterization(
            names,
            sub.to_params,
            tuple(param.initial[i] for i in idx),
            sub.positive,
            tuple(param.scale[i] for i in idx),
        )
    if not effects:
        return Variant(name, (), param, param.size)
    opts = rbx.identification.EffectOptions(
        **{e: True for e in effects},
        velocity_scale=float(cfg.system.params["coulomb_velocity_scale"]),
    )
    full = rbx.identification.with_effects(
        param, opts, n_q=model.system.n_q, recordings=tuple(recordings)
    )
    return Variant(name, tuple(effects), full, param.size)


def _variants(cfg: Config, model: Model, recordings) -> dict[str, Variant]:
    ident = _variant(cfg, model, "identified", cfg.effects, recordings)
    for k, v in cfg.fixed.items():  # each on its own first, so an error names its key
        _held(ident, {k: v}, f"fixed.{k}")
    out = {"identified": _held(ident, cfg.fixed, "fixed")}
    for i, spec in enumerate(cfg.model_selection):
        key = f"model_selection[{i}]"
        effects, fixed = _check_variant(spec, key)
        v = _variant(cfg, model, f"variant:{spec}", effects, recordings)
        out[v.name] = _held(v, fixed, key)
    return out


def _for_evaluation(params):
    """Held-out recordings have no offset of their own: use the training recordings' mean."""
    if not isinstance(params, rbx.identification.ModelParams):
        return params
    e = params.effects
    if e.recording_offset is None:
        return params
    mean = jnp.mean(e.recording_offset, 0)
    off = mean if e.offset is None else e.offset + mean
    return params._replace(effects=e._replace(offset=off, recording_offset=None))


# --------------------------------------------------------------------- fits


class Fit(NamedTuple):
    """One model fitted on one set of training recordings."""

    variant: str
    trained_on: tuple[str, ...]
    estimate: rbx.identification.Estimate
    start: str
    windows: rbx.identification.Windows
    dropped: int


class EquationErrorFit(NamedTuple):
    estimate: rbx.identification.Estimate
    linear_ls: np.ndarray
    nonlinearity: float


def _windows(cfg: Config, recs: dict, use, length: float, *, history: float):
    ws = []
    for name in use:
        try:
            ws.append(
                rbx.identification.make_windows(
                    recs[name],
                    window=length,
                    velocity=cfg.initial_velocity,
                    filter_window=cfg.filter_window,
                    filter_order=cfg.filter_order,
                    history=history,
                    weight=float(cfg.recording_weights.get(name, 1.0)),
                )
            )
        except rbx.identification.DataError as e:
            raise rbx.run.ConfigError(f"window/eval_window: {e}") from e
    return rbx.identification.concat_windows(*ws)


def _filtered(cfg: Config, rec, window: int):
    try:
        return rbx.identification.differentiate(rec, window=window, order=cfg.filter_order)
    except rbx.identification.DataError as e:
        raise rbx.run.ConfigError(f"filter_window: {e}") from e


def _stacked(cfg: Config, recs: dict, use, window: int):
    ds = [_filtered(cfg, recs[u], window) for u in use]
    fields = rbx.identification.DerivativeData._fields
    return rbx.identification.DerivativeData(
        *(np.concatenate([getattr(d, k) for d in ds]) for k in fields)
    )


def _equation_error(cfg: Config, model: Model, recs: dict, use) -> EquationErrorFit:
    data = _stacked(cfg, recs, use, cfg.filter_window)
    ee = rbx.identification.fit_equation_error(
        model.system, model.param, data, method=cfg.ee_method, steps=cfg.ee_steps
    )
    ls, _, nonlin = rbx.identification.linear_least_squares(model.system, model.param, data)
    return EquationErrorFit(ee, np.asarray(ls), float(nonlin))


def _solver(cfg: Config, model: Model, variant: Variant):
    return rbx.identification.output_error_solver(
        model.system,
        variant.param,
        substeps=cfg.substeps,
        integrator=cfg.integrator,
        estimate_initial_states=cfg.estimate_initial_states,
        method=cfg.oe_method,
        steps=cfg.oe_steps,
    )


def _oe_kw(cfg: Config) -> dict:
    return dict(substeps=cfg.substeps, method=cfg.integrator)


def _output_error(cfg, model, variant, solve, windows, ee: EquationErrorFit, use) -> Fit:
    """Start from the better of the configured guess and the equation-error estimate
    (often much closer on clean data, useless on quantised real data); trim; refit."""
    p, ns = variant.param, variant.n_system
    tail = jnp.asarray(p.initial[ns:], windows.q.dtype)
    sys_names = p.names[:ns]
    ee_sys = [float(ee.estimate.theta[model.param.names.index(n)]) for n in sys_names]
    starts = {
        "initial": jnp.asarray(p.initial, windows.q.dtype),
        "equation_error": jnp.concatenate([jnp.asarray(ee_sys, windows.q.dtype), tail]),
    }
    rmse = {
        k: float(
            rbx.identification.shooting_rmse(model.system, p.to_params(v), windows, **_oe_kw(cfg))
        )
        for k, v in starts.items()
    }
    start = min(rmse, key=lambda k: rmse[k] if np.isfinite(rmse[k]) else np.inf)
    est = solve(windows, starts[start])
    dropped = 0
    if cfg.trim_factor > 0:
        windows, drop = rbx.identification.trim_windows(
            model.system, p.to_params(est.theta), windows, factor=cfg.trim_factor, **_oe_kw(cfg)
        )
        dropped = int(drop.sum())
        if dropped:
            est = solve(windows, est.theta)
    return Fit(variant.name, tuple(use), est, start, windows, dropped)


# ------------------------------------------------------------------ compute


class IdentifyResult(NamedTuple):
    """Everything ``summarize`` and ``figures`` need.

    Attributes:
        cfg, model: the configuration and the model.
        variants: name → :class:`Variant` ("identified" first).
        folds: test recording → its training recordings.
        equation_error: "+"-joined training set → :class:`EquationErrorFit`.
        fits: (variant, "+"-joined training set) → :class:`Fit`.
        joint: the fits on every training recording (``joint_fit``), by variant.
        tests: test recordings; eval_windows: their evaluation windows.
        models: test → model name → (system, params) used for its prediction.
        predictions: test → model name → predicted q, ``(W, K + 1, n)``.
        references: reference name → θ.
        sweep: filter window → {theta, heldout_rmse}.
        fit_time: seconds from data load to the last estimate.
    """

    cfg: Config
    model: Model
    variants: dict
    folds: dict
    equation_error: dict
    fits: dict
    joint: dict
    tests: dict
    eval_windows: dict
    models: dict
    predictions: dict
    references: dict
    sweep: dict
    fit_time: float


def _reference_model(cfg: Config, model: Model, name: str, table: dict):
    """System and params of a fixed reference set (pendulum: optional atan Coulomb law)."""
    if not isinstance(table, dict):
        raise rbx.run.ConfigError(f"references.{name}: expected a table")
    table = dict(table)
    law = table.pop("coulomb_law", "tanh")
    scale = table.pop("coulomb_scale", None)
    param = model.param
    unknown = sorted(set(table) - set(param.names))
    if unknown:
        raise rbx.run.ConfigError(f"references.{name}: unknown parameter(s) {unknown}")
    theta = np.array(param.initial, float)
    for k, v in table.items():
        theta[param.names.index(k)] = float(v)
    params = param.to_params(jnp.asarray(theta))
    system = model.system
    if law == "atan":
        make = getattr(cfg.system.module, "atan_friction_system", None)
        if make is None:
            raise rbx.run.ConfigError(
                f"references.{name}: coulomb_law='atan' needs "
                f"rbx.systems.{cfg.system.kind}.atan_friction_system (the pendulum has it)"
            )
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
            raise rbx.run.ConfigError(
                f"references.{name}.coulomb_scale: coulomb_law='atan' needs a scale > 0 "
                f"[s/rad], got {scale!r}"
            )
        system = make(float(scale))
    elif law != "tanh":
        raise rbx.run.ConfigError(f"references.{name}.coulomb_law must be 'tanh' or 'atan'")
    return system, params, theta


def _common_shape(sets) -> tuple[int, int, int]:
    sets = [rbx.identification.complete_windows(w) for w in sets]
    return (
        max(w.q.shape[0] for w in sets),
        max(w.q.shape[1] for w in sets),
        max(w.history_t.shape[1] for w in sets),
    )


def _fit_all(cfg, model, variants, train, training_sets, dtype, progress):
    """Fit every variant on every training set, one compiled solver per variant."""
    history = cfg.delay_history if any("delay" in v.effects for v in variants.values()) else 0.0
    raw = {
        k: _windows(cfg, train, use, cfg.window, history=history)
        for k, use in training_sets.items()
    }
    W, K1, H = _common_shape(raw.values())
    ws = {
        k: rbx.identification.complete_windows(
            rbx.identification.pad_windows(w, W, n_samples=K1, n_history=H), dtype=dtype
        )
        for k, w in raw.items()
    }
    ws = {k: rbx.identification.Windows(*(jnp.asarray(x) for x in w)) for k, w in ws.items()}
    ee = {k: _equation_error(cfg, model, train, use) for k, use in training_sets.items()}
    fits = {}
    for v in variants.values():
        solve = jax.jit(_solver(cfg, model, v))
        for k, use in training_sets.items():
            fits[(v.name, k)] = _output_error(cfg, model, v, solve, ws[k], ee[k], use)
            if progress is not None:
                progress.update()
    return ee, fits


def _predict(cfg, system, params, windows):
    q, _ = rbx.identification.shooting_predictions(system, params, windows, **_oe_kw(cfg))
    return np.asarray(q)


def _filter_sweep(cfg, model, train, use, eval_windows):
    sweep = {}
    for fw in cfg.filter_sweep:
        d = _stacked(cfg, train, use, fw)
        th, _, _ = rbx.identification.linear_least_squares(model.system, model.param, d)
        ok = bool(np.all(np.asarray(th)[np.asarray(model.param.positive)] > 0))
        rm = None
        if ok:
            p_ = model.param.to_params(th)
            rm = float(
                rbx.identification.shooting_rmse(model.system, p_, eval_windows, **_oe_kw(cfg))
            )
        sweep[str(fw)] = dict(
            theta=dict(zip(model.param.names, map(float, th), strict=True)), heldout_rmse=rm
        )
    return sweep


def compute(cfg: Config, ctx: rbx.run.Context | None = None):
    """Load or simulate the data, fit every variant per fold, predict the held-out recordings."""
    ctx = rbx.run.Context() if ctx is None else ctx
    dtype, seed, log = ctx.dtype, ctx.seed, ctx.log
    t_start = time.perf_counter()
    model = _model(cfg, seed)
    train, tests = _recordings(cfg, model, seed)
    folds = _folds(cfg, train, tests)
    variants = _variants(cfg, model, list(train))
    sets = {"+".join(use): use for use in folds.values()}
    if cfg.joint_fit:
        sets.setdefault("+".join(train), tuple(train))
    bar = (
        ctx.progress(len(sets) * len(variants), desc="identify", unit="fit")
        if ctx.progress
        else None
    )
    ee, fits = _fit_all(cfg, model, variants, train, sets, dtype, bar)
    if bar is not None:
        bar.close()
    fit_time = time.perf_counter() - t_start
    refs = {k: _reference_model(cfg, model, k, t) for k, t in cfg.references.items()}
    eval_windows = {
        k: _windows(cfg, tests, (k,), cfg.eval_window, history=cfg.delay_history) for k in folds
    }
    models, preds = {}, {}
    for test, use in folds.items():
        key = "+".join(use)
        m = {
            v: (
                model.system,
                _for_evaluation(variants[v].param.to_params(fits[(v, key)].estimate.theta)),
            )
            for v in variants
        }
        m["equation_error"] = (model.system, model.param.to_params(ee[key].estimate.theta))
        m.update({k: (s, p) for k, (s, p, _) in refs.items()})
        models[test] = m
        preds[test] = {k: _predict(cfg, s, p, eval_windows[test]) for k, (s, p) in m.items()}
    first = next(iter(folds))
    sweep = _filter_sweep(cfg, model, train, folds[first], eval_windows[first])
    joint = {}
    if cfg.joint_fit:
        jk = "+".join(train)
        joint = {v: fits[(v, jk)] for v in variants}
    if log is not None:
        log(f"fit (data load to estimates) took {fit_time:.1f} s")
    return IdentifyResult(
        cfg,
        model,
        variants,
        folds,
        ee,
        fits,
        joint,
        tests,
        eval_windows,
        models,
        preds,
        {k: th for k, (_, _, th) in refs.items()},
        sweep,
        fit_time,
    )


# ---------------------------------------------------------------- summarize


def _rmse(pred, windows, per_window=False):
    w = rbx.identification.complete_windows(windows)
    m = np.asarray(w.mask)[:, 1:]
    se = np.sum((pred[:, 1:] - np.asarray(w.q)[:, 1:]) ** 2, axis=2)
    n = pred.shape[2]
    with np.errstate(invalid="ignore", over="ignore"):
        if per_window:
            return np.sqrt(np.sum(m * se, 1) / (n * np.maximum(m.sum(1), 1)))
        return float(np.sqrt(np.sum(np.where(m > 0, se, 0.0)) / (n * m.sum())))


def _worst_window(pred, windows) -> dict:
    """The held-out window of largest error: its start [s], RMSE [rad] and share of Σ e²."""
    w = rbx.identification.complete_windows(windows)
    m = np.asarray(w.mask)[:, 1:]
    se = np.sum((pred[:, 1:] - np.asarray(w.q)[:, 1:]) ** 2, axis=2)
    with np.errstate(invalid="ignore", over="ignore"):
        per = np.sum(np.where(m > 0, se, 0.0), 1)  # Σ_k e² of each window
        i = int(np.nanargmax(np.where(np.isfinite(per), per, np.inf)))
        share = float(per[i] / np.sum(per)) if np.all(np.isfinite(per)) else 1.0
    rmse = _rmse(pred, windows, per_window=True)
    return dict(start_time=float(np.asarray(w.t)[i, 0]), rmse=float(rmse[i]), share=share)


def estimate_table(names, est) -> dict:
    lo, hi = rbx.identification.confidence_interval(est)
    return {
        n: {
            "value": float(est.theta[i]),
            "std_error": float(est.std_error[i]),
            "ci95": [float(lo[i]), float(hi[i])],
        }
        for i, n in enumerate(names)
    }


def _criteria(cfg, r: IdentifyResult, fit: Fit) -> dict:
    """AIC/BIC of a fit, with its nuisance initial states counted."""
    n_extra = 0
    if cfg.estimate_initial_states:
        n_extra = int(np.sum(np.asarray(fit.windows.weight) > 0)) * 2 * r.model.system.n_q
    return rbx.identification.information_criteria(fit.estimate, n_extra=n_extra)


def _named(names, theta) -> dict:
    return dict(zip(names, map(float, np.asarray(theta)), strict=True))


def _model_selection(r: IdentifyResult) -> dict:
    out = {}
    for name, v in r.variants.items():
        held = {t: _rmse(r.predictions[t][name], r.eval_windows[t]) for t in r.folds}
        med = {
            t: float(np.median(_rmse(r.predictions[t][name], r.eval_windows[t], True)))
            for t in r.folds
        }
        row = dict(
            effects=list(v.effects),
            fixed=dict(v.fixed),
            n_parameters=v.param.size,
            heldout_rmse=held,
            heldout_median_window_rmse=med,
            mean_heldout_rmse=float(np.mean(list(held.values()))),
            criteria_by_fold={
                t: _criteria(r.cfg, r, r.fits[(name, "+".join(u))]) for t, u in r.folds.items()
            },
            estimate_by_fold={
                t: _named(v.param.names, r.fits[(name, "+".join(u))].estimate.theta)
                for t, u in r.folds.items()
            },
        )
        if r.joint:
            row["joint_criteria"] = _criteria(r.cfg, r, r.joint[name])
        out[name] = row
    return out


def _fold_summary(r: IdentifyResult, test: str, use) -> dict:
    key = "+".join(use)
    fit = r.fits[("identified", key)]
    ee = r.equation_error[key]
    names = r.model.param.names
    return dict(
        trained_on=list(use),
        output_error=estimate_table(r.variants["identified"].param.names, fit.estimate),
        equation_error=estimate_table(names, ee.estimate),
        linear_least_squares=dict(zip(names, map(float, ee.linear_ls), strict=True)),
        model_nonlinearity=ee.nonlinearity,
        windows_trimmed=fit.dropped,
        output_error_start=fit.start,
        oe_residual_rms=float(np.sqrt(fit.estimate.cost)),
    )


def summarize(r: IdentifyResult) -> dict:
    cfg = r.cfg
    ident = r.variants["identified"]
    names = ident.param.names
    est0 = r.fits[("identified", "+".join(next(iter(r.folds.values()))))].estimate
    heldout = {
        t: {k: _rmse(p, r.eval_windows[t]) for k, p in pr.items()}
        for t, pr in r.predictions.items()
    }
    median = {
        t: {k: float(np.median(_rmse(p, r.eval_windows[t], True))) for k, p in pr.items()}
        for t, pr in r.predictions.items()
    }
    metrics = dict(
        mode=cfg.mode,
        parameter_names=list(names),
        effects=list(cfg.effects),
        fixed=dict(ident.fixed),
        fit_time_s=r.fit_time,
        folds={t: _fold_summary(r, t, u) for t, u in r.folds.items()},
        correlation=np.asarray(est0.correlation).tolist(),
        relative_singular_values=(
            np.asarray(est0.singular_values) / float(est0.singular_values[0])
        ).tolist(),
        filter_sweep=r.sweep,
    )
    if len(r.variants) > 1:
        metrics["model_selection"] = _model_selection(r)
    if r.joint:
        fit = r.joint["identified"]
        metrics["joint"] = dict(
            trained_on=list(fit.trained_on),
            output_error=estimate_table(names, fit.estimate),
            windows_trimmed=fit.dropped,
            criteria=_criteria(cfg, r, fit),
        )
    if cfg.mode == "recordings":
        metrics["heldout_rmse"] = heldout
        metrics["heldout_median_window_rmse"] = median
        metrics["heldout_worst_window"] = {
            t: {k: _worst_window(p, r.eval_windows[t]) for k, p in pr.items()}
            for t, pr in r.predictions.items()
        }
        metrics["references"] = {
            k: dict(zip(r.model.param.names, map(float, th), strict=True))
            for k, th in r.references.items()
        }
        return metrics
    truth = dict(zip(r.model.param.names, map(float, r.model.truth), strict=True))
    lo, hi = rbx.identification.confidence_interval(est0)
    fitted = {n: i for i, n in enumerate(names) if n in truth}  # the system's parameters
    metrics["truth"] = truth
    metrics["start"] = dict(
        zip(r.model.param.names, map(float, r.model.param.initial), strict=True)
    )
    metrics["inside_ci95"] = {n: bool(lo[i] <= truth[n] <= hi[i]) for n, i in fitted.items()}
    metrics["relative_error"] = {
        n: float(abs(est0.theta[i] - truth[n]) / max(abs(truth[n]), 1e-12))
        for n, i in fitted.items()
    }
    metrics["prediction_rmse"] = heldout["synthetic"]
    return metrics


# ---------------------------------------------------------------------- run


def figures(r: IdentifyResult, run: rbx.run.Run):
    """The figures of :mod:`experiments._identify_figures` and estimates.json (each fold's
    estimates and errors)."""
    metrics = summarize(r)
    _identify_figures.all_figures(r, run, metrics.get("model_selection"))
    run.save_json("estimates.json", metrics["folds"])
