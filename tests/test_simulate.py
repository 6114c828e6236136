"""The public simulate API: Trajectory, converters, plots, metrics, argument checks."""

import math

import numpy as np
import pytest

import jbr
from jbr.metrics import camera_acceleration, metrics_arrays
from jbr.simulate import DEFAULT_DT, default_dt


@pytest.fixture(scope="module")
def default_run():
    return jbr.simulate()


def test_trajectory_shape_and_sampling(default_run):
    tr = default_run
    n = math.ceil(13 / 5.3 / 1e-3 - 1e-9) + 1  # 12 cycles for the metrics and one more (§9)
    assert len(tr.t) == n and tr.t[0] == 0.0
    assert tr.t[-1] >= 12 / 5.3 - 1e-12
    np.testing.assert_allclose(np.diff(tr.t), 1e-3, rtol=1e-9)
    for c in ("z", "v", "a", "p_lower", "p_upper", "spool", "command"):
        arr = getattr(tr, c)
        assert arr.shape == tr.t.shape and np.all(np.isfinite(arr))
        assert not arr.flags.writeable
    assert tr.p_supply is None
    assert tr.z[0] == 0 and tr.p_lower[0] == tr.p_upper[0] == 101325.0
    assert tr.success and tr.message == ""
    assert "2454 samples" in repr(tr) and "ok" in repr(tr)


def test_command_and_spool_follow_section_3(default_run):
    tr = default_run
    period = 1 / 5.3
    phase = np.mod(tr.t, period)
    np.testing.assert_array_equal(tr.command, (phase < 0.5 * period).astype(float))
    assert tr.spool.min() >= 0 and tr.spool.max() <= 0.017
    # full stroke in spool_time: at rest at 17 mm from 30 ms after each UP edge
    k = np.searchsorted(tr.t, 0.031)
    assert tr.spool[k] == pytest.approx(0.017)
    # eq. 3-9: x = a_s t^2 / 2 during the first stroke
    a_s = 2 * 0.017 / 0.030**2
    i = np.searchsorted(tr.t, 0.02)
    assert tr.spool[i] == pytest.approx(a_s * tr.t[i] ** 2 / 2, rel=1e-12)


def test_physical_sanity(default_run):
    tr = default_run
    assert tr.z.min() > -0.002 and tr.z.max() < 0.3048 + 0.002  # end stops hold
    assert np.ptp(tr.z[-500:]) > 0.02  # it jiggles
    # a is dv/dt: compare with a finite difference of v where there is no contact
    dv = np.gradient(tr.v, tr.t)
    free = (tr.z > 0.005) & (tr.z < 0.29)
    assert np.median(np.abs(dv[free] - tr.a[free])) < 2.0


def test_supply_droop_exposes_p_supply():
    tr = jbr.simulate(jbr.Params(supply_volume=2e-4, supply_area=5e-6), n_cycles=2)
    assert tr.p_supply is not None and tr.p_supply.shape == tr.t.shape
    p_reg = 101325 + jbr.psig(25)
    assert tr.p_supply[0] == pytest.approx(p_reg)
    assert tr.p_supply.min() < p_reg - 1000  # it droops
    assert "p_supply" in tr.to_pandas().columns


def test_to_pandas_and_xarray(default_run):
    df = default_run.to_pandas()
    assert df.index.name == "t" and list(df.columns)[:3] == ["z", "v", "a"]
    ds = default_run.to_xarray()
    assert ds["z"].attrs["units"] == "m" and ds["t"].attrs["units"] == "s"
    assert jbr.Params.from_json(ds.attrs["params"]) == default_run.params


def test_plot(default_run):
    fig = default_run.plot()
    assert len(fig.axes) == 3
    assert fig.axes[0].get_ylabel() == "z (mm)"


def test_explicit_t_end_and_sample_dt():
    tr = jbr.simulate(t_end=0.1, sample_dt=2e-4)
    assert len(tr.t) == 501 and tr.t[-1] == pytest.approx(0.1)


@pytest.mark.parametrize(("sample_dt", "dt"), [(1e-3, DEFAULT_DT), (2e-4, 2e-4), (5e-4, 2.5e-4),
                                               (1e-4, 1e-4), (2e-3, DEFAULT_DT)])
def test_default_step_divides_the_output_interval(sample_dt, dt):
    # without a dt, the default step or the largest one below it that divides sample_dt
    assert default_dt(sample_dt) == pytest.approx(dt, rel=1e-12)
    assert default_dt(sample_dt) <= DEFAULT_DT * (1 + 1e-12)
    tr = jbr.simulate(t_end=0.02, sample_dt=sample_dt)
    assert tr.dt == default_dt(sample_dt) and tr.step_plan["dt"] == tr.dt
    assert np.allclose(np.diff(tr.t), sample_dt, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"dt": -1.0}, r"dt=-1.0: must be a finite positive number"),
    ({"dt": 2e-3}, r"dt=0.002: must be at most 1e-3 s"),
    ({"sample_dt": 1.5e-5, "dt": DEFAULT_DT},
     rf"sample_dt=1.5e-05: must be a whole multiple of dt={DEFAULT_DT!r}"),
    ({"sample_dt": -1e-3}, r"sample_dt=-0.001: must be a finite positive number"),
    ({"t_end": -0.1}, r"t_end=-0.1: must be a finite positive time"),
    ({"t_end": math.nan}, r"t_end=nan"),
    ({"n_cycles": 0}, r"n_cycles=0: must be a finite positive number"),
    ({"dt": 5e-4, "params": jbr.Params(stop_k=1e9)},
     r"dt=0.0005 s cannot be stable for these parameters: end-stop contact .* needs dt < 0.000"),
], ids=["dt<0", "dt-huge", "sample_dt", "sample_dt<0", "t_end<0", "t_end-nan", "n_cycles-0",
        "unstable-dt"])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jbr.simulate(**kwargs)


