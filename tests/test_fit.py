"""jbr.fit on measurements it did not make.

Every recovery test fits data from ``tests/_refdata.py``: the SciPy reference model
(not the RK4 kernel), its own transducer lag (lsim, not jbr.observe), 0.8 mm position
quantisation, 0.5 kPa pressure noise and a camera offset per run within ±1 ms. The fit
starts from jbr.Params' defaults, none equal to the rig (``_refdata.TRUE_RIG``), and is
told neither the lag nor the offsets. Measured numbers quoted below are for seed 7
(4 operating points, 3 cycles each) unless said otherwise.
"""

import importlib

import numpy as np
import pytest
from scipy.stats import chi2

import _refdata as rd
import jbr
from _refdata import EMPIRICAL, KNOWN_RIG, TRUE_LAG, TRUE_RIG, draw_runs
from jbr.observe import Observation, noise_level, observe

fitmod = importlib.import_module("jbr._estimation")  # the estimation core jbr.fit uses

FREE = (*EMPIRICAL, "lag")
PER_RUN = ("time_offset",)
FLOOR = {"z": rd.Z_STEP / np.sqrt(12), "p": rd.P_NOISE}  # m, Pa: the noise alone
SEED = 7


def _true(name, truth):
    """The generator's value of a fitted name."""
    field, i = fitmod.field_of(name)
    if field == "lag":
        return truth.lag
    if field == "time_offset":
        return truth.time_offsets[i] if i is not None else float(np.mean(truth.time_offsets))
    return getattr(truth.rig, field)


def _fit(runs, **kw):
    kw = dict(free=FREE, per_run=PER_RUN, base=KNOWN_RIG, n_starts=1) | kw
    return jbr.fit(runs, **kw)


@pytest.fixture(scope="module")
def data():
    return draw_runs(SEED)  # ~1 s: four reference solutions, cached for the module


@pytest.fixture(scope="module")
def runs(data):
    return data[0]


@pytest.fixture(scope="module")
def result(runs):
    return _fit(runs, n_starts=2, seed=1)


def test_truth_is_not_a_default():
    p0 = jbr.Params()
    for n in EMPIRICAL:
        assert getattr(TRUE_RIG, n) != getattr(p0, n), n
    assert Observation().lag != TRUE_LAG
    for op in rd.POINTS:
        assert any(op[k] != getattr(p0, k) for k in op), op


def test_generator_agrees_with_kernel_and_observe():
    """The two routes (reference + lsim + Hermite camera, kernel + jbr.observe) agree
    far below the noise: measured 3.1e-6 m and 9.3 Pa."""
    runs, truth = draw_runs(0, z_step=0.0, p_noise=0.0)
    for m, op, off in zip(runs, rd.POINTS, truth.time_offsets):
        tr = jbr.simulate(TRUE_RIG.replace(**op), t_end=m.t[-1] + 0.01, sample_dt=2e-4)
        y = observe(tr, m.t, Observation(lag=TRUE_LAG, time_offset=off))
        assert np.max(np.abs(y["z"] - m.z)) < 1e-5
        for c in ("p_lower", "p_upper"):
            assert np.max(np.abs(y[c] - getattr(m, c))) < 30.0, c


def test_recovers_rig_lag_and_offsets(result, data):
    """Measured: |relative error| ≤ 0.15 % for the rig, 0.34 % for the lag, ≤ 8 µs for
    the offsets; |z| ≤ 2.2."""
    truth = data[1]
    assert set(result.free) == set(FREE) | {f"time_offset[{i}]" for i in range(4)}
    for n in result.free:
        true, got, se = _true(n, truth), result.values[n], result.stderr[n]
        assert abs(got - true) <= 3.0 * se, (n, got, true, se)
        if n.startswith("time_offset"):
            assert abs(got - true) < 20e-6, (n, got, true)
        else:
            assert abs(got - true) <= 0.01 * abs(true), (n, got, true)
    assert result.params.cf == result.values["cf"]
    assert result.params.p_feed == jbr.Params().p_feed  # the rig, not an operating point
    assert result.observation.lag == result.values["lag"]
    assert [o.time_offset for o in result.run_observations] == [
        result.values[f"time_offset[{i}]"] for i in range(4)]


