"""Vessel tracking on rendered frames: every offset exact, a match score for each frame,
and a lost track (occlusion, the vessel leaving the frame, motion beyond ``max_shift``)
an error naming the frame, never a silent clamp.

The frames come from the renderer below (a camera looking at a white-wrapped vessel of
sand on black, cut from a taller scene so the vessel can leave the view), with the
geometry, the motion, the sand and the sensor noise drawn per seed."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from jbr import mixing
from jbr.mixing import TrackLostError, VesselBox


@dataclass(frozen=True)
class Rig:
    """Camera frame (H x W px) and, in it, the vessel window (x, y, w, h) at rest, the
    wrap band width t and the black wall gap between window and band."""

    H: int = 200
    W: int = 160
    x: int = 50
    y: int = 60
    w: int = 32
    h: int = 48
    t: int = 5
    gap: int = 3
    noise: float = 3.0

    @property
    def box(self) -> tuple[int, int, int, int]:
        return (self.x, self.y, self.w, self.h)

    @property
    def pad(self) -> int:  # rows of background the wrap marker keeps above and below
        return max(3, self.t)

    @property
    def offsets_in_view(self) -> tuple[int, int]:
        """The offsets at which the wrap marker (band + pad rows) stays in the frame."""
        top = self.y - self.gap - self.t - self.pad
        bottom = self.y + self.h + self.gap + self.t + self.pad
        return -top, self.H - bottom


def draw_rig(rng: np.random.Generator) -> Rig:
    t = int(rng.integers(3, 8))
    w, h = int(rng.integers(20, 50)), int(rng.integers(30, 70))
    H, W = int(rng.integers(h + 90, h + 160)), int(rng.integers(w + 60, w + 140))
    x = int(rng.integers(t + 12, W - w - t - 12))
    y = (H - h) // 2 + int(rng.integers(-10, 11))
    return Rig(H=H, W=W, x=x, y=y, w=w, h=h, t=t, gap=int(rng.integers(0, 5)),
               noise=float(rng.uniform(0.0, 5.0)))


def render(rig: Rig, dy: int, rng: np.random.Generator, *, occlude: float = 0.0,
           margin: int = 200) -> np.ndarray:
    """The camera frame with the vessel moved ``dy`` rows down: a scene ``margin`` rows
    taller on both sides, the camera's rows cut out of it. ``occlude`` covers that
    fraction of the wrap's height (from its top) with a mid-gray bar across the view."""
    r = rig
    S = np.full((r.H + 2 * margin, r.W), 15.0)
    yy = r.y + dy + margin
    o = r.gap + r.t
    S[yy - o: yy + r.h + o, r.x - o: r.x + r.w + o] = 240.0          # the white wrap
    S[yy - r.gap: yy + r.h + r.gap, r.x - r.gap: r.x + r.w + r.gap] = 15.0
    depth = int(rng.integers(r.h // 4, 3 * r.h // 4))               # the sand bed
    bed = rng.random((depth, r.w)) < rng.uniform(0.7, 1.0)
    S[yy + r.h - depth: yy + r.h, r.x: r.x + r.w] = np.where(bed, 230.0, 15.0)
    if occlude:
        a = yy - o
        S[a: a + round(occlude * (r.h + 2 * o)), :] = 128.0
    f = S[margin: margin + r.H] + rng.normal(0.0, r.noise, (r.H, r.W))
    return np.clip(np.round(f), 0, 255).astype(np.uint8)


def motion(n: int, lo: int, hi: int, rng: np.random.Generator) -> np.ndarray:
    """Offsets filling [lo, hi] (both reached), starting at 0."""
    phase = rng.uniform(0, 2 * np.pi)
    s = np.sin(phase + 2 * np.pi * np.arange(n) / rng.uniform(6, 11))
    d = np.where(s >= 0, s * hi, -s * lo)
    d = np.round(d).astype(int)
    d[0] = 0
    d[1], d[2] = lo, hi
    return d


SEEDS = list(range(6))


@pytest.mark.parametrize("seed", SEEDS)
def test_followed_to_the_edges_of_the_view(seed):
    """Offsets right up to the frame edges are followed exactly, with scores near 1."""
    rng = np.random.default_rng(seed)
    rig = draw_rig(rng)
    lo, hi = rig.offsets_in_view
    dys = motion(16, lo, hi, rng)
    frames = np.stack([render(rig, int(d), rng) for d in dys])
    tr = mixing.track_vessel(frames, rig.box)
    np.testing.assert_array_equal(tr.offset, dys)
    assert tr.score[0] == 1.0
    assert np.all(tr.score <= 1.0 + 1e-12) and tr.min_score > 0.95, (rig, tr.score)
    assert "least match score" in repr(tr)
    # the same, and the scores in the result, through analyse
    res = mixing.analyse(frames, vessel=rig.box, marker="wrap", fps=100.0)
    np.testing.assert_array_equal(res.offset, dys)
    np.testing.assert_allclose(res.match_score[1:], tr.score[1:], rtol=1e-12)
    assert res.to_pandas()["match_score"].min() == pytest.approx(res.match_score.min())
    assert "least match score" in repr(res)


@pytest.mark.parametrize("seed", SEEDS)
def test_occluded_marker_is_lost(seed):
    rng = np.random.default_rng(100 + seed)
    rig = draw_rig(rng)
    lo, hi = rig.offsets_in_view
    k = int(rng.integers(3, 8))
    dys = motion(10, lo // 2, hi // 2, rng)
    frames = [render(rig, int(d), rng, occlude=0.6 if i == k else 0.0)
              for i, d in enumerate(dys)]
    with pytest.raises(TrackLostError, match=rf"lost the vessel at frame {k}: the best match "
                       r"of the marker .* scores -?0\.\d+, below min_score=0.8 \(the marker "
                       r"occluded"):
        mixing.track_vessel(frames, rig.box)
    with pytest.raises(TrackLostError, match=f"at frame {k}"):
        mixing.analyse(np.stack(frames), vessel=rig.box, marker="wrap", fps=100.0)
    # the frames before it are fine
    tr = mixing.track_vessel(frames[:k], rig.box)
    np.testing.assert_array_equal(tr.offset, dys[:k])


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("where", ["down", "up"])
def test_vessel_leaving_the_frame_is_lost(seed, where):
    rng = np.random.default_rng(200 + seed)
    rig = draw_rig(rng)
    lo, hi = rig.offsets_in_view
    beyond = int(rng.integers(1, 12))
    out = hi + beyond if where == "down" else lo - beyond
    dys = [0, lo // 2, hi // 2, lo, hi, out, 0]
    frames = [render(rig, d, rng) for d in dys]
    msg = (rf"the vessel left the frame at frame 5: it moved {abs(out)} px {where} \(match "
           rf"score (0\.9\d+|1\.000) on the part of the marker still in view\), but only offsets "
           rf"{lo}\.\.{hi} px keep the vessel box \({rig.x}, {rig.y}, {rig.w}, {rig.h}\) .* "
           rf"inside the {rig.W} x {rig.H} px frame")
    with pytest.raises(TrackLostError, match=msg):
        mixing.track_vessel(frames, rig.box)
    with pytest.raises(TrackLostError, match="left the frame at frame 5"):
        mixing.analyse(np.stack(frames), vessel=rig.box, fps=100.0, marker="wrap")


@pytest.mark.parametrize("seed", SEEDS)
def test_motion_beyond_max_shift_is_an_error(seed):
    rng = np.random.default_rng(300 + seed)
    rig = draw_rig(rng)
    lo, hi = rig.offsets_in_view
    amp = min(-lo, hi)
    max_shift = int(rng.integers(2, amp - 3))
    dys = motion(12, -amp, amp, rng)
    k = int(np.flatnonzero(np.abs(dys) > max_shift)[0])
    way = "down" if dys[k] > 0 else "up"
    frames = [render(rig, int(d), rng) for d in dys]
    with pytest.raises(TrackLostError, match=rf"the vessel moved {abs(dys[k])} px {way} at "
                       rf"frame {k} \(match score (0\.9\d+|1\.000)\), more than max_shift={max_shift}; "
                       rf"allowed: max_shift >= {abs(dys[k])}, or max_shift=None"):
        mixing.track_vessel(frames, rig.box, max_shift=max_shift)
    # a max_shift the motion just reaches follows it
    tr = mixing.track_vessel(frames, rig.box, max_shift=int(np.abs(dys).max()))
    np.testing.assert_array_equal(tr.offset, dys)


def test_a_given_marker_box_is_followed_and_lost_too():
    rng = np.random.default_rng(7)
    rig = Rig()
    marker = (rig.x - 8, rig.y - 12, 5, rig.h + 24)  # the left band and rows around it
    dys = [0, 10, -20, 25]
    frames = [render(rig, d, rng) for d in dys]
    tr = mixing.track_vessel(frames, rig.box, marker)
    np.testing.assert_array_equal(tr.offset, dys)
    frames.append(render(rig, 5, rng, occlude=0.7))
    with pytest.raises(TrackLostError, match="lost the vessel at frame 4"):
        mixing.track_vessel(frames, rig.box, marker)
    # an explicit lower bar accepts the occluded frame's (wrong) best guess
    tr = mixing.track_vessel(frames, rig.box, marker, min_score=-0.99)
    assert tr.score[4] < 0.8


def test_min_score_and_match_api():
    rng = np.random.default_rng(1)
    rig = Rig()
    frames = [render(rig, d, rng) for d in (0, 7)]
    for bad in (1.0, -1.0, 2, "high", True, float("nan")):
        with pytest.raises(ValueError, match=rf"min_score={bad!r}; allowed: a number in "
                                             r"\(-1, 1\)"):
            mixing.track_vessel(frames, rig.box, min_score=bad)
    first = mixing.to_gray(frames[0])
    box = VesselBox(*rig.box)
    mk = mixing.find_wrap(first, near=box).marker(first.shape)
    tracker = mixing.VesselTracker(first, box, mk)
    m = tracker.match(mixing.to_gray(frames[1]))
    assert isinstance(m, mixing.TrackMatch) and m.offset == 7 and 0.95 < m.score <= 1.0
    assert tracker(mixing.to_gray(frames[1])) == 7
    assert issubclass(TrackLostError, ValueError)  # the CLI reports it as bad input


def test_untracked_result_has_no_scores():
    rng = np.random.default_rng(2)
    rig = Rig()
    frames = np.stack([render(rig, 0, rng) for _ in range(3)])
    res = mixing.analyse(frames, vessel=rig.box, fps=100.0)
    assert res.marker is None and np.isnan(res.match_score).all()
    assert "least match score" not in repr(res)


def test_rig_geometry_of_the_renderer():
    # the renderer draws what Rig says: the wrap found in a frame is the one described
    rng = np.random.default_rng(3)
    for _ in range(5):
        rig = draw_rig(rng)
        wrap = mixing.find_wrap(render(replace(rig, noise=0.0), 0, rng))
        o = rig.gap + rig.t
        assert wrap.outer == VesselBox(rig.x - o, rig.y - o, rig.w + 2 * o, rig.h + 2 * o)
        assert wrap.thickness == rig.t
