"""Recording loading/validation: bad data is an error that names the problem."""

import numpy as np
import pytest

import rbx
from rbx.identification import savgol_coefficients, savgol_filter

DATA = "data/dfki_pendulum/"


def _write(tmp_path, text, name="r.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _good(T=50):
    t = np.linspace(0, 0.49, T)
    return t, np.sin(t), np.cos(t), 0.1 * t


def test_loads_the_real_recordings():
    for f, rows in [
        ("dircol_swingup_measured.csv", 1170),
        ("energy_shaping_swingup_measured.csv", 4000),
    ]:
        rec = rbx.identification.load_recording(DATA + f)
        assert rec.n_samples == rows and rec.n_q == 1 and rec.qd is not None
        assert np.all(np.diff(rec.t) > 0)


def test_non_monotonic_time_is_named():
    t, q, qd, tau = _good()
    t[10] = t[9]
    with pytest.raises(rbx.identification.DataError, match="not strictly increasing at sample 10"):
        rbx.identification.make_recording(t, q, tau, qd)


def test_nan_rows_are_named(tmp_path):
    t, q, qd, tau = _good()
    lines = ["time,position,velocity,torque"] + [
        f"{a},{b},{c},{d}" for a, b, c, d in zip(t, q, qd, tau, strict=False)
    ]
    lines[4] = lines[4].split(",")[0] + ",nan," + ",".join(lines[4].split(",")[2:])
    with pytest.raises(
        rbx.identification.DataError, match=r"NaN or infinite position \(sample indices 3\)"
    ):
        rbx.identification.load_recording(_write(tmp_path, "\n".join(lines)))


def test_missing_column_is_named(tmp_path):
    with pytest.raises(rbx.identification.DataError, match="column.*torque missing"):
        rbx.identification.load_recording(
            _write(tmp_path, "time,position,velocity\n0,0,0\n0.1,0,0\n")
        )
    with pytest.raises(rbx.identification.DataError, match="time missing"):
        rbx.identification.load_recording(_write(tmp_path, "t,position,torque\n0,0,0\n", "b.csv"))


def test_a_byte_order_mark_before_the_header_is_not_part_of_a_name(tmp_path):
    """Spreadsheet programs start UTF-8 CSV files with a byte-order mark (EF BB BF): the
    first column is still ``time``, and the data are those of the file without it."""
    t, q, qd, tau = _good()
    rows = "".join(f"{a},{b},{c},{d}\n" for a, b, c, d in zip(t, q, qd, tau, strict=True))
    text = "time,position,velocity,torque\n" + rows
    plain = tmp_path / "plain.csv"
    plain.write_bytes(text.encode())
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    a, b = (rbx.identification.load_recording(p) for p in (plain, bom))
    for x, y in [(a.t, b.t), (a.q, b.q), (a.qd, b.qd), (a.tau, b.tau)]:
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(b.t, t)
    latin = tmp_path / "latin.csv"
    latin.write_bytes("temps\xe9,position,torque\n0,0,0\n".encode("latin-1"))
    with pytest.raises(rbx.identification.DataError, match="latin.csv: not a UTF-8 text file"):
        rbx.identification.load_recording(latin)


def test_too_few_samples_for_window_and_filter():
    t, q, qd, tau = _good(20)
    rec = rbx.identification.make_recording(t, q, tau, qd)
    with pytest.raises(rbx.identification.DataError, match="too few for one shooting window"):
        rbx.identification.make_windows(rec, window=1.0)
    with pytest.raises(
        rbx.identification.DataError, match="too few for the differentiating window"
    ):
        rbx.identification.differentiate(rec, window=15)
    with pytest.raises(rbx.identification.DataError, match="only 20 samples, need at least 30"):
        rbx.identification.make_recording(t, q, tau, qd, min_samples=30)


def test_data_error_is_a_value_error():
    assert issubclass(rbx.identification.DataError, ValueError)


def test_savgol_exact_on_polynomials_and_matches_scipy():
    import scipy.signal as scipy_signal

    h = 0.01
    t = np.arange(101) * h
    y = 1 + 2 * t - 3 * t**2 + 0.5 * t**3
    for d, ref in [(0, y), (1, 2 - 6 * t + 1.5 * t**2), (2, -6 + 3 * t)]:
        np.testing.assert_allclose(savgol_filter(y, 11, 3, d, dt=h), ref, atol=1e-9)
    rng = np.random.default_rng(0)
    x = rng.normal(size=200)
    for d in (0, 1, 2):
        ours = np.asarray(savgol_filter(x, 15, 3, d, dt=h))
        ref = scipy_signal.savgol_filter(x, 15, 3, deriv=d, delta=h, mode="interp")
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9)
    assert savgol_coefficients(7, 2, 0).shape == (7, 7)


def test_resample_and_differentiate_nonuniform_time():
    rng = np.random.default_rng(1)
    t = np.cumsum(0.005 + 0.0005 * rng.uniform(-1, 1, 800))
    q = np.sin(2.0 * t)
    rec = rbx.identification.make_recording(t, q, np.zeros_like(t))
    d = rbx.identification.differentiate(rec, window=21, order=4)
    np.testing.assert_allclose(d.qd[:, 0], 2 * np.cos(2 * d.t), atol=2e-3)
    np.testing.assert_allclose(d.qdd[:, 0], -4 * np.sin(2 * d.t), atol=2e-2)


def test_resample_uniform_linear_positions_held_torque():
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.41])
    rec = rbx.identification.make_recording(t, 2.0 * t + 1.0, np.arange(5.0), 3.0 * t)
    u = rbx.identification.resample_uniform(rec, dt=0.1)
    np.testing.assert_allclose(u.t, [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-15)
    np.testing.assert_allclose(u.q[:, 0], 2.0 * u.t + 1.0, atol=1e-14)  # exact for lines
    np.testing.assert_allclose(u.qd[:, 0], 3.0 * u.t, atol=1e-14)
    np.testing.assert_array_equal(u.tau[:, 0], [0, 1, 1, 3, 3])  # zero-order hold
    with pytest.raises(rbx.identification.DataError):
        rbx.identification.resample_uniform(rec, dt=0.0)
