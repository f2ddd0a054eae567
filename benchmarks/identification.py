"""Identification of the real pendulum: rbx vs MuJoCo's system-identification toolbox.

Run: ``.venv/bin/python benchmarks/identification.py`` (needs the ``bench`` extra,
``mujoco[sysid]``; a few minutes). For each leave-one-recording-out fold of the shipped
DFKI recordings both tools fit the same model on the same training windows, from the
same start, and both fits are scored by the same held-out metric.

The same model on both sides:
  rbx     J q̈ + m l g sin q + b q̇ + F_c tanh(q̇/v_s) + τ0 = τ   (v_s = 0.05 rad/s),
          parameters J, m·l, b, F_c, τ0; multiple-shooting output error, Gauss–Newton
          (Levenberg–Marquardt) with forward-mode Jacobians, RK4, 2 steps per sample.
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
  * Score: RMSE of 0.25 s held-out predictions from measured states (all windows;
    and the median window), each model simulated by its own simulator.
  * Timing: wall time of the whole fit; rbx's first call includes compilation, its
    second call (same shapes, new start) is the steady state. Both run on the same
    machine in one process, interleaved; the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FILES = ("dircol_swingup_measured", "energy_shaping_swingup_measured")
L, G, VS, ARM0, I_BODY = 0.5, 9.81, 0.05, 5e-3, 1e-5
START = dict(m=0.546, armature=ARM0, b=0.05, Fc=0.1, tau0=0.0)
WINDOW, DT_SIM = 0.25, 0.001


# ----------------------------------------------------------------- shared data


def _recordings():
    import rbx

    return {
        f: rbx.identification.load_recording(REPO / "data" / "dfki_pendulum" / f"{f}.csv", n_q=1)
        for f in FILES
    }


def _windows(rec):
    import rbx

    return rbx.identification.complete_windows(
        rbx.identification.make_windows(
            rec, window=WINDOW, velocity="filtered", filter_window=15, filter_order=3
        )
    )


def _rmse(pred_q, w):
    """(all-window RMSE, median window RMSE) over the masked samples after each start."""
    m = np.asarray(w.mask)[:, 1:]
    e2 = (pred_q[:, 1:] - np.asarray(w.q)[:, 1:, 0]) ** 2
    with np.errstate(invalid="ignore", over="ignore"):
        per = np.sqrt(np.sum(m * e2, 1) / m.sum(1))
        return float(np.sqrt(np.sum(m * e2) / m.sum())), float(np.median(per))


# ------------------------------------------------------------------------ rbx


def _rbx_param():
    import rbx
    from rbx.systems import pendulum

    base = pendulum.Params(mass=0.546, length=L, gravity=G, coulomb_velocity_scale=VS)
    J0 = START["m"] * L**2 + START["armature"] + I_BODY
    init = dict(J=J0, ml=START["m"] * L, b=START["b"], Fc=START["Fc"], tau0=START["tau0"])
    return rbx, pendulum, pendulum.parameterization(base, initial=init)


def rbx_fit(train_rec):
    import jax.numpy as jnp

    rbx, pendulum, par = _rbx_param()
    w = _windows(train_rec)
    w = rbx.identification.Windows(*(jnp.asarray(x) for x in w))
    kw = dict(substeps=2, method="gauss_newton", steps=15)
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


def rbx_predict(theta: dict, rec):
    import jax.numpy as jnp

    rbx, pendulum, par = _rbx_param()
    w = _windows(rec)
    th = jnp.asarray([theta[n] for n in par.names])
    q, _ = rbx.identification.shooting_predictions(
        pendulum.system, par.to_params(th), w, substeps=2
    )
    return _rmse(np.asarray(q)[:, :, 0], w)


# --------------------------------------------------------------------- MuJoCo


def _mjcf(p=START):
    return f"""<mujoco model="dfki_pendulum">
  <option timestep="{DT_SIM}" integrator="RK4" gravity="0 0 -{G}"/>
  <worldbody>
    <body name="pole">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="{p["b"]}"
             frictionloss="{p["Fc"]}" armature="{p["armature"]}"/>
      <inertial pos="0 0 -{L}" mass="{p["m"]}" diaginertia="{I_BODY} {I_BODY} {I_BODY}"/>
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


