"""jbr.mixing.threshold: the acceleration above which mixing is good (thesis 5.2.3).

Planted thresholds are recovered from noisy synthetic (a_mix, CV) trials, noiseless
hinges exactly; the logistic fit is checked against an independent SciPy optimiser,
and both estimators against their equivariances (shifting/scaling the accelerations).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jbr import mixing

A_STAR = 55.0  # m/s², the thesis' threshold


def trials(seed: int, n: int = 40, noise: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """CV falls 0.01 per m/s² up to A_STAR, then stays at 0.12; Gaussian noise."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(15.0, 130.0, n)
    cv = 0.12 + 0.01 * np.maximum(A_STAR - a, 0.0) + rng.normal(0.0, noise, n)
    return a, cv


def test_segmented_recovers_planted_threshold() -> None:
    est, covered = [], 0
    for seed in range(10):
        a, cv = trials(seed)
        r = mixing.threshold(cv, a, n_boot=200, seed=seed)
        est.append(r.a_threshold)
        covered += r.ci[0] <= A_STAR <= r.ci[1]
        assert abs(r.a_threshold - A_STAR) < 6.0
        assert r.params["slope_below"] == pytest.approx(-0.01, rel=0.3)
        assert r.params["level"] == pytest.approx(0.12, abs=0.03)
    assert np.mean(est) == pytest.approx(A_STAR, abs=1.5)
    assert covered >= 8  # 95% intervals (a few percent under-coverage is usual)


@pytest.mark.parametrize("flat_above", [True, False], ids=["flat", "two-slope"])
def test_segmented_noiseless_hinge_exact(flat_above: bool) -> None:
    a = np.linspace(10.0, 120.0, 23)
    above = 0.0 if flat_above else -0.0004
    cv = 0.1 - 0.008 * np.minimum(a - 57.3, 0) + above * np.maximum(a - 57.3, 0)
    r = mixing.threshold(cv, a, flat_above=flat_above, n_boot=50)
    assert r.a_threshold == pytest.approx(57.3, abs=1e-4)
    assert r.params["slope_below"] == pytest.approx(-0.008, rel=1e-4)
    assert r.params["slope_above"] == pytest.approx(above, abs=1e-7)
    assert r.params["r2"] == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(r.predict(a), cv, atol=1e-6)
    assert r.ci[0] == pytest.approx(57.3, abs=1.0) and r.ci[1] == pytest.approx(57.3, abs=1.0)


def _labels(seed: int, n: int = 80) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.uniform(15.0, 130.0, n)
    good = rng.random(n) < 1.0 / (1.0 + np.exp(-(a - A_STAR) / 4.0))
    return a, good


def test_logistic_recovers_planted_threshold() -> None:
    est = []
    for seed in range(10):
        a, good = _labels(seed)
        r = mixing.threshold(np.where(good, 0.1, 0.4), a, method="logistic",
                             cv_good=0.2, n_boot=200, seed=seed)
        np.testing.assert_array_equal(r.good, good)
        est.append(r.a_threshold)
        assert r.ci[0] < r.a_threshold < r.ci[1]
    assert np.mean(est) == pytest.approx(A_STAR, abs=2.5)


def test_logistic_matches_scipy() -> None:
    from scipy.optimize import minimize

    a, good = _labels(3, n=50)
    ridge = 1e-3
    r = mixing.threshold(np.zeros(a.size), a, method="logistic", good=good, n_boot=0,
                         ridge=ridge)
    z = (a - a.mean()) / a.std()
    y = good.astype(float)

    def nll(b: np.ndarray) -> float:
        eta = b[0] + b[1] * z
        return float(np.sum(np.logaddexp(0, eta) - y * eta) + 0.5 * ridge * b[1] ** 2)

    ref = minimize(nll, [0.0, 1.0], method="Nelder-Mead",
                   options={"xatol": 1e-11, "fatol": 1e-14, "maxiter": 20000})
    a50 = a.mean() - a.std() * ref.x[0] / ref.x[1]
    assert r.a_threshold == pytest.approx(a50, rel=1e-6)
    assert np.isnan(r.ci[0]) and r.boot.size == 0


def test_logistic_separated_classes_stay_finite() -> None:
    a = np.array([20, 30, 40, 50, 60, 70, 80, 90.0])
    r = mixing.threshold(np.zeros(8), a, method="logistic", good=a > 55, n_boot=100)
    assert 50.0 < r.a_threshold < 60.0
    assert np.isfinite(r.ci).all()