def test_errors_drop_to_the_noise(result):
    """Measured after: z 0.208-0.234 mm (floor 0.231), p 0.47-0.53 kPa (0.5)."""
    for (i, c), after in result.rmse_after.items():
        assert after < result.rmse_before[(i, c)]
        assert after < 1.1 * FLOOR["z" if c == "z" else "p"], (i, c, after)


def test_one_shared_offset_cannot_absorb_per_run_offsets(runs, result):
    """The reason for ``per_run``: with one camera offset for all runs (offsets drawn
    0.25, 0.79, 0.55, -0.55 ms) the misfit stays: measured cost 8995 vs 3137 and a z
    RMSE of 0.95 mm in run 3 (4.1x the floor); cf, fric_beta biased by 2 sigma."""
    shared = _fit(runs, free=(*FREE, "time_offset"), per_run=())
    assert shared.cost > 2.0 * result.cost
    worst = max(v for (i, c), v in shared.rmse_after.items() if c == "z")
    assert worst > 3.0 * FLOOR["z"]


@pytest.mark.parametrize("sign", [1, -1], ids=["lag+0.5ms", "lag-0.5ms"])
def test_a_lag_wrong_by_half_a_millisecond(runs, data, result, sign):
    """What the fit does when told a lag 0.5 ms off (measured +0.5 / -0.5 ms): the
    cost doubles (x1.96 / x2.06); lv takes most of it, biased by -4.3 % / +4.4 %
    (24 standard errors: the error bars do not cover it); the camera offsets move
    by +0.31 / -0.31 ms on average, shifting z to match pressures that arrive late
    (early); the worst pressure RMSE is 1.8x / 1.9x the noise, z up to 1.9x."""
    truth = data[1]
    wrong = _fit(runs, free=EMPIRICAL, observation=Observation(lag=TRUE_LAG + sign * 5e-4))
    assert 1.5 * result.cost < wrong.cost < 3.0 * result.cost
    bias = (wrong.values["lv"] - TRUE_RIG.lv) / TRUE_RIG.lv
    assert 0.02 < -sign * bias < 0.08, bias
    assert abs(wrong.values["lv"] - TRUE_RIG.lv) > 10 * wrong.stderr["lv"]
    shift = np.mean([wrong.values[f"time_offset[{i}]"] - truth.time_offsets[i]
                     for i in range(4)])
    assert 0.15e-3 < sign * shift < 0.5e-3, shift
    worst_p = max(v for (i, c), v in wrong.rmse_after.items() if c != "z")
    assert 1.4 * FLOOR["p"] < worst_p < 2.5 * FLOOR["p"], worst_p


def test_position_only_runs(runs, data):
    """z alone (no pressures, so no lag) still fixes the rig: measured ≤ 0.19 %, |z| ≤
    1.8, z RMSE 0.21-0.23 mm."""
    zr = [jbr.Measurement(m.t, m.z, params=m.params, name=m.name) for m in runs]
    res = _fit(zr, free=EMPIRICAL)
    assert all(c == "z" for (_, c) in res.rmse_after)
    for n in res.free:
        true, got = _true(n, data[1]), res.values[n]
        assert abs(got - true) <= 3.0 * res.stderr[n], (n, got, true)
        if not n.startswith("time_offset"):
            assert abs(got - true) <= 0.01 * abs(true), (n, got, true)
    assert max(res.rmse_after.values()) < 1.1 * FLOOR["z"]


def test_result_api(result):
    text = repr(result)
    assert "cf" in text and "RMSE per run and channel" in text and "ref0" in text
    k = len(result.free)
    assert result.corr.shape == (k, k)
    np.testing.assert_allclose(np.diag(result.corr), 1.0)
    assert list(result.table().index) == list(result.free)
    assert set(result.rmse_table().columns) == {"run", "name", "channel", "before", "after"}
    fig = result.plot(runs=[0, 1])
    assert len(fig.axes) == 4
    assert len(result.start_costs) == 2
    # an interior optimum: no estimate on a bound, and nothing said about bounds
    assert result.at_bound == () and "bound" not in text
    assert set(result.bounds) == set(result.free)
    assert list(result.table()["at_bound"]) == [""] * k


