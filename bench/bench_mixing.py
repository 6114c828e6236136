"""Benchmark: jbr.mixing.analyse on a 1000-frame 640x480 video (target: under 10 s).

Renders a JBR scene (black background, a white wrap framing the vessel, a bed of white
sand with a void, four bed heights in turn, the vessel moving +-50 px at 5.3 Hz, gray
noise sigma = 6), writes it with OpenCV (mp4v), times ``analyse`` on the file with the
vessel found automatically and followed, and checks the answer: the tracked offsets
equal the planted motion and the time-averaged frame's variances and CVs equal the
exact values of the rendered fields (to rounding; the lossy round trip is checked to
the tolerance stated below). Writes its section of bench/RESULTS.md.

Run: python bench/bench_mixing.py [--frames 1000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

import jbr.mixing as mixing
from _results import write_section
from jbr.mixing.video import open_frames

H, W = 480, 640
VX, VY, VW, VH = 260, 90, 120, 300  # vessel interior in the first frame, px
BAND, GAP = 8, 4  # wrap band width and black wall between wrap and vessel, px
FPS = 1000.0
RTOL = 0.01  # stated tolerance of the mp4v round trip on every variance and CV


def beds() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(4):
        f = np.zeros((VH, VW), bool)
        top = 170 - 30 * k
        f[top:] = True
        f[top + 40: top + 70, 30:70] = False  # a void (bubble) in the bed
        speck = np.kron(rng.random((VH // 4, VW // 4)) < 0.15, np.ones((4, 4), bool))
        out.append(f & ~speck)  # 4x4-px dark gaps between grains
    return out


def render(n: int, path: str) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    noise = [rng.normal(0.0, 6.0, (H, W)) for _ in range(8)]
    fields = beds()
    dy = np.round(50 * np.sin(2 * np.pi * 5.3 * np.arange(n) / FPS)).astype(int)

    def frames():
        for k in range(n):
            f = np.full((H, W), 20.0)
            y = VY + dy[k]
            f[y - GAP - BAND: y + VH + GAP + BAND, VX - GAP - BAND: VX + VW + GAP + BAND] = 230
            f[y - GAP: y + VH + GAP, VX - GAP: VX + VW + GAP] = 20
            f[y: y + VH, VX: VX + VW] = np.where(fields[k % 4], 215.0, 20.0)
            yield np.clip(np.rint(f + noise[k % 8]), 0, 255).astype(np.uint8)

    mixing.write_video(path, frames(), FPS, codec="mp4v")
    exact = sum(fields[k % 4].astype(np.int64) for k in range(n))
    return dy - dy[0], exact


def exact_stats(counts: np.ndarray, denom: int) -> dict[str, float]:
    """Variances of counts / denom from Python integers (independent of jbr)."""
    from fractions import Fraction

    def var(vals: np.ndarray, d: int) -> tuple[Fraction, Fraction]:
        u, m = np.unique(vals, return_counts=True)
        n = int(m.sum())
        mean = sum(Fraction(int(v), d) * int(c) for v, c in zip(u, m)) / n
        return mean, sum(int(c) * (Fraction(int(v), d) - mean) ** 2
                         for v, c in zip(u, m)) / (n - 1)

    r, c = counts.shape
    mean, v = var(counts.ravel(), denom)
    _, vl = var(counts.sum(axis=0), denom * r)
    _, vv = var(counts.sum(axis=1), denom * c)
    m = float(mean)
    return {"mean": m, "variance": float(v), "cv": float(v) ** 0.5 / m,
            "variance_lateral": float(vl), "cv_lateral": float(vl) ** 0.5 / m,
            "variance_vertical": float(vv), "cv_vertical": float(vv) ** 0.5 / m}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.mp4")
        t0 = time.perf_counter()
        offsets, exact = render(args.frames, path)
        t_render = time.perf_counter() - t0
        size_mb = os.path.getsize(path) / 1e6

        t0 = time.perf_counter()
        for _ in open_frames(path):  # decode + gray conversion, nothing kept
            pass
        t_decode = time.perf_counter() - t0
        frames, _ = mixing.read_video(path)

        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            res = mixing.analyse(path, vessel="auto", margin=GAP, progress=False)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res_mem = mixing.analyse(frames, vessel="auto", margin=GAP, fps=FPS,
                                 progress=False)
        t_mem = time.perf_counter() - t0
        del frames
        t0 = time.perf_counter()
        res_full = mixing.analyse(path, progress=False)  # the whole 640x480 frame
        t_full = time.perf_counter() - t0

    # ---- is the answer right?
    assert res.n_frames == args.frames and res.fps == FPS
    assert res.vessel.as_tuple() == (VX, VY, VW, VH), res.vessel
    assert np.array_equal(res.offset, offsets), "tracked offsets differ from the motion"
    expected = exact_stats(exact, args.frames)
    worst = 0.0
    for k, v in expected.items():
        got = float(getattr(res.average, k))
        err = abs(got - v) / abs(v)
        worst = max(worst, err)
        assert err <= RTOL, (k, got, v)
        mem = float(getattr(res_mem.average, k))
        assert abs(mem - v) <= 1e-12 * abs(v), (k, mem, v)  # no codec: exact
    assert res_full.vessel.as_tuple() == (0, 0, W, H) and res_full.average.mean > 0
    best = min(times)
    ok = max(best, t_full) < 10.0
    load1 = os.getloadavg()[0]
    body = f"""## mixing: `jbr.mixing.analyse` on a {args.frames}-frame {W}x{H} video

Scene: white wrap framing the vessel ({VW}x{VH} px), sand bed with a void and 4x4-px
gaps, four bed heights in turn, vessel moving +-50 px at 5.3 Hz, gray noise sigma 6;
mp4v file of {size_mb:.1f} MB. `analyse(path, vessel="auto", margin={GAP})`: vessel found
from the wrap, followed frame by frame, Otsu threshold over all frames, 1-px cells.

| step | time |
|---|---|
| `analyse` on the file (best of {args.repeat}) | **{best:.2f} s** ({1e3 * best / args.frames:.2f} ms/frame) |
| all runs | {", ".join(f"{t:.2f}" for t in times)} s |
| decoding + gray conversion alone, for comparison | {t_decode:.2f} s |
| `analyse` on the same frames in memory | {t_mem:.2f} s |
| `analyse` of the whole {W}x{H} frame (no vessel box, no tracking) | {t_full:.2f} s |
| rendering + encoding the test video | {t_render:.1f} s |

Target under 10 s: {"met" if ok else "NOT MET"}. Answer checked: vessel box exact,
tracked offsets equal the planted motion in all frames, and all seven statistics of the
time-averaged frame (mean, variance, CV; lateral and vertical variance and CV) within
{worst:.1e} relative of the exact rational values of the rendered fields (stated
tolerance {RTOL:g}); in memory the same to rounding. Wall times, one process; load
average {load0:.2f} at start, {load1:.2f} at end on {os.cpu_count()} cores.
"""
    write_section("mixing", body)
    print(body)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
