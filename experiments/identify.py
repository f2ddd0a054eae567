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


FITTING = ("squared", "all", "huber", "cauchy")
"""Fitting choices: least squares with the disturbed windows left out ('squared'), least
squares on every window ('all'), a robust loss on every window ('huber', 'cauchy'). The
identified model's is ``fitting``; a variant's follows '@' (without one, ``fitting``)."""


def _check_variant(spec: str, key: str) -> tuple[tuple[str, ...], dict, str]:
    """``"delay+lag"`` → (effects, {}, ""); ``"gain|ml=0.273"`` → (("gain",), {"ml": 0.273},
    ""); ``"base@huber"`` → ((), {}, "huber")."""
    body, at, fitting = spec.partition("@")
    if at and fitting not in FITTING:
        raise rbx.run.ConfigError(
            f"{key}: {fitting!r} after '@' in {spec!r} is not a fitting choice; allowed: "
            f"{', '.join(FITTING)}"
        )
    effects, _, held = body.partition("|")
    parts = () if effects == "base" else tuple(effects.split("+"))
    bad = [p for p in parts if p not in EFFECTS]
    if bad or len(set(parts)) != len(parts):
        raise rbx.run.ConfigError(
            f"{key}: {spec!r} is not 'base' or effects joined by '+' (each once) from {EFFECTS},"
            " optionally followed by '|name=value,...' (parameters held fixed) and '@' with "
            f"one of {FITTING}"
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
    return parts, fixed, fitting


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
        "optionally with held parameters, e.g. 'gain|ml=0.273', and a fitting choice after "
        "'@' (squared, all, huber, cauchy), e.g. 'base@huber'",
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
    substeps: int = option(2, ge=1, doc="integrator steps per sample interval (at least)")
    max_step: float = option(
        0.0025,
        ge=0,
        doc="more substeps where the median sample interval / substeps exceeds this [s] (0: off)",
    )
    integrator: str = option("rk4", choices=("euler", "semi_implicit_euler", "verlet", "rk4"))
    initial_velocity: str = option("filtered", choices=("filtered", "measured"), doc="window q̇0")
    trim_factor: float = option(5.0, ge=0, doc="drop windows with RMSE > factor·median (0: off)")
    disturbance_threshold: float = option(
        4.0,
        ge=0,
        doc="z*: a disturbance is a torque imbalance beyond z* robust σ (0: no detection)",
    )
    disturbance_duration: float = option(
        0.05, ge=0, le=1.0, doc="shortest disturbance: z* exceeded this long without a break [s]"
    )
    fitting: str = option(
        "squared",
        choices=FITTING,
        doc="identified model's fit: least squares without the disturbed windows ('squared'),"
        " on every window ('all'), or a robust loss on every window ('huber', 'cauchy')",
    )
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
    fitting: str = "squared"  # one of FITTING

    @property
    def loss(self) -> str:
        """The fit's loss: a robust one, or least squares ('squared', 'all')."""
        return "squared" if self.fitting == "all" else self.fitting

    @property
    def exclude(self) -> bool:
        """Whether the disturbed windows are left out of the fit (a robust loss takes
        the place of leaving them out)."""
        return self.fitting == "squared"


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
    out = {"identified": _held(ident, cfg.fixed, "fixed")._replace(fitting=cfg.fitting)}
    for i, spec in enumerate(cfg.model_selection):
        key = f"model_selection[{i}]"
        effects, fixed, fitting = _check_variant(spec, key)
        v = _variant(cfg, model, f"variant:{spec}", effects, recordings)
        out[v.name] = _held(v, fixed, key)._replace(fitting=fitting or cfg.fitting)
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
    excluded: int = 0  # windows left out as disturbed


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


def _solver(cfg: Config, model: Model, variant: Variant, substeps: int):
    return rbx.identification.output_error_solver(
        model.system,
        variant.param,
        substeps=substeps,
        integrator=cfg.integrator,
        estimate_initial_states=cfg.estimate_initial_states,
        method=cfg.oe_method,
        steps=cfg.oe_steps,
        loss=variant.loss,
    )


def _substeps(cfg: Config, *window_sets) -> int:
    """``substeps``, raised until the median sample interval of the windows is cut into
    steps of at most ``max_step`` (a coarse recording, a stiff smooth Coulomb law)."""
    if not cfg.max_step > 0:
        return cfg.substeps
    dts = []
    for w in window_sets:
        w = rbx.identification.complete_windows(w)
        m = np.asarray(w.mask)[:, 1:] > 0
        dts.append(np.diff(np.asarray(w.t), axis=1)[m & (np.asarray(w.weight)[:, None] > 0)])
    dts = np.concatenate(dts)
    if dts.size == 0:
        return cfg.substeps
    return max(cfg.substeps, int(np.ceil(float(np.median(dts)) / cfg.max_step - 1e-6)))


def _oe_kw(cfg: Config, substeps: int) -> dict:
    return dict(substeps=substeps, method=cfg.integrator)


def _output_error(
    cfg, model, variant, solve, windows, ee: EquationErrorFit, use, substeps, exclude=None
):
    """Start from the better of the configured guess and the equation-error estimate
    (often much closer on clean data, useless on quantised real data); trim; refit.
    ``exclude``: windows (``(W,)`` bool) left out from the start (disturbed)."""
    excluded = 0
    if exclude is not None and variant.exclude and np.any(exclude):
        weight = jnp.where(jnp.asarray(exclude), 0.0, windows.weight)
        excluded = int(np.sum(np.asarray(exclude) & (np.asarray(windows.weight) > 0)))
        windows = windows._replace(weight=weight.astype(windows.weight.dtype))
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
            rbx.identification.shooting_rmse(
                model.system, p.to_params(v), windows, **_oe_kw(cfg, substeps)
            )
        )
        for k, v in starts.items()
    }
    start = min(rmse, key=lambda k: rmse[k] if np.isfinite(rmse[k]) else np.inf)
    est = solve(windows, starts[start])
    dropped = 0
    if cfg.trim_factor > 0:
        windows, drop = rbx.identification.trim_windows(
            model.system,
            p.to_params(est.theta),
            windows,
            factor=cfg.trim_factor,
            **_oe_kw(cfg, substeps),
        )
        dropped = int(drop.sum())
        if dropped:
            est = solve(windows, est.theta)
    return Fit(variant.name, tuple(use), est, start, windows, dropped, excluded)