def test_an_estimate_on_its_bound_is_reported(runs):
    """lv's range cut to end 20 % below the generator's value: the fit must stop on the
    upper end and say so (the row, a note, the table, the HTML), and not flag the
    parameters the data fix inside their ranges."""
    hi = 0.8 * TRUE_RIG.lv
    res = _fit(runs, free=EMPIRICAL, bounds={"lv": (0.1, hi)})
    assert "lv" in res.at_bound, repr(res)
    assert res.bound_of("lv") == "upper" and res.values["lv"] == pytest.approx(hi, rel=1e-6)
    assert "cf" not in res.at_bound and "fric_alpha" not in res.at_bound, repr(res)
    text = repr(res)
    assert "at upper bound" in text and f"lv (upper {hi:.5g})" in text, text
    assert res.table().loc["lv", "at_bound"] == "upper"
    assert "on a bound: lv" in res._repr_html_()


def test_one_batched_kernel_call_per_residual_and_jacobian(runs, monkeypatch):
    """One kernel call for the residual and every physical column; the lag and the
    offsets only change the observation and reuse the unperturbed runs."""
    calls = []
    real = fitmod.simulate_batch

    def spy(plist, **kw):
        calls.append(len(plist))
        return real(plist, **kw)

    monkeypatch.setattr(fitmod, "simulate_batch", spy)
    prob = fitmod.Problem(runs, FREE, KNOWN_RIG, per_run=PER_RUN)
    theta = np.array([0.8, 0.5, 30.0, 1.0, 2e-3, 0.0, 1e-4, -1e-4, 0.0])
    r, jac = prob.residuals_and_jacobian(theta)
    assert calls == [len(runs) * (1 + len(EMPIRICAL))]
    assert jac.shape == (r.size, 9) and np.all(np.isfinite(jac))
    # the reused columns equal a fresh simulation's
    for j in (4, 6):
        th = theta.copy()
        th[j] += 1e-3 * prob.scale[j]
        np.testing.assert_allclose(jac[:, j], (prob.residuals(th) - r) / (th[j] - theta[j]),
                                   rtol=1e-9, atol=1e-9)


def test_noise_level_estimator():
    rng = np.random.default_rng(0)
    t = np.arange(0, 2, 1e-3)
    y = 0.05 * np.sin(2 * np.pi * 5 * t) + rng.normal(0, 1e-4, t.size)
    assert noise_level(t, y) == pytest.approx(1e-4, rel=0.1)


def test_observation_model():
    tr = jbr.simulate(n_cycles=2, sample_dt=2e-4)
    t = np.arange(0, 0.3, 1e-3)
    plain = observe(tr, t)
    np.testing.assert_allclose(plain["z"], np.interp(t, tr.t, tr.z))
    shifted = observe(tr, t, Observation(time_offset=1e-3, p_offset=100.0, lag=2e-3))
    np.testing.assert_allclose(shifted["z"][1:], plain["z"][:-1], atol=1e-12)
    assert np.all(np.isfinite(shifted["p_lower"]))
    with pytest.raises(ValueError, match=r"Observation.lag=-1.0: must be in \[0, 0.1\] s"):
        Observation(lag=-1.0)


@pytest.mark.parametrize(("dt", "tau"), [(2e-4, 1e-4), (2e-4, 3.7e-3), (1e-3, 2.5e-3)])
def test_transducer_lag_is_the_exact_first_order_response(dt, tau):
    """The lag filter (the kernel's loop) against two other routes: SciPy's lfilter with
    the same coefficients on noise, and the closed-form response of tau·y' = p − y to a
    ramp from rest, y = t − tau·(1 − e^(−t/tau)), which the first-order hold makes exact."""
    from scipy.signal import lfilter

    from jbr.observe import _lag, _lag_filter

    rng = np.random.default_rng(7)
    x = 3e5 + 1e5 * rng.normal(size=2000)
    b, a, zi = _lag_filter(dt, tau)
    ref, _ = lfilter(b, a, x, zi=np.array([zi]) * x[0])
    np.testing.assert_allclose(_lag(x, dt, tau), ref, rtol=1e-13)
    t = np.arange(400) * dt
    ramp = np.concatenate([np.zeros(5), t[:-5]])  # at rest, then rising 1 Pa/s
    exact = np.where(ramp > 0, ramp - tau * (1 - np.exp(-ramp / tau)), 0.0)
    np.testing.assert_allclose(_lag(ramp, dt, tau), exact, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="x must be one-dimensional, got 2 dimensions"):
        jbr._core.first_order_filter(np.zeros((2, 2)), *b, a[1], 0.0)


