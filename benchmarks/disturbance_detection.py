"""Detection rate and false alarms of rbx's disturbance rule on simulated recordings.

Run: ``.venv/bin/python benchmarks/disturbance_detection.py`` (needs the ``test`` extra:
scipy; about a minute). The recordings come from scipy's ``solve_ivp`` (DOP853, rtol =
atol = 1e-10, hand-written equations, ``tests/identification/scipy_reference.py``), not
from rbx: a pendulum like the DFKI one (J = 0.18 kg·m², m·l = 0.36 kg·m, b = 0.005, F_c =
0.13 N·m, tanh(q̇/0.05)) under a sum-of-sines torque (|τ| ≤ 1.1 N·m, held between
samples), 20 s at 200 Hz with ±10 % sample-time jitter, measured as the hardware does:
positions in encoder steps of 0.0029145 rad, torque with N(0, 0.02 N·m) noise in steps
of 0.0087912 N·m. Pushes are half-sine external torques A sin(π(t − t₀)/D) that the
measured torque does not contain: four per recording (t₀ ≈ 3, 7, 11, 15 s), one recording
per (A, D). Four recordings have none.

The rule (``rbx.identification.detect_disturbances``, defaults z* = 4, 50 ms, the
Savitzky–Golay filter W = 15, p = 3) runs with centre and scale taken from the clean
recordings — as the identify experiment takes them from its training recordings — for two
models: the true parameters, and a model every parameter of which is 20 % off (J × 1.2,
m·l × 0.8, b × 1.2, F_c × 0.8, τ₀ = +0.05 N·m): model error must not read as a push.

Reported: the pushes detected (a disturbance span overlaps [t₀, t₀ + D]) per (A, D); false
alarms (spans that overlap no push) and the 0.25 s windows flagged without a push, per
model; the rule's first and steady-state call time.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "identification"))

TRUE = dict(J=0.18, ml=0.36, b=0.005, Fc=0.13, tau0=0.0)
OFF = dict(J=0.216, ml=0.288, b=0.006, Fc=0.104, tau0=0.05)
AMPLITUDES = (0.5, 1.0, 2.0, 4.0, 8.0)  # N·m
DURATIONS = (0.05, 0.1, 0.2)  # s
STARTS = (3.0, 7.0, 11.0, 15.0)
Q_STEP, TAU_STEP, TAU_NOISE = 0.0029145, 0.0087912, 0.02
N_SAMPLES, DT = 4000, 0.005


def recording(seed: int, pushes):
    import scipy_reference as ref

    import rbx

    t, q, qd, tau = ref.pendulum_recording(
        TRUE, T=N_SAMPLES, dt=DT, seed=seed, amplitude=0.6, pushes=pushes, rtol=1e-10
    )
    rng = np.random.default_rng(1000 + seed)
    qm = Q_STEP * np.round(q / Q_STEP)
    tm = TAU_STEP * np.round((tau + TAU_NOISE * rng.standard_normal(tau.shape)) / TAU_STEP)
    return rbx.identification.make_recording(t, qm, tm, qd, name=f"seed{seed}")


def pushes_for(seed: int, d: float, a: float):
    rng = np.random.default_rng(seed)
    return tuple((t0 + rng.uniform(-0.5, 0.5), d, a) for t0 in STARTS)


def model_params(theta: dict):
    import jax.numpy as jnp

    from rbx.systems import pendulum

    base = pendulum.Params(mass=0.5, length=0.5, gravity=9.81, coulomb_velocity_scale=0.05)
    param = pendulum.parameterization(base)
    return pendulum.system, param.to_params(jnp.asarray([theta[n] for n in param.names]))


def main() -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import rbx

    t0 = time.perf_counter()
    clean = [recording(100 + i, ()) for i in range(4)]
    pushed = {
        (a, d): (recording(i, p := pushes_for(i, d, a)), p)
        for i, (a, d) in enumerate((a, d) for a in AMPLITUDES for d in DURATIONS)
    }
    print(f"simulated {len(clean) + len(pushed)} recordings in {time.perf_counter() - t0:.0f} s")
    out = {"detected": {}, "false_alarms": {}, "timing": {}}
    for label, theta in (("true model", TRUE), ("model 20 % off", OFF)):
        system, params = model_params(theta)
        t1 = time.perf_counter()
        parts = [rbx.identification.torque_imbalance(system, params, clean[0])]
        first = time.perf_counter() - t1  # the first call of the process: tracing, compiling
        parts += [rbx.identification.torque_imbalance(system, params, r) for r in clean[1:]]
        c, s = rbx.identification.imbalance_scale([n - m for _, n, m in parts])

        def detect(rec, system=system, params=params, c=c, s=s):
            return rbx.identification.detect_disturbances(system, params, rec, centre=c, scale=s)

        t1 = time.perf_counter()
        detect(clean[1])
        out["timing"][label] = dict(first_s=first, steady_s=time.perf_counter() - t1)
        alarms, windows_flagged, windows = 0, 0, 0
        rates = {}
        for rec in clean:
            d = detect(rec)
            alarms += len(d.spans)
            w = rbx.identification.make_windows(rec, window=0.25, velocity="filtered")
            flags = rbx.identification.disturbed_windows(w, [d])
            windows_flagged += int(flags.sum())
            windows += flags.size
        for (a, dur), (rec, ps) in pushed.items():
            d = detect(rec)
            hit = [any(x <= p0 + pd and y >= p0 for x, y, _ in d.spans) for p0, pd, _ in ps]
            extra = [
                (x, y)
                for x, y, _ in d.spans
                if not any(x <= p0 + pd and y >= p0 for p0, pd, _ in ps)
            ]
            alarms += len(extra)
            rates[f"A={a:g} N·m, D={1e3 * dur:g} ms"] = sum(hit) / len(hit)
            w = rbx.identification.make_windows(rec, window=0.25, velocity="filtered")
            flags = rbx.identification.disturbed_windows(w, [d])
            tw = np.asarray(w.t)
            touched = np.array(
                [any(r[0] <= p0 + pd and r[-1] >= p0 for p0, pd, _ in ps) for r in tw]
            )
            windows_flagged += int(np.sum(flags & ~touched))
            windows += int(np.sum(~touched))
        out["detected"][label] = rates
        out["false_alarms"][label] = dict(
            spans=alarms,
            windows_flagged=windows_flagged,
            windows=windows,
            scale=float(s[0]),
            recordings=len(clean) + len(pushed),
        )
        print(f"\n{label}: robust σ of the imbalance s = {s[0]:.3f} N·m")
        print("| push | " + " | ".join(f"D = {1e3 * d:g} ms" for d in DURATIONS) + " |")
        print("|---|" + "---|" * len(DURATIONS))
        for a in AMPLITUDES:
            row = [rates[f"A={a:g} N·m, D={1e3 * d:g} ms"] for d in DURATIONS]
            cells = " | ".join(f"{x:.0%}" for x in row)
            print(f"| A = {a:g} N·m ({a / s[0]:.1f} σ) | {cells} |")
        print(
            f"false alarms: {alarms} spans in {len(clean) + len(pushed)} recordings of 20 s; "
            f"{windows_flagged} of {windows} push-free 0.25 s windows flagged"
        )
        tm = out["timing"][label]
        print(
            f"torque imbalance, first call {tm['first_s']:.2f} s; detect_disturbances of a 20 s "
            f"recording after it {tm['steady_s']:.3f} s"
        )
    return out


if __name__ == "__main__":
    result = main()
    print(json.dumps(result, indent=1, default=float)[:200], "...")