def _mj_sequences(model, rec):
    """Each 0.25 s window as a measured sequence: initial state, ZOH control, positions."""
    from mujoco import sysid
    from mujoco.sysid._src.trajectory import create_initial_state

    w = _windows(rec)
    inits, ctrls, sens = [], [], []
    for i in range(w.q.shape[0]):
        t = np.asarray(w.t[i]) - float(w.t[i, 0])
        n = int(np.ceil(t[-1] / DT_SIM)) + 1
        ts = DT_SIM * np.arange(n)
        k = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 1)
        ctrls.append(
            sysid.TimeSeries(
                ts, np.asarray(w.tau[i])[k], {"motor": (sysid.SignalType.MjCtrl, np.array([0]))}
            )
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


def mujoco_fit(train_rec):
    import mujoco
    from mujoco import sysid

    spec = mujoco.MjSpec.from_string(_mjcf())
    model = spec.compile()
    inits, ctrls, sens = _mj_sequences(model, train_rec)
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


def mujoco_predict(theta: dict, rec):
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
    return _rmse(pred, w)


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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import mujoco

    recs = _recordings()
    rows = []
    for test in FILES:
        train = next(f for f in FILES if f != test)
        print(f"fold: fit on {train}, predict {test}  (load {os.getloadavg()})", flush=True)
        th_rbx, first, steady = rbx_fit(recs[train])
        th_mj, wall_mj, nfev = mujoco_fit(recs[train])
        th_rbx2, first2, steady2 = rbx_fit(recs[train])  # interleaved second run
        row = dict(
            train=train,
            test=test,
            rbx=dict(
                theta=th_rbx,
                fit_s_first_call=first,
                fit_s_steady=min(steady, steady2),
                heldout=rbx_predict(th_rbx, recs[test]),
            ),
            mujoco_sysid=dict(
                theta=th_mj,
                theta_as_rbx=mujoco_as_rbx(th_mj),
                fit_s=wall_mj,
                nfev=nfev,
                heldout=mujoco_predict(th_mj, recs[test]),
            ),
        )
        rows.append(row)
        r, m = row["rbx"], row["mujoco_sysid"]
        print(
            f"  held-out RMSE [rad] (all windows, median window): rbx {r['heldout'][0]:.4g}, "
            f"{r['heldout'][1]:.4g}   mujoco.sysid {m['heldout'][0]:.4g}, {m['heldout'][1]:.4g}"
        )
        print(
            f"  fit wall time: rbx {first:.2f} s first call (with compile), "
            f"{r['fit_s_steady']:.2f} s steady; mujoco.sysid {wall_mj:.2f} s "
            f"(ratio mujoco/rbx steady {wall_mj / r['fit_s_steady']:.1f}x, "
            f"vs rbx first call {wall_mj / first:.1f}x)"
        )
        print(f"  rbx theta {json.dumps({k: round(v, 5) for k, v in th_rbx.items()})}")
        as_rbx = row["mujoco_sysid"]["theta_as_rbx"]
        print(f"  mujoco theta (as rbx) {json.dumps({k: round(v, 5) for k, v in as_rbx.items()})}")
        del first2
    info = dict(
        mujoco=mujoco.__version__,
        jax=jax.__version__,
        loadavg=os.getloadavg(),
        cpus=os.cpu_count(),
        rows=rows,
    )
    print(
        f"versions: mujoco {mujoco.__version__}, jax {jax.__version__}; "
        f"load {os.getloadavg()}; {os.cpu_count()} CPUs"
    )
    if args.json:
        args.json.write_text(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
