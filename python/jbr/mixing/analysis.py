"""``analyse``: from a video of the vessel to concentration variance and CV (thesis 5.2.2).

Per frame: convert to gray, follow the vessel (:mod:`jbr.mixing.vessel`), crop it,
class the pixels white (sand) / black, count sand per cell and take the variance and CV
of thesis 1.2 over all cells, over the column averages (lateral, Figure 5-8) and over
the row averages (vertical, Figure 5-9). The frames of a chosen time window are added
(Figure 5-7) into the time-averaged frame, whose CVs are the thesis' mixing measure
(Figures 5-10, 5-11).

All variances are computed from integer pixel counts, so they are exact up to the final
floating-point rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util import progress_bar
from .._video import open_frames
from .concentration import (
    ConcentrationStats,
    cell_counts,
    check_cell,
    histogram,
    resolve_threshold,
    stats_from_sums,
)
from .vessel import MIN_SCORE, Marker, VesselBox, VesselTracker, Wrap, find_wrap, resolve_marker

__all__ = ["analyse", "MixingResult"]

_CHUNK = 128  # frames per buffer block

#: Least difference (gray levels) between the mean sand and background levels that
#: ``threshold="otsu"`` accepts; below it the frames show noise, not sand on black.
MIN_CONTRAST = 32.0


@dataclass(frozen=True, eq=False)
class MixingResult:
    """What :func:`analyse` found in one video.

    Attributes
    ----------
    source : str
        The video file, or a description of the frames given.
    fps : float
        Frame rate, Hz.
    time : ndarray, shape (T,)
        Time of each frame, s (the first frame at 0).
    offset : ndarray of int64, shape (T,)
        Vertical offset of the vessel against the first frame, pixels (+ = down in
        the image, i.e. the vessel moved down); zeros when not tracked.
    match_score : ndarray, shape (T,)
        Score of each frame's vessel match (normalised cross-correlation of the marker
        profile with the first frame's, at most 1); NaN when not tracked.
    vessel : VesselBox
        The vessel region in the first frame (pixels).
    marker : Marker or None
        What was tracked (None: fixed box).
    cell : int
        Cell side, pixels.
    threshold : float
        Gray level used: sand is gray > threshold.
    window : (int, int)
        Frames ``start .. stop - 1`` were added into the time-averaged frame.
    series : ConcentrationStats
        Per-frame statistics, arrays of shape (T,): the CV time series.
    frame : ndarray, shape (R, C)
        Time-averaged concentration field over ``window`` (sand fraction per cell).
    average : ConcentrationStats
        Statistics of ``frame`` (floats): the mixing measure of thesis 5.2.2.
    row_profile : ndarray, shape (T, R)
        Per-frame row averages of the concentration field (vertical profile).
    col_profile : ndarray, shape (T, C)
        Per-frame column averages (lateral profile).
    """

    source: str
    fps: float
    time: np.ndarray
    offset: np.ndarray
    match_score: np.ndarray
    vessel: VesselBox
    marker: Marker | None
    cell: int
    threshold: float
    window: tuple[int, int]
    series: ConcentrationStats
    frame: np.ndarray
    average: ConcentrationStats
    row_profile: np.ndarray
    col_profile: np.ndarray

    # ------------------------------------------------------------------ summaries
    @property
    def n_frames(self) -> int:
        """Number of frames analysed."""
        return int(self.time.size)

    @property
    def window_time(self) -> tuple[float, float]:
        """Time span of the time-averaged frame, s: [first frame, last frame + 1/fps)."""
        return (self.window[0] / self.fps, self.window[1] / self.fps)

    @property
    def cv_lateral(self) -> float:
        """Lateral CV of the time-averaged frame (thesis Figure 5-8)."""
        return float(self.average.cv_lateral)

    @property
    def cv_vertical(self) -> float:
        """Vertical CV of the time-averaged frame (thesis Figure 5-9)."""
        return float(self.average.cv_vertical)

    def __repr__(self) -> str:
        t0, t1 = self.window_time
        a = self.average
        return (
            f"MixingResult({self.source!r}: {self.n_frames} frames at {self.fps:g} fps, "
            f"vessel={self.vessel.as_tuple()}, tracked={self.marker is not None}"
            f"{self._score_text()}, "
            f"cell={self.cell}, threshold={self.threshold:g}; time-averaged frame "
            f"[{t0:.4g}, {t1:.4g}) s: mean {a.mean:.4g}, CV {a.cv:.4g}, "
            f"CV lateral {a.cv_lateral:.4g}, CV vertical {a.cv_vertical:.4g})"
        )

    def _repr_html_(self) -> str:
        from .._repr_html import table

        a = self.average
        t0, t1 = self.window_time
        rows = [("frames", self.n_frames), ("fps", self.fps),
                ("vessel box (x, y, w, h) px", str(self.vessel.as_tuple())),
                ("tracked", self.marker is not None),
                ("least match score", float(self.match_score.min())
                 if self.marker is not None and self.match_score.size else None),
                ("cell, px", self.cell), ("threshold", self.threshold),
                ("averaging window, s", f"[{t0:.4g}, {t1:.4g})"),
                ("mean concentration", float(a.mean)), ("CV", float(a.cv)),
                ("CV lateral", float(a.cv_lateral)), ("CV vertical", float(a.cv_vertical))]
        return table(f"MixingResult: {self.source}", rows, header=("", "value"),
                     note="CV of the time-averaged concentration field (thesis 5.2.2)")

    def _score_text(self) -> str:
        if self.marker is None or self.match_score.size == 0:
            return ""
        return f" (least match score {float(np.min(self.match_score)):.3f})"

    # ------------------------------------------------------------------ windows
    def windowed(self, length: float, step: float | None = None) -> Any:
        """Lateral and vertical CV of time-averaged frames over successive windows.

        Uses the stored row/column profiles (the column average of a time-averaged
        frame is the time average of the column averages), so any window is cheap. The
        all-cell variance needs the full frames and is only given for ``window``.

        Parameters
        ----------
        length : float
            Window length, s (rounded to whole frames, at least one).
        step : float, optional
            Start-to-start spacing, s (default: ``length``, back-to-back windows).

        Returns
        -------
        pandas.DataFrame
            One row per window: ``t_start``, ``t_stop`` (s), ``mean``,
            ``variance_lateral``, ``cv_lateral``, ``variance_vertical``, ``cv_vertical``.
        """
        import pandas as pd

        for name, v in (("length", length), ("step", step)):
            if v is None and name == "step":
                continue
            if not _positive(v):
                raise ValueError(f"{name}={v!r}; allowed: a positive duration in s")
        n = max(1, round(length * self.fps))
        s = n if step is None else max(1, round(step * self.fps))
        if n > self.n_frames:
            raise ValueError(f"length={length!r} s is {n} frames; allowed: at most the "
                             f"{self.n_frames} frames ({self.n_frames / self.fps:g} s)")
        starts = np.arange(0, self.n_frames - n + 1, s)

        def block_var(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            cs = np.concatenate([np.zeros((1, p.shape[1])), np.cumsum(p, axis=0)])
            m = (cs[starts + n] - cs[starts]) / n  # (windows, cells)
            var = m.var(axis=1, ddof=1)
            return var, m.mean(axis=1)

        vv, mean = block_var(self.row_profile)
        vl, _ = block_var(self.col_profile)
        with np.errstate(divide="ignore", invalid="ignore"):
            cvl = np.where(mean > 0, np.sqrt(vl) / mean, np.nan)
            cvv = np.where(mean > 0, np.sqrt(vv) / mean, np.nan)
        df = pd.DataFrame({
            "t_start": starts / self.fps, "t_stop": (starts + n) / self.fps,
            "mean": mean, "variance_lateral": vl, "cv_lateral": cvl,
            "variance_vertical": vv, "cv_vertical": cvv,
        })
        df.attrs.update(units={"t_start": "s", "t_stop": "s"}, frames_per_window=n)
        return df

    # ------------------------------------------------------------------ converters
    def to_pandas(self) -> Any:
        """The per-frame series as a ``pandas.DataFrame`` indexed by time (s).

        Columns: ``offset_px``, ``match_score``, ``mean``, ``variance``, ``cv``, ``variance_lateral``,
        ``cv_lateral``, ``variance_vertical``, ``cv_vertical``. The time-averaged
        frame's statistics and the settings are in ``.attrs``.
        """
        import pandas as pd

        s = self.series
        df = pd.DataFrame({"offset_px": self.offset, "match_score": self.match_score,
                           **{k: np.asarray(getattr(s, k)) for k in s._VALUES}},
                          index=pd.Index(self.time, name="time_s"))
        df.attrs.update(self._attrs())
        return df

    def to_xarray(self) -> Any:
        """Series, profiles and the time-averaged frame as an ``xarray.Dataset``."""
        import xarray as xr

        s = self.series
        r, c = self.frame.shape
        data = {k: ("time", np.asarray(getattr(s, k))) for k in s._VALUES}
        data["offset"] = ("time", self.offset, {"units": "px", "positive": "down"})
        data["match_score"] = ("time", self.match_score, {
            "units": "1", "long_name": "normalised cross-correlation of the vessel marker "
                                       "with the first frame (NaN: not tracked)"})
        data["frame"] = (("row", "col"), self.frame, {"units": "1",
                         "long_name": "time-averaged sand concentration"})
        data["row_profile"] = (("time", "row"), self.row_profile, {"units": "1"})
        data["col_profile"] = (("time", "col"), self.col_profile, {"units": "1"})
        ds = xr.Dataset(data, coords={"time": ("time", self.time, {"units": "s"}),
                                      "row": np.arange(r), "col": np.arange(c)})
        ds.attrs.update({k: (str(v) if not isinstance(v, (int, float)) else v)
                         for k, v in self._attrs().items()})
        return ds

    def _attrs(self) -> dict[str, Any]:
        a = self.average
        return {
            "source": self.source, "fps": self.fps, "vessel": str(self.vessel),
            "tracked": int(self.marker is not None), "cell_px": self.cell,
            "threshold": self.threshold, "window_start_s": self.window_time[0],
            "window_stop_s": self.window_time[1],
            **{f"average_{k}": float(getattr(a, k)) for k in a._VALUES},
        }

    # ------------------------------------------------------------------ plots
    def plot(self, kind: str = "frame", **kwargs: Any) -> Any:
        """Plot the result; returns the matplotlib Figure.

        Parameters
        ----------
        kind : {"frame", "series"}
            ``"frame"``: the time-averaged frame with its column and row averages and
            CVs (thesis Figures 5-10/5-11); ``"series"``: CV time series and the
            tracked vessel offset.
        **kwargs
            Passed to :func:`jbr.mixing.plot.plot_frame` / ``plot_series``.
        """
        from . import plot as _plot

        if kind == "frame":
            return _plot.plot_frame(self, **kwargs)
        if kind == "series":
            return _plot.plot_series(self, **kwargs)
        raise ValueError(f"kind={kind!r}; allowed: 'frame' or 'series'")


def _positive(x: Any) -> bool:
    return (isinstance(x, (int, float, np.number)) and not isinstance(x, bool)
            and math.isfinite(float(x)) and float(x) > 0)


def _resolve_fps(fps: Any, file_fps: float | None, name: str, check_fps: bool) -> float:
    if fps is None:
        if file_fps is None:
            raise ValueError(f"fps=None but {name} carries no frame rate; allowed: the "
                             "recording frame rate in Hz (e.g. fps=1000)")
        return float(file_fps)
    if not _positive(fps):
        raise ValueError(f"fps={fps!r}; allowed: a positive frame rate in Hz")
    fps = float(fps)
    if check_fps and file_fps is not None and abs(fps - file_fps) > 1e-3 * file_fps:
        raise ValueError(
            f"fps={fps:g} does not match the {file_fps:g} fps stored in {name}; allowed: "
            f"fps={file_fps:g}, fps=None (use the file's rate), or check_fps=False "
            "(command line: --ignore-file-fps) when the file's rate is a playback rate "
            "(high-speed cameras) and fps is the recording rate"
        )
    return fps


def _window_frames(window: Any, fps: float, n: int) -> tuple[int, int]:
    span = f"[0, {n / fps:g}) s ({n} frames at {fps:g} fps)"
    if window is None:
        return 0, n
    try:
        t0, t1 = (float(v) for v in window)
    except (TypeError, ValueError):
        raise ValueError(f"window={window!r}; allowed: (t_start, t_stop) in s within "
                         f"{span}, or None for all frames") from None
    if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
        raise ValueError(f"window={window!r}; allowed: finite t_start < t_stop in s")
    k0 = max(0, math.ceil(t0 * fps - 1e-9))
    k1 = min(n, math.ceil(t1 * fps - 1e-9))
    if k1 <= k0:
        raise ValueError(f"window={window!r} s holds no frame; allowed: a window "
                         f"overlapping {span}")
    return k0, k1


def analyse(
    video_or_frames: Any,
    vessel: Any = None,
    fps: float | None = None,
    *,
    marker: Any = "auto",
    threshold: Any = "otsu",
    cell: int = 1,
    window: tuple[float, float] | None = None,
    margin: int = 0,
    max_shift: int | None = None,
    min_score: float = MIN_SCORE,
    max_frames: int | None = None,
    check_fps: bool = True,
    progress: bool | None = None,
) -> MixingResult:
    """Concentration variance and CV of a JBR video (thesis 1.2, 5.2.2).

    Parameters
    ----------
    video_or_frames : str, os.PathLike, ndarray or iterable of frames
        A video file (read with OpenCV: needs ``pip install jbr[video]``); or frames
        as an array (T, H, W) gray / (T, H, W, 3) BGR, or an iterable of frames
        (``uint8``; ``bool`` = already classified; float in [0, 1]).
    vessel : VesselBox, (x, y, w, h), "x,y,w,h", "auto" or None
        The vessel region in the first frame, pixels: a box (calibration by the user);
        ``"auto"``: the window inside the white wrap (:func:`jbr.mixing.find_wrap`);
        None: the whole frame.
    fps : float, optional
        Recording frame rate, Hz. Default: the rate stored in the video file (required
        for arrays). A value that differs from the file's raises ValueError unless
        ``check_fps=False``.
    marker : "auto", "wrap", (x, y, w, h) or None
        What to follow as the vessel moves up and down: the white wrap around the
        vessel, a region of the first frame that moves with it, or None (fixed box).
        ``"auto"`` means ``"wrap"`` when ``vessel="auto"``, else None.
    threshold : "otsu" or float
        Sand is gray > threshold; ``"otsu"`` takes Otsu's threshold of the histogram
        of the vessel region over all frames analysed, and refuses classes whose mean
        gray levels differ by less than ``MIN_CONTRAST`` (32) levels.
    cell : int
        Cell side, pixels (1: one pixel per cell, the thesis' choice). The region is
        cut into ``h // cell`` x ``w // cell`` cells; the remainder rows/columns at the
        bottom/right are left out.
    window : (float, float), optional
        Time span ``[t_start, t_stop)`` in s of the frames added into the
        time-averaged frame (frame k is at k / fps). Default: all frames.
    margin : int
        With ``vessel="auto"``: pixels left out inside the wrap on each side.
    max_shift : int, optional
        Largest vessel offset searched when tracking, pixels; a vessel that moves
        further raises :class:`jbr.mixing.TrackLostError`.
    min_score : float
        Least match score (normalised cross-correlation) of the tracked marker in a
        frame; a worse frame (the marker occluded, the vessel out of view) raises
        :class:`jbr.mixing.TrackLostError` naming the frame.
    max_frames : int, optional
        Analyse only the first ``max_frames`` frames.
    check_fps : bool
        Refuse an ``fps`` that differs from the file's stored rate.
    progress : bool, optional
        Show a progress bar (default: only when stderr is a terminal).

    Returns
    -------
    MixingResult

    Raises
    ------
    ValueError
        For an empty video, a vessel box outside the frame, frames that change size,
        no sand at all in the vessel region (all-black frames), an fps that is not
        positive or does not match the file, or any other argument out of range.
    FileNotFoundError
        If the video file does not exist.
    ImportError
        If a video file is given and OpenCV is not installed.

    Notes
    -----
    The cropped gray frames of the vessel region are kept in memory (one byte per
    pixel per frame) so that Otsu's threshold can use all of them.
    """
    with open_frames(video_or_frames, max_frames=max_frames, arg="video_or_frames") as src:
        fps_ = _resolve_fps(fps, src.file_fps, repr(src.name), check_fps)
        it = iter(src)
        first = next(it)  # a source without frames raises ValueError here
        box, mk, tracker = _region(first, vessel, marker, margin, threshold, max_shift,
                                   min_score)
        cell = check_cell(cell, (box.h, box.w))
        want_hist = isinstance(threshold, str)
        resolve_threshold(threshold, np.ones(256) if want_hist else None)  # validate early
        with progress_bar(src.n_hint, "jbr mixing", "frame", progress) as bar:
            frames = _read_vessel(_chain(first, it), first.shape, box, tracker, want_hist,
                                  bar)
    n = len(frames.offsets)
    thr = _threshold(threshold, frames.hist if want_hist else None, src.name, n, box)
    k0, k1 = _window_frames(window, fps_, n)
    counts = _cell_counts(frames.blocks, box, cell, thr, n, (k0, k1))
    if not counts.s1.any():
        raise ValueError(_all_black(src.name, n, box, f"no pixel is brighter than the "
                                    f"threshold {thr:g}"))
    r, c = box.h // cell, box.w // cell
    per_cell = cell * cell
    series = stats_from_sums(r, c, per_cell, counts.s1, counts.s2,
                             np.einsum("ti,ti->t", counts.rows, counts.rows),
                             np.einsum("tj,tj->t", counts.cols, counts.cols))
    acc = counts.acc
    scale = (k1 - k0) * per_cell
    big = int(acc.max()) ** 2 * acc.size >= 2**62
    a_obj = acc.astype(object) if big else acc
    average = stats_from_sums(
        r, c, scale, int(acc.sum()), int((a_obj * a_obj).sum()),
        int((acc.sum(axis=1).astype(object) ** 2).sum()),
        int((acc.sum(axis=0).astype(object) ** 2).sum()),
    )
    return MixingResult(
        source=src.name, fps=fps_, time=np.arange(n) / fps_,
        offset=np.asarray(frames.offsets, dtype=np.int64),
        match_score=np.asarray(frames.scores, dtype=float), vessel=box, marker=mk,
        cell=cell, threshold=float(thr), window=(k0, k1), series=series,
        frame=acc / float(scale), average=average,
        row_profile=counts.rows / float(c * per_cell),
        col_profile=counts.cols / float(r * per_cell),
    )


def _region(first: np.ndarray, vessel: Any, marker: Any, margin: int, threshold: Any,
            max_shift: int | None, min_score: float
            ) -> tuple[VesselBox, Marker | None, VesselTracker | None]:
    """The vessel box in the first frame, the marker followed and its tracker."""
    wrap: Wrap | None = None
    is_auto = isinstance(vessel, str) and vessel.strip().lower() == "auto"
    if margin != 0 and not is_auto:
        raise ValueError(f"margin={margin!r} applies only to vessel='auto'; allowed: "
                         "margin=0 with a given box (shrink the box instead)")
    if vessel is None:
        box = VesselBox(0, 0, first.shape[1], first.shape[0])
    elif is_auto:
        wrap = find_wrap(first, threshold=threshold)
        box = wrap.vessel(margin)
    else:
        box = VesselBox.parse(vessel, name="vessel")
        box.check_inside(first.shape, name="vessel")
    if isinstance(marker, str) and marker.lower() == "auto":
        marker = "wrap" if wrap is not None else None
    mk = None if marker is None else resolve_marker(marker, first, box, wrap)
    tracker = (VesselTracker(first, box, mk, max_shift, min_score) if mk is not None
               else None)
    return box, mk, tracker


@dataclass(frozen=True)
class _Frames:
    """The vessel region of every frame (in blocks), its offsets, match scores and
    gray-level histogram."""

    blocks: list[np.ndarray]
    offsets: list[int]
    scores: list[float]
    hist: np.ndarray


def _read_vessel(frames: Any, shape: tuple[int, ...], box: VesselBox,
                 tracker: VesselTracker | None, want_hist: bool, bar: Any) -> _Frames:
    """One pass over the frames: follow the vessel, crop its region, keep it."""
    blocks: list[np.ndarray] = []
    offsets: list[int] = []
    scores: list[float] = []
    hist = np.zeros(256, dtype=np.int64)
    x0, x1 = box.x, box.x + box.w
    buf = np.empty((_CHUNK, box.h, box.w), dtype=np.uint8)
    used = 0
    for k, g in enumerate(frames):
        if g.shape != shape:
            raise ValueError(f"frame {k} has shape {g.shape}; all frames must be "
                             f"{shape} like the first")
        if tracker is not None:
            m = tracker.match(g, frame=k)
            dy, sc = m.offset, m.score
        else:
            dy, sc = 0, math.nan
        offsets.append(dy)
        scores.append(sc)
        buf[used] = g[box.y + dy: box.y + dy + box.h, x0:x1]
        used += 1
        if used == _CHUNK:
            blocks.append(buf)
            if want_hist:
                hist += histogram(buf)
            buf = np.empty_like(buf)
            used = 0
        bar.update(1)
    if used:
        blocks.append(buf[:used])
        if want_hist:
            hist += histogram(buf[:used])
    return _Frames(blocks, offsets, scores, hist)


def _threshold(threshold: Any, hist: np.ndarray | None, name: str, n: int,
               box: VesselBox) -> float:
    """The gray level above which a pixel is sand; Otsu's with its contrast check."""
    if hist is not None and np.count_nonzero(hist) == 1 and hist[0] > 0:
        raise ValueError(_all_black(name, n, box, "every pixel is gray level 0"))
    try:
        thr = resolve_threshold(threshold, hist)
    except ValueError as exc:
        raise ValueError(f"threshold={threshold!r}: {exc} in the vessel region "
                         f"{box.as_tuple()} of all {n} frames") from None
    if hist is not None:
        lv = np.arange(256)
        lo, hi = hist[: int(thr) + 1], hist[int(thr) + 1:]
        contrast = (lv[int(thr) + 1:] @ hi) / hi.sum() - (lv[: int(thr) + 1] @ lo) / lo.sum()
        if contrast < MIN_CONTRAST:
            raise ValueError(
                f"threshold='otsu': the two gray classes of the vessel region "
                f"{box.as_tuple()} in all {n} frames differ by only {contrast:.1f} gray "
                f"levels (< {MIN_CONTRAST}): no white sand against black (all-black or "
                "all-white frames?); allowed: frames with contrast, or a numeric threshold"
            )
    return thr


@dataclass(frozen=True)
class _Counts:
    """Per frame: the sum and sum of squares of the sand counts per cell, and the row and
    column sums; ``acc``: the counts per cell summed over the averaging window."""

    s1: np.ndarray
    s2: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    acc: np.ndarray


def _cell_counts(blocks: list[np.ndarray], box: VesselBox, cell: int, thr: float, n: int,
                 window: tuple[int, int]) -> _Counts:
    """Sand counts per cell of every frame, reduced to the sums the statistics need."""
    k0, k1 = window
    r, c = box.h // cell, box.w // cell
    s1 = np.empty(n, np.int64)
    s2 = np.empty(n, np.int64)
    rows = np.empty((n, r), np.int64)
    cols = np.empty((n, c), np.int64)
    acc = np.zeros((r, c), np.int64)
    start = 0
    for blk in blocks:
        m = blk.shape[0]
        sl = slice(start, start + m)
        binary = blk > thr
        if cell == 1:
            u = binary.view(np.uint8)
            row_b = u.sum(axis=2, dtype=np.uint16 if box.w < 65536 else np.int64)
            col_b = u.sum(axis=1, dtype=np.uint16 if box.h < 65536 else np.int64)
            rows[sl] = row_b
            cols[sl] = col_b
            s1[sl] = row_b.sum(axis=1, dtype=np.int64)
            s2[sl] = s1[sl]  # k**2 == k for 0/1 counts
            cnt: np.ndarray = u
        else:
            cnt = cell_counts(binary, cell).astype(np.int64)
            s1[sl] = cnt.sum(axis=(1, 2))
            s2[sl] = np.einsum("tij,tij->t", cnt, cnt)
            rows[sl] = cnt.sum(axis=2)
            cols[sl] = cnt.sum(axis=1)
        a, b = max(k0, start) - start, min(k1, start + m) - start
        if b > a:
            acc += cnt[a:b].sum(axis=0, dtype=np.uint16 if cell == 1 else np.int64)
        start += m
    return _Counts(s1, s2, rows, cols, acc)


def _all_black(name: str, n: int, box: VesselBox, why: str) -> str:
    return (f"no sand found in {name!r}: in the vessel region {box.as_tuple()} of all {n} "
            f"frames {why} (all-black frames); allowed: frames showing white sand - check "
            "the vessel box, the threshold and the lighting")


def _chain(first: np.ndarray, rest: Any) -> Any:
    yield first
    yield from rest