@settings(deadline=None, max_examples=15)
@given(st.integers(0, 2**32 - 1), st.floats(-40.0, 200.0), st.floats(0.5, 3.0))
def test_equivariance(seed: int, shift: float, factor: float) -> None:
    a, cv = trials(seed % 1000, n=30)
    r = mixing.threshold(cv, a, n_boot=0)
    r2 = mixing.threshold(cv * factor, a + shift, n_boot=0)  # CV scale: same breakpoint
    assert r2.a_threshold == pytest.approx(r.a_threshold + shift, abs=1e-3)
    al, good = _labels(seed % 1000, n=40)
    zeros = np.zeros(al.size)
    lg = mixing.threshold(zeros, al, method="logistic", good=good, n_boot=0)
    lg2 = mixing.threshold(zeros, factor * al + shift, method="logistic", good=good,
                           n_boot=0)
    assert lg2.a_threshold == pytest.approx(factor * lg.a_threshold + shift, rel=1e-6,
                                            abs=1e-6)


def test_threshold_bad_input() -> None:
    a, cv = trials(0, n=20)
    with pytest.raises(ValueError, match="cv_values has 19 values and a_mix_values 20"):
        mixing.threshold(cv[:-1], a)
    with pytest.raises(ValueError, match=r"a_mix_values\[3\] = nan"):
        mixing.threshold(cv, np.where(np.arange(20) == 3, np.nan, a))
    with pytest.raises(ValueError, match="distinct values"):
        mixing.threshold(cv[:5], a[:5])
    with pytest.raises(ValueError, match="method="):
        mixing.threshold(cv, a, method="tree")
    with pytest.raises(ValueError, match="exactly one of cv_good"):
        mixing.threshold(cv, a, method="logistic")
    with pytest.raises(ValueError, match="all 20 trials are well mixed"):
        mixing.threshold(cv, a, method="logistic", cv_good=10.0)
    with pytest.raises(ValueError, match="cv_good/good are for"):
        mixing.threshold(cv, a, cv_good=0.2)
    with pytest.raises(ValueError, match="good has shape"):
        mixing.threshold(cv, a, method="logistic", good=[True, False])
    for kw in ({"n_boot": -1}, {"ci": 1.5}, {"min_side": 1}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            mixing.threshold(cv, a, **kw)
    with pytest.raises(ValueError, match="shape"):
        mixing.threshold(np.ones((2, 10)), np.ones((2, 10)))


def test_threshold_result_api() -> None:
    a, cv = trials(1)
    r = mixing.threshold(cv, a, n_boot=100, ci=0.9)
    assert "segmented: a_mix* =" in repr(r) and "90% CI" in repr(r)
    df = r.to_pandas()
    assert list(df.columns) == ["a", "cv", "fitted"]
    assert df.attrs["a_threshold"] == r.a_threshold and df.attrs["units"] == "m/s^2"
    with pytest.raises(AttributeError):
        r.a_threshold = 1.0  # type: ignore[misc]
    lg = mixing.threshold(cv, a, method="logistic", cv_good=0.2, n_boot=50)
    assert "good" in lg.to_pandas().columns
    p = lg.predict([0.0, 1e4])
    assert p[0] < 0.01 and p[1] > 0.99
    for res in (r, lg):
        fig = res.plot()
        assert fig.axes
        plt.close(fig)


def test_plot_cv_motion() -> None:
    rng = np.random.default_rng(0)
    n = 8
    up, down = rng.uniform(30, 120, n), rng.uniform(30, 120, n)
    amp = rng.uniform(0.01, 0.05, n)
    cv = rng.uniform(0.1, 0.5, (n, 3))  # three windows per trial: min-max bars
    model = {"a_up": up * 1.1, "a_down": down * 0.9, "amplitude": amp}
    thr = mixing.threshold(cv.mean(1), np.minimum(up, down), n_boot=20, min_side=2)
    fig = mixing.plot_cv_motion(cv, a_up=up, a_down=down, amplitude=amp, model=model,
                                threshold=thr)
    labels = [ax.get_xlabel() for ax in fig.axes if ax.get_visible()]
    assert len(labels) == 5 and any("a_mix" in s for s in labels)
    plt.close(fig)
    fig = mixing.plot_cv_motion(cv[:, 0], model={"a_mix": up})  # model values only
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 1
    plt.close(fig)
    with pytest.raises(ValueError, match="at least one of"):
        mixing.plot_cv_motion(cv)
    with pytest.raises(ValueError, match=r"measured a_up has shape \(3,\)"):
        mixing.plot_cv_motion(cv, a_up=up[:3])