class Detection(NamedTuple):
    """The disturbance rule applied with one fit: its centre and scale (from the fit's
    training recordings) and each examined recording's disturbances."""

    centre: np.ndarray
    scale: np.ndarray
    recordings: dict  # name -> rbx.identification.Disturbances


def _detect(cfg, model, params, recs: dict, names, scale_from=None) -> Detection:
    """The rule on ``names`` with the model ``params``; centre and scale from the
    recordings themselves or from ``scale_from`` (a training set's :class:`Detection`)."""
    system = model.system
    if scale_from is not None:  # a held-out recording: no offset of its own
        params = _for_evaluation(params)
    kw = dict(filter_window=cfg.filter_window, filter_order=cfg.filter_order)
    if scale_from is None:
        parts = [
            rbx.identification.torque_imbalance(system, params, recs[n], recording=i, **kw)
            for i, n in enumerate(names)
        ]
        c, s = rbx.identification.imbalance_scale([need - meas for _, need, meas in parts])
    else:
        c, s = scale_from.centre, scale_from.scale
    found = {
        n: rbx.identification.detect_disturbances(
            system,
            params,
            recs[n],
            centre=c,
            scale=s,
            threshold=cfg.disturbance_threshold,
            min_duration=cfg.disturbance_duration,
            recording=0 if scale_from is not None else i,
            **kw,
        )
        for i, n in enumerate(names)
    }
    return Detection(c, s, found)


def _flags(windows, detection: Detection, names) -> np.ndarray:
    return rbx.identification.disturbed_windows(windows, [detection.recordings[n] for n in names])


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
        detections: training set → :class:`Detection` (the rule with its identified fit).
        heldout_detections: test → :class:`Detection` of the held-out recording (the
            fold's identified model, the training set's centre and scale).
        disturbed: test → its evaluation windows that overlap a disturbance, ``(W,)``.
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
    detections: dict
    heldout_detections: dict
    disturbed: dict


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
    """Fit every variant on every training set, one compiled solver per variant.

    With the disturbance rule on, the first variant's fit on each set (the identified
    model) decides which of that set's windows are disturbed; every variant that
    leaves them out is fitted without them, the identified model refitted."""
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
    fits, detections, flags = {}, {}, {}
    sub = _substeps(cfg, *ws.values())
    for v in variants.values():
        solve = jax.jit(_solver(cfg, model, v, sub))
        for k, use in training_sets.items():
            fit = _output_error(cfg, model, v, solve, ws[k], ee[k], use, sub, flags.get(k))
            if cfg.disturbance_threshold > 0 and k not in detections:
                params = v.param.to_params(fit.estimate.theta)
                detections[k] = _detect(cfg, model, params, train, use)
                flags[k] = _flags(ws[k], detections[k], use)
                if v.exclude and np.any(flags[k]):
                    fit = _output_error(cfg, model, v, solve, ws[k], ee[k], use, sub, flags[k])
            fits[(v.name, k)] = fit
            if progress is not None:
                progress.update()
    return ee, fits, detections


