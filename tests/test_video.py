"""Red-LED tracking on videos rendered and encoded here with OpenCV."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest

import jbr
from jbr.measure import TrackResult, track_led

cv2 = pytest.importorskip("cv2")

H, W = 440, 96  # px; a 381 px stroke at the thesis' 1.25 px/mm fits
N = 150
FPS = 500.0
DROPPED = (5, 6, 70)  # LED absent
DOUBLE = (100,)  # a second, equally red blob: ambiguous
OP = dict(p_feed=jbr.psig(25), frequency=5.3, m_load=3.951)


def _truth(n=N):
    k = np.arange(n)
    y = 40.0 + 180.0 * (1 - np.cos(2 * np.pi * 2.3 * k / n))  # rows 40..400, px
    x = 48.123 + 3.0 * np.sin(2 * np.pi * k / n)
    return x, y


def _blob(xx, yy, x, y, sigma):
    return np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma**2))


def render(
    n=N,
    *,
    sigma=1.8,
    amp=220.0,
    noise=6.0,
    blur=0.8,
    seed=0,
    dropped=DROPPED,
    double=DOUBLE,
):
    """BGR uint8 frames: a red Gaussian dot on a dark, noisy background, blurred."""
    rng = np.random.default_rng(seed)
    x, y = _truth(n)
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    frames = np.empty((n, H, W, 3), np.uint8)
    for i in range(n):
        f = np.full((H, W, 3), 14.0)
        if i not in dropped:
            g = _blob(xx, yy, x[i], y[i], sigma)
            if i in double:
                g = g + _blob(
                    xx, yy, x[i] + 25, y[i] - 60 if y[i] > 100 else y[i] + 60, sigma
                )
            f += amp * g[..., None] * np.array([0.12, 0.15, 1.0])  # B, G, R
        f = cv2.GaussianBlur(f, (0, 0), blur)
        f += rng.normal(0.0, noise, f.shape)
        frames[i] = np.clip(np.round(f), 0, 255).astype(np.uint8)
    return frames


def encode(frames, path, fourcc, fps=FPS):
    wr = cv2.VideoWriter(
        str(path),
        cv2.VideoWriter_fourcc(*fourcc),
        fps,
        (frames.shape[2], frames.shape[1]),
    )
    assert wr.isOpened(), f"codec {fourcc} unavailable"
    for f in frames:
        wr.write(f)
    wr.release()
    return path


@pytest.fixture(scope="module")
def frames():
    return render()


@pytest.fixture(
    scope="module",
    params=[("MJPG", ".avi"), ("mp4v", ".mp4")],
    ids=["mjpg-avi", "mp4v-mp4"],
)
def video(request, frames, tmp_path_factory):
    fourcc, ext = request.param
    return encode(frames, tmp_path_factory.mktemp("video") / f"run01{ext}", fourcc)


def _rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


# ------------------------------------------------------------------ accuracy
def test_encoded_video_is_tracked_within_0p3_px(video):
    r = track_led(video, px_per_mm=1.25)
    x, y = _truth()
    ok = np.isfinite(r.y_px)
    assert set(np.flatnonzero(~ok)) == set(DROPPED + DOUBLE)
    assert _rms(r.y_px[ok], y[ok]) < 0.3
    assert _rms(r.x_px[ok], x[ok]) < 0.3
    assert r.fps == FPS and r.n_frames == N  # the rate stored in the file
    np.testing.assert_allclose(r.t, np.arange(N) / FPS)
    # z: up positive (image rows grow downward), from the lowest LED position
    assert r.y0_px == pytest.approx(np.nanmax(r.y_px))
    np.testing.assert_allclose(r.z[ok], (r.y0_px - r.y_px[ok]) / 1250.0)
    z_true = (y.max() - y) / 1250.0
    assert _rms(r.z[ok], z_true[ok]) < 0.3 / 1250.0 + 1e-4
    i_top = int(np.nanargmin(r.y_px))
    assert r.z[i_top] == pytest.approx(np.nanmax(r.z))


def test_rejected_frames_are_reported_with_reasons(video):
    r = track_led(video, px_per_mm=1.25)
    assert r.rejected_indices == (5, 6, 70, 100)
    reasons = {f.index: f.reason for f in r.rejected}
    assert reasons == {5: "absent", 6: "absent", 70: "absent", 100: "ambiguous"}
    amb = r.rejected[-1]
    assert amb.t == pytest.approx(100 / FPS) and "2 red blobs" in amb.detail
    assert np.isnan(r.z[[5, 6, 70, 100]]).all()
    rr = repr(r)
    assert (
        "150 frames at 500 fps, 146 tracked, 4 rejected (absent: 3, ambiguous: 1)" in rr
    )
    assert "1.25 px/mm" in rr


def test_plot_shows_track_and_rejections(video):
    r = track_led(video, px_per_mm=1.25)
    fig = r.plot()
    ax_z, ax_xy = fig.axes[:2]
    labels = ax_z.get_legend_handles_labels()[1]
    assert labels == ["z", "rejected: absent (3)", "rejected: ambiguous (1)"]
    np.testing.assert_allclose(ax_z.lines[0].get_ydata(), r.z * 1e3)
    assert ax_xy.yaxis_inverted()  # image rows grow downwards
    assert len(ax_xy.collections[0].get_offsets()) == 146
    with pytest.raises(ValueError, match="axes: need 2 axes"):
        r.plot(axes=[ax_z])


def test_raw_frames_are_more_accurate_still(frames):
    r = track_led(frames, fps=FPS, px_per_mm=1.25)
    x, y = _truth()
    ok = np.isfinite(r.y_px)
    assert _rms(r.y_px[ok], y[ok]) < 0.1 and _rms(r.x_px[ok], x[ok]) < 0.1
    assert r.source == "<frames>"


def test_lists_generators_and_rgb_frames(frames):
    sub = frames[:20]
    a = track_led(list(sub), fps=FPS, px_per_mm=1.25)
    b = track_led((f for f in sub), fps=FPS, px_per_mm=1.25, progress=False)
    c = track_led(sub[..., ::-1].copy(), fps=FPS, px_per_mm=1.25, channel_order="rgb")
    for other in (b, c):
        np.testing.assert_array_equal(a.y_px, other.y_px)
    # BGR frames read as RGB put the dot in blue: nothing found
    d = track_led(sub, fps=FPS, px_per_mm=1.25, channel_order="rgb")
    assert {f.reason for f in d.rejected} == {"absent"} and len(d.rejected) == 20


# ------------------------------------------------------------------ calibration
def test_scale_from_a_full_stroke_trial(frames):
    _x, y = _truth()
    r = track_led(frames, fps=FPS, stroke_px="auto", stroke=0.3048)
    assert r.stroke_px == pytest.approx(y.max() - y.min(), abs=0.2)
    assert r.px_per_m == pytest.approx(r.stroke_px / 0.3048)
    assert np.nanmax(r.z) == pytest.approx(0.3048) and np.nanmin(r.z) == 0.0
    # the trial's scale and zero carried over to another run
    s = track_led(frames[:40], fps=FPS, px_per_mm=r.px_per_mm, y0_px=r.y0_px)
    np.testing.assert_allclose(s.z, r.z[:40])
    q = track_led(frames[:40], fps=FPS, stroke_px=r.stroke_px, y0_px=r.y0_px)
    np.testing.assert_allclose(q.z, r.z[:40])


def test_fps_override_t0_and_max_frames(video):
    r = track_led(video, px_per_mm=1.25, fps=2000.0, t0=1.5, max_frames=30)
    assert r.n_frames == 30 and r.fps == 2000.0
    np.testing.assert_allclose(r.t, 1.5 + np.arange(30) / 2000.0)


def test_roi_excludes_a_distractor(frames):
    f = frames[:3].copy()
    f[:, 5:15, 80:92, 2] = 250  # a red square at the top right
    assert {r.reason for r in track_led(f, fps=FPS, px_per_mm=1.25).rejected} == {
        "ambiguous"
    }
    r = track_led(f, fps=FPS, px_per_mm=1.25, roi=(0, 20, W, H - 20))
    assert not r.rejected
    ref = track_led(frames[:3], fps=FPS, px_per_mm=1.25)
    np.testing.assert_allclose(r.y_px, ref.y_px)  # positions stay full-frame


def test_edge_and_too_large_blobs_are_rejected():
    f = np.full((3, 60, 40, 3), 10, np.uint8)
    f[0, 0:5, 10:15, 2] = 240  # touches the top border
    f[1, 20:40, 5:35, 2] = 240  # 600 px
    f[2, 25:30, 20:25, 2] = 240
    r = track_led(f, fps=100, px_per_mm=1.0, max_area=100)
    assert [x.reason for x in r.rejected] == ["edge", "too large"]
    assert r.y_px[2] == pytest.approx(27.0) and r.x_px[2] == pytest.approx(22.0)


def test_saturated_white_core_is_still_centred():
    yy, xx = np.mgrid[0:80, 0:60].astype(float)
    g, c = _blob(xx, yy, 30.3, 41.7, 3.0), _blob(xx, yy, 30.3, 41.7, 1.2)
    f = np.full((80, 60, 3), 10.0)
    f[..., 2] += 400 * g
    f[..., 1] += 40 * g + 300 * c
    f[..., 0] += 30 * g + 300 * c
    r = track_led(np.clip(f, 0, 255).astype(np.uint8)[None], fps=1, px_per_mm=1)
    assert r.x_px[0] == pytest.approx(30.3, abs=0.05)
    assert r.y_px[0] == pytest.approx(41.7, abs=0.05)


# ------------------------------------------------------------------ results
def test_to_measurement_and_pandas(video):
    r = track_led(video, px_per_mm=1.25)
    m = r.to_measurement(**OP)
    assert m.name == "run01"
    assert m.gaps == ((5, 7), (70, 71), (100, 101))
    assert m.metadata["rejected_frames"] == [
        [5, "absent"],
        [6, "absent"],
        [70, "absent"],
        [100, "ambiguous"],
    ]
    assert m.metadata["px_per_mm"] == 1.25
    np.testing.assert_array_equal(m.z, r.z)
    m2 = r.to_measurement(jbr.Params(**OP), name="x", metadata={"operator": "jc"})
    assert m2.name == "x" and m2.metadata["operator"] == "jc"
    df = r.to_pandas()
    assert list(df.columns) == ["z", "x_px", "y_px", "rejected"]
    assert df["rejected"].iloc[100] == "ambiguous" and df.index.name == "t"
    assert df.attrs["fps"] == FPS


def test_to_measurement_interpolates_pressures_from_another_clock(frames):
    r = track_led(frames, fps=FPS, px_per_mm=1.25)
    t = np.arange(0, 0.31, 1e-3)
    daq = pd.DataFrame({"t": t, "p_lower": 1.5e5 + 1e5 * t, "p_upper": 2.5e5 - 1e5 * t})
    m = r.to_measurement(pressures=daq, **OP)
    np.testing.assert_allclose(m.p_lower, 1.5e5 + 1e5 * r.t)
    np.testing.assert_allclose(m.p_upper, 2.5e5 - 1e5 * r.t)
    m1 = r.to_measurement(pressures=daq.set_index("t")[["p_upper"]], **OP)
    assert m1.p_lower is None and m1.p_upper is not None
    with pytest.raises(
        ValueError,
        match=r"pressures: cover t = 0..0.1 s but the video "
        r"spans 0..0.298 s",
    ):
        r.to_measurement(pressures=daq[daq.t <= 0.1], **OP)
    with pytest.raises(ValueError, match=r"pressures: need a 't' column or index"):
        r.to_measurement(pressures={"p_lower": [1.0, 2.0]}, **OP)
    with pytest.raises(ValueError, match=r"pressures: no p_lower or p_upper column"):
        r.to_measurement(pressures=daq[["t"]], **OP)
    with pytest.raises(ValueError, match=r"pressures: t must be strictly increasing"):
        r.to_measurement(pressures=daq.iloc[::-1], **OP)
    with pytest.raises(ValueError, match=r"operating point: p_feed, frequency, m_load"):
        r.to_measurement()


def test_track_result_arrays_are_readonly(frames):
    r = track_led(frames[:5], fps=FPS, px_per_mm=1.25)
    assert isinstance(r, TrackResult)
    with pytest.raises(ValueError, match="read-only"):
        r.z[0] = 0.0


# ------------------------------------------------------------------ progress
def test_progress_bar_only_when_asked(frames, capsys):
    track_led(frames[:10], fps=FPS, px_per_mm=1.25, progress=True)
    assert "track_led" in capsys.readouterr().err
    track_led(frames[:10], fps=FPS, px_per_mm=1.25, progress=False)
    track_led(frames, fps=FPS, px_per_mm=1.25)  # not a terminal: silent
    out = capsys.readouterr()
    assert out.err == "" and out.out == ""


# ------------------------------------------------------------------ errors
def test_missing_opencv_is_a_clear_import_error(monkeypatch, frames):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(ImportError, match=r"needs OpenCV.*pip install jbr\[video\]"):
        track_led(frames[:2], fps=FPS, px_per_mm=1.25)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(), r"px_per_mm=None, stroke_px=None: give exactly one scale"),
        (dict(px_per_mm=1.25, stroke_px=300), r"give exactly one scale"),
        (dict(px_per_mm=0), r"px_per_mm=0: must be finite and > 0"),
        (dict(px_per_mm="x"), r"px_per_mm='x': must be a real number"),
        (dict(stroke_px="full"), r"stroke_px='full': must be a number of px or 'auto'"),
        (dict(stroke_px=300, stroke=-1), r"stroke=-1: must be finite and > 0"),
        (dict(px_per_mm=1, fps=-5), r"fps=-5: must be finite and > 0"),
        (dict(px_per_mm=1, fps=None), r"fps: required for frames"),
        (
            dict(px_per_mm=1, channel_order="bgra"),
            r"channel_order='bgra': must be 'bgr' or 'rgb'",
        ),
        (dict(px_per_mm=1, hue_tol=95), r"hue_tol=95: must be an integer in \[0, 90\)"),
        (dict(px_per_mm=1, s_min=300), r"s_min=300: must be an integer in \[0, 255\]"),
        (dict(px_per_mm=1, min_area=0), r"min_area=0: must be an integer >= 1 px"),
        (dict(px_per_mm=1, max_area=2), r"max_area=2: must be >= min_area=4"),
        (dict(px_per_mm=1, pad=-1), r"pad=-1: must be an integer >= 0 px"),
        (dict(px_per_mm=1, max_frames=0), r"max_frames=0: must be an integer >= 1"),
        (dict(px_per_mm=1, t0=float("nan")), r"t0=nan: must be finite"),
        (dict(px_per_mm=1, y0_px=float("inf")), r"y0_px=inf: must be finite"),
        (
            dict(px_per_mm=1, roi=(0, 0, 500, 10)),
            r"roi=\(0, 0, 500, 10\): must lie within the "
            r"96 x 440 px frame",
        ),
        (dict(px_per_mm=1, roi="top"), r"roi='top': must be \(x, y, width, height\)"),
    ],
    ids=[
        "no-scale",
        "two-scales",
        "zero-scale",
        "str-scale",
        "bad-auto",
        "bad-stroke",
        "bad-fps",
        "no-fps",
        "channel-order",
        "hue",
        "s_min",
        "min_area",
        "max_area",
        "pad",
        "max_frames",
        "t0",
        "y0",
        "roi-outside",
        "roi-str",
    ],
)
def test_option_errors(frames, kwargs, match):
    kwargs = {"fps": FPS, **kwargs}
    with pytest.raises(ValueError, match=match):
        track_led(frames[:3], **kwargs)


def test_frame_and_file_errors(frames, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope.avi: no such video file"):
        track_led(tmp_path / "nope.avi", px_per_mm=1)
    (tmp_path / "junk.avi").write_bytes(b"not a video at all")
    with pytest.raises(ValueError, match=r"junk.avi: OpenCV could not open this video"):
        track_led(tmp_path / "junk.avi", px_per_mm=1)
    with pytest.raises(
        ValueError,
        match=r"video: an array of frames must have shape "
        r"\(n, height, width, 3\), got \(440, 96, 3\)",
    ):
        track_led(frames[0], fps=FPS, px_per_mm=1)
    with pytest.raises(ValueError, match=r"video=3: must be a video path"):
        track_led(3, fps=FPS, px_per_mm=1)
    with pytest.raises(
        ValueError,
        match=r"frame 0: must be a colour image .*got shape "
        r"\(440, 96\) dtype uint8",
    ):
        track_led([frames[0, ..., 0]], fps=FPS, px_per_mm=1)
    with pytest.raises(ValueError, match=r"frame 0: .*dtype float64"):
        track_led([frames[0].astype(float)], fps=FPS, px_per_mm=1)
    with pytest.raises(
        ValueError, match=r"frame 1: shape \(40, 96, 3\) differs from frame 0"
    ):
        track_led([frames[0], frames[1][:40]], fps=FPS, px_per_mm=1)
    with pytest.raises(ValueError, match=r"<frames>: no frames could be read"):
        track_led([], fps=FPS, px_per_mm=1)
    dark = np.full((4, 30, 30, 3), 10, np.uint8)
    with pytest.raises(
        ValueError,
        match=r"stroke_px='auto' needs a tracked LED in at least "
        r"2 frames; 0 of 4 tracked",
    ):
        track_led(dark, fps=FPS, stroke_px="auto")
    still = np.repeat(frames[:1], 3, axis=0)
    with pytest.raises(ValueError, match=r"stroke_px='auto': the LED did not move"):
        track_led(still, fps=FPS, stroke_px="auto")
    r = track_led(dark, fps=FPS, px_per_mm=1)
    assert np.isnan(r.z).all() and "no z" in repr(r) and np.isnan(r.stroke_px)