def test_bad_batch_arguments():
    with pytest.raises(TypeError, match=r"run 1: expected jbr.Params, got dict"):
        jbr.simulate_batch([jbr.Params(), {"cf": 0.8}])
    with pytest.raises(ValueError, match="threads=0: must be a positive integer"):
        jbr.simulate_batch([jbr.Params()], threads=0)
    with pytest.raises(ValueError, match="t_end has 1 entries for 2 runs"):
        jbr.simulate_batch([jbr.Params()] * 2, t_end=[0.1])
    with pytest.raises(ValueError, match=r"tube_delay needs dt below the tube transit time"):
        jbr.simulate(jbr.Params(tube_delay=True, tube_l=0.005), dt=2e-5)


# ---------------------------------------------------------------------- metrics (§9)
def test_metrics_of_an_analytic_trace():
    """z = A (1 - cos ωt)/2 has a = A ω²/2 cos ωt: peak up A ω²/2 at the start of each
    UP half, peak down A ω²/2 at the start of each DOWN half."""
    f, amp = 5.0, 0.08
    t = np.arange(0, 13 / f + 1e-9, 1e-3)  # 12 cycles for the metrics, one more (§9)
    z = amp * (1 - np.cos(2 * np.pi * f * t)) / 2
    # the Savitzky-Golay estimator (11 samples, order 3) is linear: its exact response
    # to cos ωt at the sampled peak is its coefficients applied to the samples
    from scipy.signal import savgol_coeffs

    c = savgol_coeffs(11, 3, deriv=2, delta=1e-3, use="dot")
    k = np.arange(-5, 6)
    gain = -np.dot(c, np.cos(2 * np.pi * f * k * 1e-3)) / (2 * np.pi * f) ** 2
    assert gain == pytest.approx(1.0, abs=5e-3)  # close to the true acceleration
    want = amp * (2 * np.pi * f) ** 2 / 2 * gain
    m = jbr.metrics(type("T", (), {"t": t, "z": z, "params": jbr.Params(frequency=f)})())
    assert m.n_cycles == 12 and m.n_measure == 5
    assert m.a_up == pytest.approx(want, rel=1e-9)
    assert m.a_down == pytest.approx(want, rel=1e-9)
    assert m.a_mix == min(m.a_up, m.a_down)
    assert m.amplitude == pytest.approx(amp, rel=1e-4)
    assert m.z_mean == pytest.approx(amp / 2, rel=1e-3)
    assert m.good_mixing == (m.a_mix >= 55)


def test_camera_estimator_resamples_and_fills_gaps():
    t = np.arange(0, 1, 1e-4)
    z = 0.5 * 9.81 * t**2
    tc, a = camera_acceleration(t, z, fps=1000)
    assert len(tc) == 1000
    np.testing.assert_allclose(a, 9.81, rtol=1e-9)
    zg = z.copy()
    zg[5000:5003] = np.nan  # a lost frame
    _, ag = camera_acceleration(t, zg, fps=1000)
    assert np.all(np.isfinite(ag))


def test_metrics_of_the_default_rig(default_run):
    m = jbr.metrics(default_run)
    assert 0 < m.a_down < m.a_up
    assert 0.02 < m.amplitude < 0.3 and 0 < m.z_mean < 0.3
    arr = metrics_arrays(default_run.t, default_run.z[None, :], 5.3, 0.5)
    assert arr["a_mix"][0] == m.a_mix
    assert "m/s²" in repr(m)


def test_metrics_errors(default_run):
    # the trace runs to 13/f: cycle 12 would need 5 frames beyond 13/f (§9)
    with pytest.raises(ValueError, match=r"n_cycles=13 at 5.3 Hz: it must reach at least "
                                         r"2.45783 s \(n_cycles/f plus 5 frames"):
        jbr.metrics(default_run, n_cycles=13)
    with pytest.raises(ValueError, match=r"n_measure=0"):
        jbr.metrics(default_run, n_measure=0)
    with pytest.raises(ValueError, match="fps=-1"):
        jbr.metrics(default_run, fps=-1)
    failed = jbr.simulate_batch([jbr.Params(z0_lower=1e-6, tube_l=0.0, lv=0.0)],
                                check_stability=False)[0]
    with pytest.raises(ValueError, match="cannot take metrics of a failed run"):
        jbr.metrics(failed)