def _predict(cfg, system, params, windows, shape=None):
    """Predictions ``(W, K + 1, n)``; with ``shape`` = (W', K' + 1, H') the windows are
    padded to it first, so every held-out recording shares one compiled simulation."""
    kw = _oe_kw(cfg, _substeps(cfg, windows))
    W, K1 = np.shape(windows.q)[:2]
    if shape is not None:
        windows = rbx.identification.pad_windows(
            windows, shape[0], n_samples=shape[1], n_history=shape[2]
        )
    q, _ = rbx.identification.shooting_predictions(system, params, windows, **kw)
    return np.asarray(q)[:W, :K1]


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
                rbx.identification.shooting_rmse(
                    model.system, p_, eval_windows, **_oe_kw(cfg, _substeps(cfg, eval_windows))
                )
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
    refs = {k: _reference_model(cfg, model, k, t) for k, t in cfg.references.items()}
    sets = {"+".join(use): use for use in folds.values()}
    if cfg.joint_fit:
        sets.setdefault("+".join(train), tuple(train))
    bar = (
        ctx.progress(len(sets) * len(variants), desc="identify", unit="fit")
        if ctx.progress
        else None
    )
    ee, fits, detections = _fit_all(cfg, model, variants, train, sets, dtype, bar)
    if bar is not None:
        bar.close()
    fit_time = time.perf_counter() - t_start
    eval_windows = {
        k: _windows(cfg, tests, (k,), cfg.eval_window, history=cfg.delay_history) for k in folds
    }
    shape = _common_shape(eval_windows.values())
    models, preds, heldout_detections, disturbed = {}, {}, {}, {}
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
        preds[test] = {k: _predict(cfg, s, p, eval_windows[test], shape) for k, (s, p) in m.items()}
        if key in detections:
            det = _detect(cfg, model, m["identified"][1], tests, (test,), detections[key])
            heldout_detections[test] = det
            disturbed[test] = _flags(eval_windows[test], det, (test,))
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
        detections,
        heldout_detections,
        disturbed,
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


def _undisturbed(r: IdentifyResult, test: str, pred):
    """(pred, windows) of the held-out windows no disturbance overlaps (all, rule off)."""
    w = rbx.identification.complete_windows(r.eval_windows[test])
    keep = ~r.disturbed.get(test, np.zeros(w.q.shape[0], bool))
    return pred[keep], rbx.identification.Windows(*(np.asarray(x)[keep] for x in w))


def _undisturbed_rmse(r: IdentifyResult, test: str, pred, per_window=False):
    p, w = _undisturbed(r, test, pred)
    if p.shape[0] == 0:
        return None
    return _rmse(p, w, per_window)