@pytest.mark.parametrize(("kw", "exc", "match"), [
    (dict(measurements=[]), ValueError, "measurements is empty"),
    (dict(free=()), ValueError, "free is empty"),
    (dict(free=("cff",)), ValueError, "free parameter 'cff' is neither a Params field"),
    (dict(free=("p_feed",)), ValueError, "part of each run's operating point"),
    (dict(free=("tube_delay",)), ValueError, "is not continuous"),
    (dict(free=("cf", "cf")), ValueError, "free repeats a name"),
    (dict(bounds={"lv": (0, 1)}, free=("cf",)), ValueError, "bounds given for 'lv'"),
    (dict(bounds={"cf": (1.0, 0.5)}, free=("cf",)), ValueError, r"bounds\['cf'\]=\(1.0, 0.5\)"),
    (dict(weights={"q": 1.0}), ValueError, "weights key 'q'"),
    (dict(weights={"z": -1.0}), ValueError, r"weights\['z'\]=-1.0"),
    (dict(n_starts=0), ValueError, "n_starts=0"),
    (dict(measurements=[1, 2]), TypeError, "measurements\\[0\\] is a int"),
    (dict(per_run=("lag",)), ValueError, "per_run name 'lag': only time_offset, p_offset"),
    (dict(free=("cf", "time_offset"), per_run=("time_offset",)), ValueError,
     "'time_offset' is both in free"),
    (dict(per_run=("p_offset", "p_offset")), ValueError, "per_run repeats a name"),
], ids=["empty", "no-free", "unknown", "op-point", "bool", "repeat", "bounds-not-free",
        "bounds-order", "weights-key", "weights-value", "starts", "type", "per-run-lag",
        "per-run-and-free", "per-run-repeat"])
def test_bad_input(runs, kw, exc, match):
    args = dict(measurements=runs[:1]) | kw
    ms = args.pop("measurements")
    with pytest.raises(exc, match=match):
        jbr.fit(ms, **args)


