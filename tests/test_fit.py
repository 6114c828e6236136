"""jbr.fit: recovery of known parameters from corrupted synthetic runs, honest
uncertainties, the batched residual evaluation and the error paths."""

import numpy as np
import pytest

import jbr
import importlib
from jbr.observe import Observation, noise_level, observe
from synthetic import OPERATING_POINTS, TRUE_RIG, make_runs

fitmod = importlib.import_module("jbr.fit")  # the module (jbr.fit is the function)

FREE = ("cf", "lv", "fric_beta", "fric_alpha")


@pytest.fixture(scope="module")
def runs():
    return make_runs(seed=0)


@pytest.fixture(scope="module")
def result(runs):
    return jbr.fit(runs, observation=Observation(lag=2e-3), n_starts=2, seed=1)


def test_recovers_truth_within_uncertainty_and_5_percent(result):
    for n in FREE:
        true = getattr(TRUE_RIG, n)
        err = result.values[n] - true
        assert abs(err) <= 0.05 * abs(true), (n, result.values[n], true)
        assert abs(err) <= 3.0 * result.stderr[n], (n, err, result.stderr[n])
    assert result.params.cf == result.values["cf"]
    assert result.params.p_feed == jbr.Params().p_feed  # the rig, not an operating point


def test_errors_drop_to_the_noise(result):
    for (i, c), after in result.rmse_after.items():
        before = result.rmse_before[(i, c)]
        assert after < before
        noise = 0.8e-3 / np.sqrt(12) if c == "z" else 500.0
        assert after < 1.3 * noise, (i, c, after)


def test_result_api(result):
    text = repr(result)
    assert "cf" in text and "RMSE per run and channel" in text and "run0" in text
    assert result.corr.shape == (4, 4)
    np.testing.assert_allclose(np.diag(result.corr), 1.0)
    assert list(result.table().index) == list(FREE)
    assert set(result.rmse_table().columns) == {"run", "name", "channel", "before", "after"}
    fig = result.plot(runs=[0, 1])
    assert len(fig.axes) == 4
    assert len(result.start_costs) == 2


def test_one_batched_kernel_call_per_residual_and_jacobian(runs, monkeypatch):
    calls = []
    real = fitmod.simulate_batch

    def spy(plist, **kw):
        calls.append(len(plist))
        return real(plist, **kw)

    monkeypatch.setattr(fitmod, "simulate_batch", spy)
    prob = fitmod.Problem(runs, FREE, jbr.Params(), observation=Observation(lag=2e-3))
    r, jac = prob.residuals_and_jacobian(np.array([0.8, 0.5, 30.0, 1.0]))
    assert calls == [len(runs) * (1 + len(FREE))]
    assert jac.shape == (r.size, 4) and np.all(np.isfinite(jac))


def test_position_only_runs_and_a_fitted_nuisance():
    runs = make_runs(points=OPERATING_POINTS[:4], pressures=False, lag=0.0, seed=3)
    res = jbr.fit(runs, free=("cf", "lv"), base=TRUE_RIG.replace(cf=0.8, lv=0.5), n_starts=1)
    assert res.values["cf"] == pytest.approx(0.65, rel=0.02)
    assert all(c == "z" for (_, c) in res.rmse_after)
    lagged = make_runs(points=OPERATING_POINTS[:4], lag=3e-3, seed=4)
    res = jbr.fit(lagged, free=("cf", "lag"), base=TRUE_RIG.replace(cf=0.7), n_starts=1)
    assert res.values["lag"] == pytest.approx(3e-3, rel=0.1)
    assert res.observation.lag == res.values["lag"]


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
], ids=["empty", "no-free", "unknown", "op-point", "bool", "repeat", "bounds-not-free",
        "bounds-order", "weights-key", "weights-value", "starts", "type"])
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
               "--set", "fric_beta=45", "--set", "fric_alpha=1.15", "--starts", "1",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "FitResult" in text and "cf" in text
    assert (out / "fit.png").exists() and (out / "fit_params.json").exists()
    assert main(["fit", str(tmp_path / "nothing*.csv")]) == 2


@pytest.mark.slow
def test_uncertainties_are_honest_over_seeds():
    """Coverage: over 8 noise seeds, the standardised errors (fitted − true)/stderr of
    the four parameters behave like standard normals (mean square near 1, few beyond
    3σ)."""
    zs = []
    for seed in range(8):
        runs = make_runs(seed=100 + seed, time_offset=0.0)
        res = jbr.fit(runs, observation=Observation(lag=2e-3), n_starts=1)
        zs += [(res.values[n] - getattr(TRUE_RIG, n)) / res.stderr[n] for n in FREE]
    zs = np.array(zs)
    assert 0.3 < np.mean(zs**2) < 2.5, zs
    assert np.mean(np.abs(zs) > 3) <= 0.1, zs
