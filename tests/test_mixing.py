"""jbr.mixing: concentration variance and CV from frames and video (thesis 1.2, 5.2.2).

Every number is checked against an independent route: closed-form variances of
rendered fields (uniform, stripes, layered, checkerboard, a bed with a void) in exact
rational arithmetic, OpenCV's own Otsu threshold, and the floating-point
``concentration_stats`` against the integer-count route of ``analyse``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from fractions import Fraction

import matplotlib

matplotlib.use("Agg")

import functools
import operator

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jbr import mixing
from jbr.mixing import VesselBox, analyse, concentration_stats
from jbr.mixing.cli import add_subcommand

KEYS = ("mean", "variance", "cv", "variance_lateral", "cv_lateral", "variance_vertical",
        "cv_vertical")


# --------------------------------------------------------------------------- helpers


def msvar(pairs: list[tuple[Fraction, int]]) -> tuple[Fraction, Fraction]:
    """Exact mean and (n - 1) variance of a multiset given as (value, multiplicity)."""
    n = sum(m for _, m in pairs)
    mean = sum(v * m for v, m in pairs) / n
    return mean, sum(m * (v - mean) ** 2 for v, m in pairs) / (n - 1)


def exact_stats(counts: np.ndarray, denom: int) -> dict[str, float]:
    """Thesis 1.2 statistics of the field counts / denom, in rational arithmetic."""
    r, c = counts.shape

    def ms(values: np.ndarray, d: int) -> list[tuple[Fraction, int]]:
        u, k = np.unique(values, return_counts=True)
        return [(Fraction(int(v), d), int(m)) for v, m in zip(u, k)]

    mean, var = msvar(ms(counts.ravel(), denom))
    _, var_l = msvar(ms(counts.sum(axis=0), denom * r))
    _, var_v = msvar(ms(counts.sum(axis=1), denom * c))
    return closed(mean, var, var_l, var_v)


def closed(mean: Fraction, var: Fraction, var_l: Fraction, var_v: Fraction
           ) -> dict[str, float]:
    def cv(v):
        return math.sqrt(v) / mean if mean else float("nan")

    return {"mean": float(mean), "variance": float(var), "cv": cv(var),
            "variance_lateral": float(var_l), "cv_lateral": cv(var_l),
            "variance_vertical": float(var_v), "cv_vertical": cv(var_v)}


def assert_stats(stats: mixing.ConcentrationStats, expected: dict[str, float],
                 rel: float = 1e-12) -> None:
    for k in KEYS:
        got = float(np.asarray(getattr(stats, k)).ravel()[-1])
        assert got == pytest.approx(expected[k], rel=rel, abs=1e-15), k


H, W = 48, 32  # vessel region of the named fields, pixels


def _stripes() -> np.ndarray:
    f = np.zeros((H, W), bool)
    f[:, ::2] = True
    return f


def _layered(k: int = 12) -> np.ndarray:
    f = np.zeros((H, W), bool)
    f[H - k:] = True
    return f


def _checker(s: int = 4) -> np.ndarray:
    i, j = np.indices((H, W))
    return ((i // s + j // s) % 2) == 0


def _void(depth: int = 24, a: int = 6, b: int = 8) -> np.ndarray:
    f = np.zeros((H, W), bool)
    f[H - depth:] = True
    f[H - depth + 8: H - depth + 8 + a, 10:10 + b] = False
    return f


F = Fraction
N = H * W
# Closed forms: (field, cell, threshold, mean, variance, lateral variance, vertical variance)
NAMED = {
    "uniform-full": (np.ones((H, W), bool), 1, 127, F(1), F(0), F(0), F(0)),
    "uniform-cells": (_stripes(), 2, "otsu", F(1, 2), F(0), F(0), F(0)),
    "stripes-pixels": (_stripes(), 1, "otsu", F(1, 2), F(N, N - 1) / 4, F(W, W - 1) / 4,
                       F(0)),
    "layered": (_layered(12), 1, "otsu", F(1, 4), F(N, N - 1) * F(3, 16), F(0),
                F(H, H - 1) * F(3, 16)),
    "checkerboard-cell1": (_checker(4), 1, "otsu", F(1, 2), F(N, N - 1) / 4, F(0), F(0)),
    "checkerboard-cell4": (_checker(4), 4, "otsu", F(1, 2),
                           F(N // 16, N // 16 - 1) / 4, F(0), F(0)),
    "checkerboard-cell8": (_checker(4), 8, "otsu", F(1, 2), F(0), F(0), F(0)),
    "void": (_void(), 1, "otsu", F(720, N), F(N, N - 1) * F(720, N) * F(N - 720, N),
             msvar([(F(24, 48), 24), (F(18, 48), 8)])[1],
             msvar([(F(0), 24), (F(1), 18), (F(3, 4), 6)])[1]),
}


def gray(field: np.ndarray, fg: int = 255, bg: int = 0) -> np.ndarray:
    return np.where(field, fg, bg).astype(np.uint8)


def scene(field: np.ndarray, *, shape: tuple[int, int] = (200, 160), x: int = 50,
          y: int = 40, dy: int = 0, t: int = 5, gap: int = 3, fg: int = 230, bg: int = 15,
          wrap: int = 240) -> np.ndarray:
    """A frame: black, a white wrap (band width t) framing the vessel, sand inside.

    The vessel interior (the field) is at columns x.., rows y + dy.., with a black
    wall of ``gap`` pixels between it and the wrap.
    """
    h, w = field.shape
    f = np.full(shape, bg, np.uint8)
    yy = y + dy
    f[yy - gap - t: yy + h + gap + t, x - gap - t: x + w + gap + t] = wrap
    f[yy - gap: yy + h + gap, x - gap: x + w + gap] = bg
    f[yy: yy + h, x: x + w] = np.where(field, fg, bg)
    return f


# ------------------------------------------------------------ concentration analytics


@pytest.mark.parametrize("case", list(NAMED), ids=list(NAMED))
def test_named_fields_match_closed_forms(case: str) -> None:
    field, cell, thr, mean, var, var_l, var_v = NAMED[case]
    expected = closed(mean, var, var_l, var_v)
    # the floating-point route
    assert_stats(concentration_stats(field, cell=cell), expected)
    # the integer-count route, through analyse: per frame and time-averaged
    frames = np.stack([gray(field)] * 3)
    res = analyse(frames, fps=100.0, cell=cell, threshold=thr)
    assert_stats(res.average, expected)
    for k in KEYS:
        np.testing.assert_allclose(getattr(res.series, k), expected[k], rtol=1e-12,
                                   atol=1e-15)
    np.testing.assert_array_equal(res.frame, mixing.cell_concentration(field, cell))


def test_layered_frame_profiles_and_time_average() -> None:
    # frames alternate between two bed heights -> the average is their mean field
    a, b = _layered(12), _layered(20)
    frames = np.stack([gray(a), gray(b)] * 5)
    res = analyse(frames, fps=1000.0)
    counts = a.astype(int) + b.astype(int)
    assert_stats(res.average, exact_stats(counts, 2))
    np.testing.assert_array_equal(res.frame, counts / 2)
    exp_b = exact_stats(b.astype(int), 1)
    for k in KEYS:
        assert getattr(res.series, k)[1] == pytest.approx(exp_b[k], rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(res.row_profile[0], a.mean(axis=1))
    np.testing.assert_allclose(res.col_profile[1], b.mean(axis=0))


def test_window_selects_frames_by_time() -> None:
    fields = [_layered(k) for k in (4, 8, 12, 16, 20, 24)]
    frames = np.stack([gray(f) for f in fields])
    res = analyse(frames, fps=10.0, window=(0.2, 0.5))  # frames 2, 3, 4
    assert res.window == (2, 5)
    assert res.window_time == pytest.approx((0.2, 0.5))
    counts = sum(f.astype(int) for f in fields[2:5])
    assert_stats(res.average, exact_stats(counts, 3))


def test_windowed_equals_analyse_with_that_window() -> None:
    rng = np.random.default_rng(3)
    frames = (rng.random((12, 24, 20)) < np.linspace(0.1, 0.9, 24)[None, :, None])
    res = analyse(frames, fps=4.0, threshold=127)
    win = res.windowed(1.0)  # 4 frames each: [0,1), [1,2), [2,3)
    assert len(win) == 3
    for i, row in win.iterrows():
        ref = analyse(frames, fps=4.0, threshold=127, window=(row.t_start, row.t_stop))
        for k in ("mean", "variance_lateral", "cv_lateral", "variance_vertical",
                  "cv_vertical"):
            assert row[k] == pytest.approx(getattr(ref.average, k), rel=1e-12), (i, k)
    assert len(res.windowed(1.0, step=0.5)) == 5


@settings(deadline=None, max_examples=60)
@given(
    st.integers(2, 9).flatmap(lambda h: st.integers(2, 9).flatmap(
        lambda w: st.tuples(
            st.lists(st.lists(st.lists(st.booleans(), min_size=w, max_size=w),
                              min_size=h, max_size=h), min_size=1, max_size=3),
            st.integers(1, 3),
        )
    ))
)
def test_random_fields_exact_and_routes_agree(data: tuple[list, int]) -> None:
    frames_l, cell = data
    frames = np.array(frames_l, dtype=bool)
    _, h, w = frames.shape
    if h // cell < 2 or w // cell < 2 or not frames.any():
        return
    res = analyse(frames, fps=1.0, cell=cell, threshold=127)
    counts = mixing.concentration.cell_counts(frames, cell).astype(int)
    assert_stats(res.average, exact_stats(counts.sum(axis=0), len(frames) * cell * cell))
    # float route on each frame agrees with the integer route
    fl = concentration_stats(frames, cell=cell)
    for k in KEYS:
        np.testing.assert_allclose(getattr(res.series, k), getattr(fl, k), rtol=1e-9,
                                   atol=1e-12)


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 2**32 - 1))
def test_symmetries(seed: int) -> None:
    """Flips leave every statistic alone; transposing swaps lateral and vertical."""
    rng = np.random.default_rng(seed)
    f = rng.random((9, 7)) < rng.random()
    if not f.any():
        return
    s = concentration_stats(f)
    for g in (f[::-1], f[:, ::-1]):
        sg = concentration_stats(g)
        for k in KEYS:
            assert getattr(sg, k) == pytest.approx(getattr(s, k), rel=1e-12, abs=1e-15)
    t = concentration_stats(f.T)
    assert t.variance_lateral == pytest.approx(s.variance_vertical, rel=1e-12, abs=1e-15)
    assert t.variance_vertical == pytest.approx(s.variance_lateral, rel=1e-12, abs=1e-15)
    assert t.variance == pytest.approx(s.variance, rel=1e-12)


def test_cell_trims_partial_cells_and_stats_validation() -> None:
    f = np.zeros((10, 7), bool)
    f[:, 6] = True  # the last column does not fill a 2-px cell: dropped
    c = mixing.cell_concentration(f, 2)
    assert c.shape == (5, 3) and not c.any()
    with pytest.raises(ValueError, match="cell=0"):
        mixing.cell_concentration(f, 0)
    with pytest.raises(ValueError, match="cell=4"):
        mixing.cell_concentration(f, 4)  # 7 // 4 = 1 column of cells
    with pytest.raises(ValueError, match="field has shape"):
        concentration_stats(np.ones((1, 5)))
    with pytest.raises(ValueError, match="NaN"):
        concentration_stats(np.full((3, 3), np.nan))
    z = concentration_stats(np.zeros((3, 3)))
    assert z.mean == 0 and math.isnan(z.cv) and math.isnan(z.cv_lateral)


# --------------------------------------------------------------------------- Otsu


def test_otsu_two_levels_and_single_level() -> None:
    assert mixing.otsu_threshold(np.array([0, 255, 0, 255], np.uint8)) == 127
    assert mixing.otsu_threshold(np.array([10, 200], np.uint8)) == 104  # (10 + 199) // 2
    with pytest.raises(ValueError, match="single gray level 7"):
        mixing.otsu_threshold(np.full(5, 7, np.uint8))
    with pytest.raises(ValueError, match="exactly one"):
        mixing.otsu_threshold()


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 2**32 - 1))
def test_otsu_matches_opencv(seed: int) -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(seed)
    lo, hi = rng.integers(0, 100), rng.integers(140, 256)
    n = rng.integers(200, 2000)
    g = np.concatenate([rng.normal(lo, 12, n), rng.normal(hi, 12, 3 * n // 2)])
    g = np.clip(np.rint(g), 0, 255).astype(np.uint8)[None, :]
    t_cv, _ = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t = mixing.otsu_threshold(g)
    # same classes (ties between empty levels may be broken differently)
    assert np.array_equal(g > t, g > t_cv)


def test_classify_threshold_forms() -> None:
    g = np.array([[0, 100, 101, 255]], np.uint8)
    np.testing.assert_array_equal(mixing.classify(g, 100), [[False, False, True, True]])
    np.testing.assert_array_equal(mixing.classify(g, 100.5), [[False, False, True, True]])
    for bad in (-1, 255, "mean", True, None):
        with pytest.raises(ValueError, match="threshold="):
            mixing.classify(g, bad)


# --------------------------------------------------------------------- frame formats


def test_gray_conversion_of_frame_types() -> None:
    f = _void()
    ref = analyse(np.stack([gray(f)] * 2), fps=50.0).average
    bgr = np.repeat(gray(f)[:, :, None], 3, axis=2)
    forms = {
        "bool": np.stack([f] * 2),
        "float": np.stack([f.astype(float)] * 2),
        "bgr": np.stack([bgr] * 2),
        "int16": np.stack([gray(f).astype(np.int16)] * 2),
        "list": [gray(f), gray(f)],
        "generator": (gray(f) for _ in range(2)),
    }
    for name, frames in forms.items():
        got = analyse(frames, fps=50.0).average
        assert got.cv == ref.cv and got.cv_vertical == ref.cv_vertical, name
    cv2 = pytest.importorskip("cv2")
    col = np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    diff = mixing.to_gray(col).astype(int) - cv2.cvtColor(col, cv2.COLOR_BGR2GRAY)
    assert np.abs(diff).max() <= 1
    with pytest.raises(ValueError, match=r"allowed: \[0, 1\]"):
        mixing.to_gray(np.full((4, 4), 2.0))
    with pytest.raises(ValueError, match="0-255"):
        mixing.to_gray(np.full((4, 4), 300, np.int32))


# ------------------------------------------------------------ vessel: find and follow


def test_find_wrap_and_vessel() -> None:
    fr = scene(_void(), x=50, y=40, t=5, gap=3)
    wrap = mixing.find_wrap(fr)
    assert wrap.thickness == 5
    assert wrap.outer == VesselBox(50 - 8, 40 - 8, W + 16, H + 16)
    assert mixing.find_vessel(fr, margin=3) == VesselBox(50, 40, W, H)
    # a bed touching the inside of the band (no wall gap) does not thicken it
    fr2 = scene(_layered(12), gap=0)
    assert mixing.find_wrap(fr2).thickness == 5
    assert mixing.find_vessel(fr2) == VesselBox(50, 40, W, H)
    near = mixing.find_wrap(fr, near=(50, 40, W, H))
    assert near == wrap
    with pytest.raises(ValueError, match="no white wrap"):
        mixing.find_wrap(gray(_layered()))
    with pytest.raises(ValueError, match="no white wrap found around"):
        mixing.find_wrap(fr, near=(0, 0, 10, 10))
    with pytest.raises(ValueError, match="margin"):
        wrap.vessel(40)


def _moving(n: int = 24, amp: int = 30, **kw: object) -> tuple[np.ndarray, np.ndarray]:
    dys = np.round(amp * np.sin(2 * np.pi * np.arange(n) / 9)).astype(int)
    return np.stack([scene(_void(), dy=int(d), y=60, **kw) for d in dys]), dys


@pytest.mark.parametrize("how", ["auto", "box+wrap", "box+marker"])
def test_moving_vessel_is_followed(how: str) -> None:
    frames, dys = _moving()
    box = (50, 60, W, H)
    kw = {"auto": dict(vessel="auto", margin=3),
          "box+wrap": dict(vessel=box, marker="wrap"),
          "box+marker": dict(vessel=box, marker=(50 - 8, 60 - 12, 5, H + 24))}[how]
    res = analyse(frames, fps=500.0, **kw)
    assert res.vessel == VesselBox(*box)
    np.testing.assert_array_equal(res.offset, dys - dys[0])
    np.testing.assert_array_equal(res.frame, _void().astype(float))
    assert_stats(res.average, closed(*NAMED["void"][3:]))
    track = mixing.track_vessel(frames, box, kw.get("marker", "wrap"))
    np.testing.assert_array_equal(track.offset, dys - dys[0])
    assert track.min_score > 0.99 and np.all(res.match_score > 0.99)


def test_fixed_box_without_tracking_smears_the_bed() -> None:
    frames, _ = _moving()
    res = analyse(frames, vessel=(50, 60, W, H), fps=500.0)
    assert res.marker is None and not res.offset.any()
    assert not np.array_equal(res.frame, _void().astype(float))


def test_marker_without_contrast_and_max_shift() -> None:
    frames, dys = _moving()
    with pytest.raises(ValueError, match="no vertical contrast"):
        analyse(frames, vessel=(50, 60, W, H), marker=(0, 0, 10, 10), fps=500.0)
    # motion of 30 px with max_shift=5: an error naming the frame, not a clamp to 5 px
    with pytest.raises(mixing.TrackLostError, match=r"the vessel moved 19 px down at frame 1 "
                       r".* more than max_shift=5; allowed: max_shift >= 19"):
        analyse(frames, vessel="auto", margin=3, fps=500.0, max_shift=5)
    res = analyse(frames, vessel="auto", margin=3, fps=500.0, max_shift=30)
    np.testing.assert_array_equal(res.offset, dys - dys[0])
    with pytest.raises(ValueError, match="max_shift"):
        analyse(frames, vessel="auto", fps=500.0, max_shift=-1)


# ----------------------------------------------------------------- video round trips


def _video_frames(n: int = 30, noise: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    beds = [_void(depth=d) for d in (18, 24, 30)]
    dys = np.round(20 * np.sin(2 * np.pi * np.arange(n) / 11)).astype(int)
    out = []
    for k, d in enumerate(dys):
        f = scene(beds[k % 3], dy=int(d), y=60).astype(float)
        f += rng.normal(0.0, noise, f.shape)
        out.append(np.clip(np.rint(f), 0, 255).astype(np.uint8))
    exact = sum(beds[k % 3].astype(int) for k in range(n))
    return np.stack(out), exact


@pytest.fixture(scope="module")
def videos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    pytest.importorskip("cv2")
    d = tmp_path_factory.mktemp("mixing")
    frames, exact = _video_frames()
    lossy, lossless = d / "trial.mp4", d / "trial.mkv"
    mixing.write_video(lossy, frames, 1000.0, codec="mp4v")
    mixing.write_video(lossless, frames, 1000.0, codec="FFV1")
    return {"mp4v": lossy, "FFV1": lossless, "frames": frames, "exact": exact}


#: Stated tolerance of the lossy (mp4v, default quality) round trip: relative error
#: of every variance and CV of the time-averaged frame, with gray noise sigma = 4.
VIDEO_RTOL = 0.02


@pytest.mark.parametrize("codec", ["FFV1", "mp4v"])
def test_video_round_trip(videos: dict, codec: str) -> None:
    res = analyse(videos[codec], vessel="auto", margin=3)
    assert res.fps == 1000.0 and res.n_frames == 30
    assert res.vessel == VesselBox(50, 60, W, H)
    ref = analyse(videos["frames"], vessel="auto", margin=3, fps=1000.0)
    np.testing.assert_array_equal(res.offset, ref.offset)
    expected = exact_stats(videos["exact"], 30)
    assert_stats(ref.average, expected)  # noise sigma 4 never crosses Otsu's threshold
    assert_stats(res.average, expected, rel=1e-12 if codec == "FFV1" else VIDEO_RTOL)
    frames, fps = mixing.read_video(videos[codec], max_frames=5)
    assert frames.shape == (5, 200, 160) and fps == 1000.0


def test_progress_bar_silent(videos: dict, capsys: pytest.CaptureFixture[str]) -> None:
    analyse(videos["FFV1"], vessel=(50, 60, W, H), progress=False, max_frames=3)
    analyse(videos["FFV1"], vessel=(50, 60, W, H), max_frames=3)  # stderr not a tty
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------------------ bad input


def test_bad_input_clear_errors(videos: dict, tmp_path: object) -> None:
    good = np.stack([gray(_void())] * 2)
    with pytest.raises(ValueError, match="contains no frames"):
        analyse(np.zeros((0, 10, 10), np.uint8), fps=10.0)
    with pytest.raises(ValueError, match="contains no frames"):
        analyse([], fps=10.0)
    empty = os.path.join(str(tmp_path), "empty.mp4")
    open(empty, "wb").close()
    with pytest.raises(ValueError, match=r"empty \(0 bytes\)"):
        analyse(empty, fps=10.0)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        analyse(os.path.join(str(tmp_path), "missing.mp4"))
    with pytest.raises(ValueError, match=r"vessel=\(20, 10, 20, 10\).*outside the 32 x 48"):
        analyse(good, vessel=(20, 10, 20, 10), fps=10.0)
    with pytest.raises(ValueError, match="vessel="):
        analyse(good, vessel=(1, 2, 3), fps=10.0)
    with pytest.raises(ValueError, match="vessel="):
        analyse(good, vessel=(-1, 0, 5, 5), fps=10.0)
    black = np.zeros((4, 20, 20), np.uint8)
    with pytest.raises(ValueError, match=r"no sand found.*all-black"):
        analyse(black, fps=10.0)
    with pytest.raises(ValueError, match=r"no sand found.*all-black"):
        analyse(black, fps=10.0, threshold=100)
    noisy = np.random.default_rng(0).integers(0, 12, (4, 20, 20)).astype(np.uint8)
    with pytest.raises(ValueError, match="differ by only"):
        analyse(noisy, fps=10.0)
    with pytest.raises(ValueError, match="single gray level 255"):
        analyse(np.full((2, 8, 8), 255, np.uint8), fps=10.0)
    with pytest.raises(ValueError, match=r"fps=500 does not match the 1000 fps"):
        analyse(videos["FFV1"], fps=500.0)
    res = analyse(videos["FFV1"], fps=500.0, check_fps=False, vessel=(50, 60, W, H),
                  max_frames=2)
    assert res.time[1] == pytest.approx(1 / 500)
    with pytest.raises(ValueError, match="fps=None but"):
        analyse(good)
    for bad in (0, -5.0, float("nan"), "fast"):
        with pytest.raises(ValueError, match="fps="):
            analyse(good, fps=bad)
    with pytest.raises(ValueError, match="frame 1 has shape"):
        analyse([gray(_void()), np.zeros((5, 5), np.uint8)], fps=10.0)
    with pytest.raises(ValueError, match="window="):
        analyse(good, fps=10.0, window=(5.0, 6.0))
    with pytest.raises(ValueError, match="window="):
        analyse(good, fps=10.0, window=(0.2, 0.1))
    with pytest.raises(ValueError, match="cell="):
        analyse(good, fps=10.0, cell=30)
    with pytest.raises(ValueError, match="marker="):
        analyse(good, fps=10.0, marker="led")
    with pytest.raises(ValueError, match="video_or_frames="):
        analyse(42, fps=10.0)
    with pytest.raises(ValueError, match="margin=3 applies only to vessel='auto'"):
        analyse(good, fps=10.0, margin=3)
    with pytest.raises(ValueError, match="max_frames="):
        analyse(good, fps=10.0, max_frames=0)
    with pytest.raises(ValueError, match="frames array has shape"):
        analyse(np.zeros((4, 4), np.uint8), fps=10.0)


def test_without_opencv(monkeypatch: pytest.MonkeyPatch, videos: dict) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # "import cv2" now fails
    with pytest.raises(ImportError, match=r"pip install jbr\[video\]"):
        analyse(videos["FFV1"])
    with pytest.raises(ImportError, match=r"pip install jbr\[video\]"):
        mixing.write_video("x.mp4", [np.zeros((4, 4), np.uint8)], 10.0)
    res = analyse(np.stack([gray(_void())] * 2), fps=10.0)  # arrays need no OpenCV
    assert res.cv_vertical > 0


def test_import_does_not_load_opencv() -> None:
    code = ("import sys; sys.modules['cv2'] = None\n"
            "import numpy as np, jbr.mixing as m\n"
            "f = np.zeros((3, 8, 8), np.uint8); f[:, 4:] = 255\n"
            "print(m.analyse(f, fps=1.0).cv_vertical)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) == pytest.approx(math.sqrt(8 / 7))


# --------------------------------------------------------------- results and plots


def test_result_converters_and_repr() -> None:
    frames, dys = _moving(n=9)
    res = analyse(frames, vessel="auto", margin=3, fps=500.0)
    r = repr(res)
    assert "9 frames at 500 fps" in r and "CV vertical" in r
    html = res._repr_html_()  # a Jupyter cell's table
    assert html.startswith("<table") and "CV vertical" in html and f"{res.cv_vertical:.4g}" in html
    df = res.to_pandas()
    assert list(df.columns) == ["offset_px", "match_score", *KEYS]
    assert df.index.name == "time_s"
    np.testing.assert_array_equal(df.offset_px, dys - dys[0])
    assert df.attrs["average_cv_vertical"] == res.cv_vertical
    ds = res.to_xarray()
    assert ds.frame.shape == (H, W) and ds.time.attrs["units"] == "s"
    np.testing.assert_array_equal(ds.cv_lateral.values, res.series.cv_lateral)
    s = res.average.to_pandas()
    assert isinstance(s, pd.Series) and s["cv_lateral"] == res.cv_lateral
    assert isinstance(res.series.to_pandas(), pd.DataFrame)
    assert "ConcentrationStats(9 frames" in repr(res.series)
    with pytest.raises(AttributeError):
        res.fps = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="length="):
        res.windowed(-1.0)
    with pytest.raises(ValueError, match="length="):
        res.windowed(1.0)  # longer than the video


def test_result_plots() -> None:
    frames, _ = _moving(n=9)
    res = analyse(frames, vessel="auto", margin=3, fps=500.0)
    for kind in ("frame", "series"):
        fig = res.plot(kind)
        assert fig.axes
        plt.close(fig)
    with pytest.raises(ValueError, match="kind="):
        res.plot("histogram")


# ---------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jbr")
    add_subcommand(p.add_subparsers(dest="command", required=True))
    return p


def test_cli_writes_outputs(videos: dict, tmp_path: object,
                            capsys: pytest.CaptureFixture[str]) -> None:
    d = str(tmp_path)
    outs = [os.path.join(d, n) for n in ("mix.csv", "mix.json", "mix.png", "mix.nc")]
    args = _parser().parse_args(
        ["mixing", str(videos["FFV1"]), "--vessel", "50,60,32,48", "--track", "wrap",
         "--fps", "1000", "--window", "0,0.02", "--windowed", "0.01", "--no-progress",
         *functools.reduce(operator.iadd, (["--out", o] for o in outs), [])])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    ref = analyse(videos["FFV1"], vessel=(50, 60, W, H), marker="wrap", window=(0, 0.02))
    assert f"CV vertical {ref.cv_vertical:.6g}" in out
    df = pd.read_csv(outs[0], index_col=0)
    np.testing.assert_allclose(df.cv_vertical, ref.series.cv_vertical, rtol=1e-12)
    with open(outs[1]) as fh:
        summary = json.load(fh)
    assert summary["average_cv_lateral"] == pytest.approx(ref.cv_lateral, rel=1e-12)
    for p in (outs[2], os.path.join(d, "mix_series.png"), os.path.join(d, "mix_windows.csv"),
              outs[3]):
        assert os.path.getsize(p) > 0


def test_cli_errors_and_help(tmp_path: object, capsys: pytest.CaptureFixture[str]) -> None:
    p = _parser()
    args = p.parse_args(["mixing", os.path.join(str(tmp_path), "none.mp4")])
    assert args.func(args) == 2
    assert "jbr mixing: error:" in capsys.readouterr().err
    args = p.parse_args(["mixing", "x.mp4", "--out", "result.xlsx"])
    assert args.func(args) == 2
    assert "--out='result.xlsx'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        p.parse_args(["mixing", "--help"])
    helptext = capsys.readouterr().out
    for opt in ("--vessel", "--fps", "--threshold", "--cell", "--window", "--out",
                "--track"):
        assert opt in helptext