def _disturbance_summary(r: IdentifyResult) -> dict:
    """The rule, the training windows it left out and the held-out spans it found."""
    cfg = r.cfg

    def spans(det: Detection) -> dict:
        return {
            n: [dict(start=a, end=b, peak_imbalance=pk) for a, b, pk in d.spans]
            for n, d in det.recordings.items()
        }

    training = {}
    for key, det in r.detections.items():
        fit = r.fits[("identified", key)]
        training[key] = dict(
            centre=np.asarray(det.centre).tolist(),
            scale=np.asarray(det.scale).tolist(),
            spans=spans(det),
            windows_excluded=fit.excluded,
        )
    heldout = {}
    for test, det in r.heldout_detections.items():
        d = det.recordings[test]
        heldout[test] = dict(
            spans=spans(det)[test],
            windows_flagged=int(np.sum(r.disturbed[test])),
            n_windows=int(r.disturbed[test].shape[0]),
            largest_imbalance=float(np.max(np.abs(d.imbalance))),
            largest_measured_torque=float(np.max(np.abs(d.measured))),
        )
    return dict(
        rule=dict(
            threshold=cfg.disturbance_threshold,
            min_duration=cfg.disturbance_duration,
            filter_window=cfg.filter_window,
            filter_order=cfg.filter_order,
        ),
        training=training,
        heldout=heldout,
    )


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
        und = {t: _undisturbed_rmse(r, t, r.predictions[t][name]) for t in r.folds}
        row = dict(
            effects=list(v.effects),
            fixed=dict(v.fixed),
            loss=v.loss,
            disturbed_windows_left_out=v.exclude and bool(r.detections),
            n_parameters=v.param.size,
            heldout_rmse=held,
            heldout_median_window_rmse=med,
            heldout_rmse_undisturbed=und,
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
        row["fitting"] = v.fitting
        row["unbounded_parameters"] = _unbounded(r, name, v)
        out[name] = row
    return out


SELECTION_TOLERANCE = 0.02
"""A variant is as good as the best when its score is within 2 % of the best one's."""


def _unbounded(r: IdentifyResult, name: str, v: Variant) -> list[str]:
    """Parameters of the variant with an unbounded standard error in any of its fits (the
    data do not determine them: Gauss–Newton's information is singular there)."""
    fits = [r.fits[(name, "+".join(u))] for u in r.folds.values()]
    if r.joint:
        fits.append(r.joint[name])
    bad = np.zeros(v.param.size, bool)
    for fit in fits:
        bad |= ~np.isfinite(np.asarray(fit.estimate.std_error))
    return [n for n, b in zip(v.param.names, bad, strict=True) if b]


def _selected(r: IdentifyResult, table: dict) -> dict | None:
    """The variant cross-validation selects: the simplest (fewest parameters, then least
    squares before a robust loss) whose mean held-out RMSE over the cross-validation folds
    (each training recording predicted by a fit on the others), with the disturbed windows
    left out, is within 2 % of the best. Recordings outside the training set never vote;
    a variant with a parameter the data leave undetermined (:func:`_unbounded`) is not
    selectable."""
    trained = {n for use in r.folds.values() for n in use}
    cv = [t for t in r.folds if t in trained]
    if not cv:
        return None
    score, unbounded = {}, {}
    for name, row in table.items():
        held = row["heldout_rmse_undisturbed"] if r.detections else row["heldout_rmse"]
        vals = [held[t] for t in cv]
        if row["unbounded_parameters"]:
            unbounded[name] = row["unbounded_parameters"]
        elif all(v is not None and np.isfinite(v) for v in vals):
            score[name] = float(np.mean(vals))
    if not score:
        return None
    best = min(score, key=score.get)
    near = [k for k in score if score[k] <= (1 + SELECTION_TOLERANCE) * score[best]]

    def simplicity(k):  # fewer parameters, then least squares, then the lower score (to
        # 0.1 %; equal ones keep the table's order, the identified model first)
        return (
            table[k]["n_parameters"],
            table[k]["loss"] != "squared",
            round(score[k] / score[best], 3),
        )

    pick = min(near, key=simplicity)
    metric = "held-out RMSE, disturbed windows left out" if r.detections else "held-out RMSE"
    skipped = "".join(
        f"; {k} is not selectable: the data leave {', '.join(v)} undetermined (unbounded "
        "standard errors)"
        for k, v in unbounded.items()
    )
    return dict(
        variant=pick,
        fitting=table[pick]["fitting"],
        not_selectable=unbounded,
        score=score[pick],
        best=best,
        best_score=score[best],
        within_tolerance=sorted(near, key=score.get),
        scores=score,
        folds=cv,
        why=(
            f"lowest mean {metric} over the folds {', '.join(cv)} is {best} "
            f"({score[best]:.4g} rad); {pick} ({score[pick]:.4g} rad, "
            f"{table[pick]['n_parameters']} parameters, fitting '{table[pick]['fitting']}') "
            f"is the simplest within {SELECTION_TOLERANCE:.0%} of it{skipped}"
        ),
    )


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
        windows_disturbed=fit.excluded,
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
        metrics["selected_model"] = _selected(r, metrics["model_selection"])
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
        if r.detections:
            metrics["heldout_rmse_undisturbed"] = {
                t: {k: _undisturbed_rmse(r, t, p) for k, p in pr.items()}
                for t, pr in r.predictions.items()
            }
            metrics["disturbances"] = _disturbance_summary(r)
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
    run.save_metrics(metrics["folds"], "estimates.json")  # an unbounded error is null
