"""Identification of the real pendulum: rbx vs MuJoCo's system-identification toolbox.

Run: ``.venv/bin/python benchmarks/identification.py`` (needs the ``bench`` extra,
``mujoco[sysid]``; 10–30 minutes). Folds: each of the two identification recordings
(direct collocation, energy shaping) predicted by a fit on the other, and four more
recordings of the same pendulum (DDP, iLQR and SAC swing-ups, a PD excitation) predicted
by a fit on both. In each fold both tools fit the same model on the same training
windows, from the same start, and every fit is scored by the same held-out metric.

The same model on both sides:
  rbx     J q̈ + m l g sin q + b q̇ + F_c tanh(q̇/v_s) + τ0 = τ   (v_s and the step bound
          those of ``configs/identify_dfki_pendulum.toml``), parameters J, m·l, b, F_c,
          τ0; multiple-shooting output error, Gauss–Newton (Levenberg–Marquardt) with
          forward-mode Jacobians, RK4, 2 steps per sample or more (no step longer than
          the config's ``max_step``).
  MuJoCo  the same pendulum as MJCF: a hinge with ``damping`` (b), ``frictionloss``
          (F_c, MuJoCo's constraint-based dry friction), ``armature``; a body of free
          ``mass`` m with its centre of mass at l = 0.5 m; a ``general`` actuator with
          an affine bias (τ0). The body's own inertia about its centre of mass and the
          armature enter only as their sum, so the armature carries it (J = m l² +
          armature + 1e-5); parameters m, armature, b, F_c, τ0. RK4 at 1 ms; the
          measured torque is held between samples (the control sequence is built at
          the simulation step, zero-order hold, so no resampling by the toolbox).
          ``mujoco.sysid.optimize`` (its default ``mujoco`` least-squares backend,
          finite-difference Jacobians).

Set up fairly:
  * Windows: both fit 0.25 s windows restarted at the measured position and the
    Savitzky–Golay velocity (W = 15, p = 3) — rbx's ``make_windows`` windows; for
    MuJoCo each window is one measured sequence of a ``ModelSequences``.
  * Residual: the toolbox's default residual divides by the measured signal's
    spread per sequence, which is unsuited to short windows (a window near rest
    gets a huge weight), and its sensor rows lag the state by one step. We pass
    ``modify_residual``: the plain position error q_sim − q_meas at the measured
    sample times, from the rolled-out *state* (its time column) interpolated at
    those times — the residual rbx minimises.
  * Same start for both: the nominal point mass (m = 0.546 kg at 0.5 m), b = 0.05,
    F_c = 0.1, τ0 = 0, armature 5e-3 (J = 0.1415).
  * rbx's default path first: ``configs/identify_dfki_pendulum.toml`` through the
    identify experiment (the model and fitting choice cross-validation selected, the
    disturbance rule, equation-error start, trim) — the "rbx default" column.
  * Disturbances: the windows that path's rule (``rbx.identification.detect_disturbances``,
    z* = 4, 50 ms) flags in the training recordings are left out of the toolbox's fit and
    of rbx's base least-squares fit; the held-out windows it flags are left out of every
    score's third figure, the same windows for every model.
  * Score: RMSE of 0.25 s held-out predictions from measured states (all windows;
    the median window; all windows but the flagged ones), each model simulated by its
    own simulator.
  * rbx's base model by least squares on exactly the toolbox's windows, from the same
    start (like for like: "rbx base least squares").
  * Parameters or simulator? Each tool's fit is also simulated by the other (rbx's as
    the MJCF pendulum with its centre of mass at l_c = J/(m·l), no armature; MuJoCo's
    in rbx's model), scored by the same metric.
  * Timing: wall time of the whole fit; rbx's first call includes compilation (the
    base fit's solver is compiled fresh, after the default path has warmed JAX up), its
    second call (same shapes, new start) is the steady state; the default path is timed
    over every fold from its first call, against the toolbox's fits of every fold. Both
    run on the same machine in one process, interleaved; the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import tomllib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FILES = ("dircol_swingup_measured", "energy_shaping_swingup_measured")
UNSEEN = (
    "ddp_swingup_measured",
    "ilqr_swingup_measured",
    "sac_swingup_measured",
    "pd_excitation_measured",
)
L, G, ARM0, I_BODY = 0.5, 9.81, 5e-3, 1e-5
# rbx's smooth-Coulomb scale v_s [rad/s] and step bound: those of the identify config
_CFG = tomllib.loads((REPO / "configs" / "identify_dfki_pendulum.toml").read_text())
VS = float(_CFG["system"]["params"]["coulomb_velocity_scale"])
MAX_STEP = float(_CFG.get("max_step", 0.0025))
START = dict(m=0.546, armature=ARM0, b=0.05, Fc=0.1, tau0=0.0)
WINDOW, DT_SIM = 0.25, 0.001


# ----------------------------------------------------------------- shared data


def _recordings():
    import rbx

    return {
        f: rbx.identification.load_recording(REPO / "data" / "dfki_pendulum" / f"{f}.csv", n_q=1)
        for f in FILES + UNSEEN
    }


def _windows(rec):
    import rbx

    return rbx.identification.complete_windows(
        rbx.identification.make_windows(
            rec, window=WINDOW, velocity="filtered", filter_window=15, filter_order=3
        )
    )


def _rmse(pred_q, w, drop=None):
    """(all-window RMSE, median window RMSE, RMSE without the ``drop`` windows) over the
    masked samples after each start."""
    m = np.asarray(w.mask)[:, 1:]
    e2 = (pred_q[:, 1:] - np.asarray(w.q)[:, 1:, 0]) ** 2
    keep = np.ones(m.shape[0], bool) if drop is None else ~drop
    with np.errstate(invalid="ignore", over="ignore"):
        per = np.sqrt(np.sum(m * e2, 1) / m.sum(1))
        und = np.sqrt(np.sum((m * e2)[keep]) / m[keep].sum())
        return float(np.sqrt(np.sum(m * e2) / m.sum())), float(np.median(per)), float(und)


# ------------------------------------------------------------------------ rbx


def _rbx_param():
    import rbx
    from rbx.systems import pendulum

    base = pendulum.Params(mass=0.546, length=L, gravity=G, coulomb_velocity_scale=VS)
    J0 = START["m"] * L**2 + START["armature"] + I_BODY
    init = dict(J=J0, ml=START["m"] * L, b=START["b"], Fc=START["Fc"], tau0=START["tau0"])
    return rbx, pendulum, pendulum.parameterization(base, initial=init)


def _substeps(w) -> int:
    """2 RK4 steps per sample interval, more where the median interval / 2 > MAX_STEP."""
    m = np.asarray(w.mask)[:, 1:] > 0
    dt = float(np.median(np.diff(np.asarray(w.t), axis=1)[m]))
    return max(2, int(np.ceil(dt / MAX_STEP - 1e-6)))


def _train_windows(recs, keep=None):
    """The training recordings' windows joined (recording i of ``recs`` is index i), with
    the windows ``keep`` marks False at weight 0."""
    import jax.numpy as jnp

    import rbx

    w = rbx.identification.complete_windows(
        rbx.identification.concat_windows(*(_windows(r) for r in recs))
    )
    if keep is not None:
        w = w._replace(weight=np.where(keep, np.asarray(w.weight), 0.0))
    return rbx.identification.Windows(*(jnp.asarray(x) for x in w))


def rbx_fit(train_recs, keep=None):
    import jax.numpy as jnp

    rbx, pendulum, par = _rbx_param()
    w = _train_windows(train_recs, keep)
    kw = dict(substeps=_substeps(w), method="gauss_newton", steps=15)
    t0 = time.perf_counter()
    est = rbx.identification.fit_output_error(pendulum.system, par, w, **kw)
    est.theta.block_until_ready()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    th2 = jnp.asarray(par.initial) * 1.01
    rbx.identification.fit_output_error(pendulum.system, par, w, theta0=th2, **kw)[
        0
    ].block_until_ready()
    steady = time.perf_counter() - t0
    return dict(zip(par.names, map(float, est.theta), strict=True)), first, steady


def rbx_predict(theta: dict, rec, drop=None):
    import jax.numpy as jnp

    rbx, pendulum, par = _rbx_param()
    w = _windows(rec)
    th = jnp.asarray([theta[n] for n in par.names])
    q, _ = rbx.identification.shooting_predictions(
        pendulum.system, par.to_params(th), w, substeps=_substeps(w)
    )
    return _rmse(np.asarray(q)[:, :, 0], w, drop)


# --------------------------------------------------------------------- MuJoCo


def _mjcf(p=START):
    return f"""<mujoco model="dfki_pendulum">
  <option timestep="{DT_SIM}" integrator="RK4" gravity="0 0 -{G}"/>
  <worldbody>
    <body name="pole">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="{p["b"]}"
             frictionloss="{p["Fc"]}" armature="{p["armature"]}"/>
      <inertial pos="0 0 -{p.get("lc", L)}" mass="{p["m"]}"
                diaginertia="{I_BODY} {I_BODY} {I_BODY}"/>
    </body>
  </worldbody>
  <actuator>
    <general name="motor" joint="hinge" gainprm="1" biastype="affine" biasprm="{p["tau0"]} 0 0"
             ctrllimited="false"/>
  </actuator>
  <sensor><jointpos name="q" joint="hinge"/></sensor>