def test_cli_fit(tmp_path, capsys, runs):
    from jbr.cli import main

    for m in runs[:2]:
        m.to_csv(tmp_path / f"{m.name}.csv")
    out = tmp_path / "out"
    rc = main(["fit", str(tmp_path / "*.csv"), "--free", "cf,lv", "--lag", "2ms",
               "--set", "tube_l=0.65", "--starts", "1", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "FitResult" in text and "cf" in text
    assert (out / "fit.png").exists() and (out / "fit_params.json").exists()
    assert main(["fit", str(tmp_path / "nothing*.csv")]) == 2


def test_rounding_covariance():
    """Readings on a pixel grid are recognised (sub-pixel ones are not), and the
    Fourier sum of the rounding covariance equals the direct double sum of the
    sawtooth covariance step²/12·(1 - 6u(1 - u)), u = frac(Δ/step)."""
    rng = np.random.default_rng(3)
    z = 0.05 * np.sin(np.linspace(0, 9, 400)) + 0.06
    assert fitmod.quantum(np.round(z / 8e-4) * 8e-4) == pytest.approx(8e-4)
    assert fitmod.quantum(z) is None
    assert fitmod.quantum(np.zeros(5)) is None
    x = z / 8e-4
    jb = rng.normal(size=(x.size, 3))
    u = np.mod(np.subtract.outer(x, x), 1.0)
    direct = jb.T @ ((1.0 - 6.0 * u * (1.0 - u)) / 12.0) @ jb
    np.testing.assert_allclose(fitmod.quantisation_s(jb, x, 1.0 / 12.0), direct,
                               rtol=0, atol=0.01 * np.abs(direct).max())


# ------------------------------------------------------------------ coverage
def _z2(points, n_cycles, seeds):
    """Per noise seed, δᵀΣ⁻¹δ over every fitted name (rig, lag, offsets), δ the error
    and Σ the fit's covariance; ~ χ²(k) if the standard errors are right. One reference
    trajectory set (cached) receives a fresh camera offset per run and fresh noise
    (pressure noise, and quantisation through the offset) per seed."""
    out = []
    for s in seeds:
        runs, truth = draw_runs(s, points=points, n_cycles=n_cycles)
        res = _fit(runs)
        d = np.array([res.values[n] - _true(n, truth) for n in res.free])
        se = np.array([res.stderr[n] for n in res.free])
        cov = res.corr * np.outer(se, se)
        out.append(float(d @ np.linalg.solve(cov, d)))
    return np.array(out), len(res.free)


def _check_chi2(z2, k):
    """Two-sided 99 % interval of Σ z² ~ χ²(N·k), and proof that it would reject
    standard errors wrong by a factor 1.6 either way."""
    dof = z2.size * k
    lo, hi = chi2.ppf([0.005, 0.995], dof)
    total = float(z2.sum())
    assert lo < total < hi, (total / dof, lo / dof, hi / dof, z2)
    assert total * 1.6**2 > hi and total / 1.6**2 < lo  # the check has the power


def test_uncertainties_are_honest_over_seeds():
    """CI coverage: 20 noise seeds on 2 operating points x 2 cycles, 7 parameters
    (4 rig, lag, 2 offsets). Measured mean z²/k = 1.21 against the 99 % interval
    0.72-1.33 (80 s with the rest of the file on a shared core). The estimator replaced
    by this change (Newey-West on the scores, 20 lags) gave 1.45 on 2 points x 3 cycles,
    24 seeds (interval 0.74-1.30). Without the rounding covariance of the 0.8 mm
    positions (fit._quantisation_s) these seeds gave 1.365, outside: the rounding error
    is a function of the piston's height, correlated between readings at nearby heights
    however far apart in time, which a stationary autocovariance does not see (over 600
    seeds, linearised: 1.16 ± 0.02 without it, 1.05 with it; the fits are linear in the
    noise to 0.001 standard errors and reach the optimum a start at the truth reaches).
    These 20 seeds still sit high (fric_beta/fric_alpha biased by ∓0.7 standard errors
    here, ∓0.26 over the 600: in part the same rounding at every seed where a turning
    point dwells inside one step, which no per-record error bar can remove)."""
    z2, k = _z2(rd.POINTS[2:], 2, range(2000, 2020))
    _check_chi2(z2, k)


@pytest.mark.slow
def test_uncertainties_are_honest_over_seeds_long():
    """The long version: 30 seeds on 4 operating points x 5 cycles (9 parameters).
    Mean z²/k = 1.00 against the 99 % interval 0.79-1.24 (linearised from each seed's
    Jacobian and residuals at the truth; 1.08 there, 1.07 fitted, before the rounding
    covariance; 258 s on a shared core). Over 200 other seeds 0.93 (0.99 before): the
    rounding covariance, for a grid at an unknown phase, is a little conservative
    here, where the grid sits at z = 0 in every seed."""
    z2, k = _z2(rd.POINTS, 5, range(3000, 3030))
    _check_chi2(z2, k)


def test_notebook_html(result):
    html = result._repr_html_()
    assert html.startswith("<table") and "std err" in html and "RMSE per run" in html
    for n in result.free:
        assert f">{n}<" in html


def test_fits_and_diagnoses_run_with_one_blas_thread():
    # the kernel uses every core; OpenBLAS's own threads only spin beside it (jbr/_blas.py)
    from threadpoolctl import threadpool_info, threadpool_limits

    from jbr._blas import one_blas_thread

    def blas_threads():
        return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    with threadpool_limits(limits=2, user_api="blas"):  # as OpenBLAS starts on 2 cores
        before = blas_threads()
        inside = one_blas_thread(blas_threads)()
        after = blas_threads()
    assert before == after == {2} and inside == {1}  # limited inside, restored after
    for fn in (jbr.fit, jbr.diagnose):  # every optimise call runs inside one of them
        assert fn.__wrapped__ is not None and fn.__code__ is one_blas_thread(len).__code__