</mujoco>"""


def _mj_params():
    from mujoco import sysid

    def setter(fn):
        return lambda spec, prm: fn(spec, float(prm.value[0]))

    def mass(spec, v):
        spec.body("pole").mass = v

    def arm(spec, v):
        spec.joint("hinge").armature = v

    def damp(spec, v):
        j = spec.joint("hinge")
        j.damping = np.r_[v, np.zeros(np.size(j.damping) - 1)]  # (linear, higher orders)

    def fric(spec, v):
        spec.joint("hinge").frictionloss = v

    def off(spec, v):
        a = spec.actuator("motor")
        a.biasprm = np.r_[v, np.zeros(len(a.biasprm) - 1)]

    spec = [
        ("m", mass, 0.05, 3.0),
        ("armature", arm, 0.0, 0.5),
        ("b", damp, 0.0, 1.0),
        ("Fc", fric, 0.0, 1.0),
        ("tau0", off, -0.5, 0.5),
    ]
    pd = sysid.ParameterDict()
    for name, fn, lo, hi in spec:
        pd.add(sysid.Parameter(name, START[name], lo, hi, modifier=setter(fn)))
    return pd


def _mj_sequences(model, rec, keep=None):
    """Each 0.25 s window (those ``keep`` marks) as a measured sequence: initial state,
    ZOH control, positions."""
    from mujoco import sysid
    from mujoco.sysid._src.trajectory import create_initial_state

    w = _windows(rec)
    mj_ctrl = sysid.SignalType.MjCtrl
    inits, ctrls, sens = [], [], []
    for i in range(w.q.shape[0]):
        if keep is not None and not keep[i]:
            continue
        t = np.asarray(w.t[i]) - float(w.t[i, 0])
        n = int(np.ceil(t[-1] / DT_SIM)) + 1
        ts = DT_SIM * np.arange(n)
        k = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 1)
        ctrls.append(
            sysid.TimeSeries(ts, np.asarray(w.tau[i])[k], {"motor_ctrl": (mj_ctrl, np.array([0]))})
        )
        sens.append(sysid.TimeSeries.from_names(t, np.asarray(w.q[i]), model, ["q"]))
        inits.append(create_initial_state(model, np.asarray(w.q[i, 0]), np.asarray(w.qd[i, 0])))
    return inits, ctrls, sens


def _position_error(
    params, pred_sensordata, measured_sensordata, model, return_pred_all, state=None
):
    """Plain q_sim − q_meas at the measured times, from the rolled-out state."""
    del params, model, return_pred_all
    t_sim, q_sim = state[:, 0], state[:, 1]
    t_meas = measured_sensordata.times
    q_pred = np.interp(t_meas[1:], np.r_[0.0, t_sim], np.r_[measured_sensordata.data[0, 0], q_sim])
    res = q_pred - measured_sensordata.data[1:, 0]
    return res, measured_sensordata, measured_sensordata


def mujoco_fit(train_recs, keeps):
    import mujoco
    from mujoco import sysid

    spec = mujoco.MjSpec.from_string(_mjcf())
    model = spec.compile()
    inits, ctrls, sens = [], [], []
    for rec, keep in zip(train_recs, keeps, strict=True):
        i, c, s_ = _mj_sequences(model, rec, keep)
        inits, ctrls, sens = inits + i, ctrls + c, sens + s_
    seqs = sysid.ModelSequences(
        "pendulum", spec, [f"w{i}" for i in range(len(inits))], inits, ctrls, sens
    )
    residual = sysid.build_residual_fn(
        models_sequences=[seqs], modify_residual=_position_error, resample_true=False
    )
    params = _mj_params()
    t0 = time.perf_counter()
    opt, result = sysid.optimize(params, residual, optimizer="mujoco", verbose=False)
    wall = time.perf_counter() - t0
    theta = {n: float(opt[n].value[0]) for n in ("m", "armature", "b", "Fc", "tau0")}
    return theta, wall, int(getattr(result, "nfev", -1) or -1)


def mujoco_predict(theta: dict, rec, drop=None):
    import mujoco
    from mujoco import rollout

    model = mujoco.MjModel.from_xml_string(_mjcf(theta))
    _, ctrls, _ = _mj_sequences(model, rec)
    w = _windows(rec)
    K1 = w.q.shape[1]
    pred = np.zeros((w.q.shape[0], K1))
    data = mujoco.MjData(model)
    for i in range(w.q.shape[0]):
        from mujoco.sysid._src.trajectory import create_initial_state

        x0 = create_initial_state(model, np.asarray(w.q[i, 0]), np.asarray(w.qd[i, 0]))
        u = ctrls[i].data[None]
        state, _ = rollout.rollout(model, data, x0[None], u)
        t_sim, q_sim = state[0, :, 0], state[0, :, 1]
        t = np.asarray(w.t[i]) - float(w.t[i, 0])
        pred[i] = np.interp(t, np.r_[0.0, t_sim], np.r_[w.q[i, 0, 0], q_sim])
    return _rmse(pred, w, drop)


def mujoco_as_rbx(theta: dict) -> dict:
    """MuJoCo's fit in rbx's parameters (J = m l² + armature + body inertia, m·l; the
    actuator bias adds to the torque, rbx's τ0 opposes it)."""
    return dict(
        J=theta["m"] * L**2 + theta["armature"] + I_BODY,
        ml=theta["m"] * L,
        b=theta["b"],
        Fc=theta["Fc"],
        tau0=-theta["tau0"],
    )


def _folds(only=None):
    folds = [((next(f for f in FILES if f != test),), (test,)) for test in FILES]
    folds.append((FILES, UNSEEN))
    return folds if only is None else [folds[i] for i in only]


def rbx_as_mujoco(theta: dict) -> dict:
    """rbx's fit as the MJCF pendulum, exactly: no armature, the centre of mass at
    l_c = (J − I_body)/(m·l) and the mass m·l/l_c (J = m l_c² + I_body, m·l = m l_c)."""
    lc = (theta["J"] - I_BODY) / theta["ml"]
    return dict(
        m=theta["ml"] / lc, lc=lc, armature=0.0, b=theta["b"], Fc=theta["Fc"], tau0=-theta["tau0"]
    )


def rbx_default(folds, recs):
    """rbx's default path: the identify experiment with ``configs/identify_dfki_pendulum.toml``
    (its selected model, fitting choice and disturbance rule) in this process, timed from
    the first call (every fold: equation-error starts, fits, trim, detection)."""
    import rbx
    from rbx.run._cli import resolve

    _, module, cfg = resolve(REPO / "configs" / "identify_dfki_pendulum.toml")
    t0 = time.perf_counter()
    r = module.compute(cfg)
    wall = time.perf_counter() - t0
    out = {}
    for test in (t for _, tests in folds for t in tests):
        use = r.folds[test]
        det = r.detections["+".join(use)]
        fit = r.fits[("identified", "+".join(use))]
        out[test] = dict(
            heldout=_rmse(
                r.predictions[test]["identified"][:, :, 0], r.eval_windows[test], r.disturbed[test]
            ),
            drop=r.disturbed[test],
            training={
                n: ~rbx.identification.disturbed_windows(_windows(recs[n]), [det.recordings[n]])
                for n in use
            },
            theta=dict(
                zip(
                    r.variants["identified"].param.names,
                    map(float, fit.estimate.theta),
                    strict=True,
                )
            ),
        )
    return out, wall, r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument(
        "--folds",
        type=int,
        nargs="*",
        help="fold indices to run (0, 1: the two recordings "
        "each fitted on the other; 2: both → the four others); default all",
    )
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import mujoco

    recs = _recordings()
    folds = _folds(args.folds)
    default, wall_default, res = rbx_default(folds, recs)
    print(
        f"rbx default path (identify_dfki_pendulum.toml, every fold, first call): fits "
        f"{res.fit_time:.2f} s (data load to the last estimate), with the predictions of "
        f"every model {wall_default:.2f} s  (load {os.getloadavg()})",
        flush=True,
    )
    rows, wall_mj_total = [], 0.0
    for train, tests in folds:
        print(f"fold: fit on {train}, predict {tests}  (load {os.getloadavg()})", flush=True)
        tr = [recs[f] for f in train]
        keeps = [default[tests[0]]["training"][f] for f in train]
        excluded = int(sum((~k).sum() for k in keeps))
        th_ls, first, _ = rbx_fit(tr, np.concatenate(keeps))
        th_mj, wall_mj, nfev = mujoco_fit(tr, keeps)
        wall_mj_total += wall_mj
        _, _, steady = rbx_fit(tr, np.concatenate(keeps))  # interleaved second run
        for test in tests:
            d = default[test]
            drop = d["drop"]
            row = dict(
                train=list(train),
                test=test,
                training_windows_excluded=excluded,
                heldout_windows_flagged=int(drop.sum()),
                heldout_windows=int(drop.size),
                rbx=dict(theta=d["theta"], heldout=d["heldout"]),
                rbx_least_squares=dict(
                    theta=th_ls,
                    fit_s_first_call=first,
                    fit_s_steady=steady,
                    heldout=rbx_predict(th_ls, recs[test], drop),
                ),
                mujoco_sysid=dict(
                    theta=th_mj,
                    theta_as_rbx=mujoco_as_rbx(th_mj),
                    fit_s=wall_mj,
                    nfev=nfev,
                    heldout=mujoco_predict(th_mj, recs[test], drop),
                ),
                # each tool's least-squares parameters in the other's simulator
                rbx_params_in_mujoco=mujoco_predict(rbx_as_mujoco(th_ls), recs[test], drop),
                mujoco_params_in_rbx=rbx_predict(mujoco_as_rbx(th_mj), recs[test], drop),
            )
            rows.append(row)
            r, ls, m = row["rbx"], row["rbx_least_squares"], row["mujoco_sysid"]

            def fmt(x):
                return ", ".join(f"{v:.4g}" for v in x)

            print(
                f"  {test}: held-out RMSE [rad] (all windows, median window, without the "
                f"{int(drop.sum())} of {drop.size} flagged): rbx default {fmt(r['heldout'])}"
                f"   rbx base least squares {fmt(ls['heldout'])}   mujoco.sysid "
                f"{fmt(m['heldout'])}   rbx's least-squares parameters in MuJoCo "
                f"{fmt(row['rbx_params_in_mujoco'])}   MuJoCo's parameters in rbx "
                f"{fmt(row['mujoco_params_in_rbx'])}"
            )
        print(
            f"  fit wall time: rbx base least squares {first:.2f} s first call (with "
            f"compile), {steady:.3f} s steady; mujoco.sysid {wall_mj:.2f} s ({nfev} residual "
            f"evaluations): {wall_mj / first:.1f}x; {excluded} training windows disturbed"
        )
        print(f"  rbx default theta {json.dumps({k: round(v, 5) for k, v in d['theta'].items()})}")
        print(f"  rbx least-squares theta {json.dumps({k: round(v, 5) for k, v in th_ls.items()})}")
        as_rbx = m["theta_as_rbx"]
        print(f"  mujoco theta (as rbx) {json.dumps({k: round(v, 5) for k, v in as_rbx.items()})}")
    print(
        f"every fold: rbx default path fits {res.fit_time:.1f} s (with every model's "
        f"predictions {wall_default:.1f} s), mujoco.sysid fits {wall_mj_total:.1f} s "
        f"({wall_mj_total / res.fit_time:.1f}x, {wall_mj_total / wall_default:.1f}x)"
    )
    info = dict(
        mujoco=mujoco.__version__,
        jax=jax.__version__,
        loadavg=os.getloadavg(),
        cpus=os.cpu_count(),
        rbx_default_fit_s=res.fit_time,
        rbx_default_wall_s=wall_default,
        mujoco_wall_s=wall_mj_total,
        rows=rows,
    )
    print(f"rbx base model: v_s = {VS} rad/s, RK4 steps of at most {MAX_STEP} s")
    print(
        f"versions: mujoco {mujoco.__version__}, jax {jax.__version__}; "
        f"load {os.getloadavg()}; {os.cpu_count()} CPUs"
    )
    if args.json:
        args.json.write_text(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
