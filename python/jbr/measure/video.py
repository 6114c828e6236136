"""Piston displacement from video: track the red LED on the moving plate (thesis 4.1.4).

The thesis films the JBR with a high-speed camera against black curtains; a red LED
on the plate marks the piston (Figure 4-5), and a full-stroke up-and-down trial before
each set of runs fixes the pixel-to-metre ratio (about 1.25 px per mm). Per frame,
:func:`track_led`

1. thresholds red in HSV (hue within ``hue_tol`` of 0/180, saturation >= ``s_min``,
   value >= ``v_min``; the hue wraps around red),
2. labels the connected components (8-connected) of that mask and keeps those of at
   least ``min_area`` px: none -> the frame is rejected as *absent*, more than one ->
   *ambiguous*; a blob above ``max_area`` or touching the image border is rejected
   too,
3. takes the sub-pixel, intensity-weighted centroid of the red channel over the
   blob's bounding box widened by ``pad`` px, after subtracting the local background
   (median of the window's border) plus three robust standard deviations of it,
4. converts the image row to z (up positive; image rows grow downward) with a
   calibration: ``px_per_mm``, or ``stroke_px`` (the full stroke in px, or ``"auto"``
   for the tracked extent of a full-stroke trial) and ``stroke`` (m).

Rejected frames become NaN gaps in z and are listed with their reasons.

OpenCV is an optional dependency: ``pip install jbr[video]``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util import progress_bar, require_cv2
from .._video import open_frames
from ..params import Params
from .measurement import Measurement

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["track_led", "TrackResult", "RejectedFrame", "THESIS_PX_PER_MM"]

#: The thesis' camera scale, px per mm ("roughly every 1.25 pixel ... is
#: equivalent to 1 mm").
THESIS_PX_PER_MM = 1.25
_AUTO_PROGRESS_FRAMES = 200  # show a bar on a terminal from this many frames


def _ro(a: Any) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class RejectedFrame:
    """A frame without a usable LED position.

    Attributes
    ----------
    index : int
        Frame number (0-based).
    t : float
        Its time, s.
    reason : str
        ``"absent"``, ``"ambiguous"``, ``"too large"`` or ``"edge"``.
    detail : str
        What was seen (blob count, areas, positions).
    """

    index: int
    t: float
    reason: str
    detail: str = ""


@dataclass(frozen=True, eq=False, repr=False)
class TrackResult:
    """The LED track of one video.

    Attributes
    ----------
    t : numpy.ndarray, shape (n_frames,)
        Frame times ``t0 + index / fps``, s.
    z : numpy.ndarray
        Piston displacement up from ``y0_px``, m; NaN in rejected frames.
    x_px, y_px : numpy.ndarray
        Sub-pixel LED centroid in full-frame pixel coordinates (x right, y down),
        px; NaN in rejected frames.
    rejected : tuple of RejectedFrame
        The rejected frames with reasons.
    fps : float
        Frame rate used, Hz.
    px_per_m : float
        Scale used, px/m.
    y0_px : float
        Image row of z = 0, px (by default the lowest LED position seen).
    source : str
        The video path, or ``"<frames>"``.
    """

    t: np.ndarray
    z: np.ndarray
    x_px: np.ndarray
    y_px: np.ndarray
    rejected: tuple[RejectedFrame, ...]
    fps: float
    px_per_m: float
    y0_px: float
    source: str = "<frames>"

    def __post_init__(self) -> None:
        for key in ("t", "z", "x_px", "y_px"):
            object.__setattr__(self, key, _ro(getattr(self, key)))
        object.__setattr__(self, "rejected", tuple(self.rejected))

    @property
    def n_frames(self) -> int:
        """Number of frames read."""
        return int(self.t.size)

    @property
    def px_per_mm(self) -> float:
        """Scale, px/mm."""
        return self.px_per_m / 1000.0

    @property
    def rejected_indices(self) -> tuple[int, ...]:
        """Indices of the rejected frames."""
        return tuple(r.index for r in self.rejected)

    @property
    def stroke_px(self) -> float:
        """Tracked vertical extent ``max(y_px) - min(y_px)``, px (NaN if none)."""
        if not np.isfinite(self.y_px).any():
            return math.nan
        return float(np.nanmax(self.y_px) - np.nanmin(self.y_px))

    def __repr__(self) -> str:
        counts: dict[str, int] = {}
        for r in self.rejected:
            counts[r.reason] = counts.get(r.reason, 0) + 1
        why = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))
        rej = (
            f"{len(self.rejected)} rejected ({why})" if self.rejected else "0 rejected"
        )
        tracked = self.n_frames - len(self.rejected)
        if tracked:
            zr = f"z {np.nanmin(self.z) * 1e3:.4g}..{np.nanmax(self.z) * 1e3:.4g} mm"
        else:
            zr = "no z"
        return (
            f"TrackResult({self.source!r}: {self.n_frames} frames at {self.fps:.6g} "
            f"fps, {tracked} tracked, {rej}; {self.px_per_mm:.4g} px/mm, "
            f"y0 = {self.y0_px:.2f} px, {zr})"
        )

    def plot(self, axes: Any = None) -> Any:
        """The track at a glance: z (mm) against t with every rejected frame marked
        at the bottom by reason, and the LED path in the image (px, y down), where a
        lateral drift or a jump to a distractor shows at once.

        Parameters
        ----------
        axes : pair of matplotlib Axes, optional
            For the z trace and the image path; new ones by default.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(
                1, 2, figsize=(10, 3.6), width_ratios=[3, 1], constrained_layout=True
            )
        else:
            axes = list(np.atleast_1d(axes))
            if len(axes) < 2:
                raise ValueError(f"axes: need 2 axes (z trace, image path), got {len(axes)}")
            fig = axes[0].figure
        ax_z, ax_xy = axes[0], axes[1]
        ax_z.plot(self.t, self.z * 1e3, ".-", lw=0.8, ms=2, label="z")
        by_reason: dict[str, list[float]] = {}
        for r in self.rejected:
            by_reason.setdefault(r.reason, []).append(r.t)
        ok = np.isfinite(self.z)
        floor = float(np.nanmin(self.z) * 1e3) if ok.any() else 0.0
        for (reason, ts), mk in zip(sorted(by_reason.items()), "x+v^", strict=False):
            ax_z.plot(ts, np.full(len(ts), floor), mk, color="firebrick", ms=6,
                      ls="none", label=f"rejected: {reason} ({len(ts)})")
        ax_z.set_xlabel("t (s)")
        ax_z.set_ylabel("z (mm)")
        ax_z.set_title(f"{Path(self.source).name}: {self.n_frames - len(self.rejected)} of "
                       f"{self.n_frames} frames tracked, {self.px_per_mm:.4g} px/mm")
        ax_z.legend(loc="upper right", fontsize="small")
        sc = ax_xy.scatter(self.x_px[ok], self.y_px[ok], c=self.t[ok], s=4, cmap="viridis")
        ax_xy.axhline(self.y0_px, color="grey", ls="--", lw=0.8, label="z = 0")
        ax_xy.set_xlabel("x (px)")
        ax_xy.set_ylabel("y (px, down)")
        if not ax_xy.yaxis_inverted():
            ax_xy.invert_yaxis()
        ax_xy.set_aspect("equal", adjustable="datalim")
        ax_xy.set_title("LED path in the image")
        ax_xy.legend(loc="best", fontsize="small")
        if ok.any():
            fig.colorbar(sc, ax=ax_xy, label="t (s)")
        return fig

    def to_pandas(self) -> pd.DataFrame:
        """``z`` (m), ``x_px``, ``y_px`` and the ``rejected`` reason, indexed by t."""
        import pandas as pd

        reason = np.array([""] * self.n_frames, dtype=object)
        for r in self.rejected:
            reason[r.index] = r.reason
        df = pd.DataFrame(
            {"z": self.z, "x_px": self.x_px, "y_px": self.y_px, "rejected": reason},
            index=pd.Index(self.t, name="t"),
        )
        df.attrs.update(
            units={"t": "s", "z": "m", "x_px": "px", "y_px": "px"},
            fps=self.fps,
            px_per_m=self.px_per_m,
            y0_px=self.y0_px,
            source=self.source,
        )
        return df

    def to_measurement(
        self,
        params: Params | None = None,
        *,
        pressures: pd.DataFrame | Mapping[str, Any] | None = None,
        name: str | None = None,
        metadata: Mapping[str, Any] | None = None,
        **fields: float,
    ) -> Measurement:
        """The track as a :class:`Measurement` (rejected frames are gaps in z).

        Parameters
        ----------
        params : jbr.Params, optional
            Operating point; or give its fields (``p_feed``, ``frequency``,
            ``m_load``, ``duty``) as keywords, as for :class:`Measurement`.
        pressures : DataFrame or mapping, optional
            Pressures recorded on another clock sharing t = 0, e.g. the output of
            :func:`apply_calibration`: a ``t`` column (or index) in s and
            ``p_lower`` and/or ``p_upper`` in Pa absolute. They are interpolated
            linearly onto the frame times, which must lie within their time span.
        name : str, optional
            Defaults to the video's file stem.
        metadata : mapping, optional
            Merged over ``{"video": source, "fps", "px_per_mm", "y0_px",
            "rejected_frames"}``.
        """
        p_cols: dict[str, np.ndarray] = {}
        if pressures is not None:
            p_cols = _interp_pressures(pressures, self.t)
        meta: dict[str, Any] = {
            "video": self.source,
            "fps": self.fps,
            "px_per_mm": self.px_per_mm,
            "y0_px": self.y0_px,
            "rejected_frames": [[r.index, r.reason] for r in self.rejected],
        }
        meta.update(dict(metadata or {}))
        if name is None:
            name = Path(self.source).stem if self.source != "<frames>" else ""
        return Measurement(
            self.t,
            self.z,
            p_cols.get("p_lower"),
            p_cols.get("p_upper"),
            params=params,
            name=name,
            metadata=meta,
            **fields,
        )


def _interp_pressures(pressures: Any, t: np.ndarray) -> dict[str, np.ndarray]:
    import pandas as pd

    df = (
        pd.DataFrame(pressures)
        if not isinstance(pressures, pd.DataFrame)
        else pressures
    )
    if "t" in df.columns:
        tp = df["t"].to_numpy(dtype=np.float64)
    elif df.index.name == "t":
        tp = df.index.to_numpy(dtype=np.float64)
    else:
        raise ValueError(
            f"pressures: need a 't' column or index (s); columns: {list(df.columns)}"
        )
    keys = [k for k in ("p_lower", "p_upper") if k in df.columns]
    if not keys:
        raise ValueError(
            f"pressures: no p_lower or p_upper column; columns: {list(df.columns)}"
        )
    if tp.size < 2 or not np.all(np.diff(tp) > 0):
        raise ValueError("pressures: t must be strictly increasing with >= 2 samples")
    if t[0] < tp[0] or t[-1] > tp[-1]:
        raise ValueError(
            f"pressures: cover t = {tp[0]:g}..{tp[-1]:g} s but the video "
            f"spans {t[0]:g}..{t[-1]:g} s; allowed: the video within the "
            "pressure record (a shared clock with t = 0 at the same instant)"
        )
    return {k: np.interp(t, tp, df[k].to_numpy(dtype=np.float64)) for k in keys}


# ------------------------------------------------------------------- tracking
def track_led(
    video: Any,
    *,
    fps: float | None = None,
    px_per_mm: float | None = None,
    stroke_px: float | str | None = None,
    stroke: float = 0.3048,
    y0_px: float | None = None,
    t0: float = 0.0,
    roi: tuple[int, int, int, int] | None = None,
    hue_tol: int = 12,
    s_min: int = 90,
    v_min: int = 60,
    min_area: int = 4,
    max_area: int | None = None,
    pad: int | None = None,
    channel_order: str = "bgr",
    max_frames: int | None = None,
    progress: bool | None = None,
) -> TrackResult:
    """Track the red LED in a video and return the piston displacement z(t).

    Parameters
    ----------
    video : path-like, array or iterable of frames
        A video file OpenCV can read, an array ``(n, height, width, 3)`` of uint8
        frames, or an iterable of ``(height, width, 3)`` uint8 frames.
    fps : float, optional
        Capture frame rate, Hz. Required for frames; for a file it defaults to the
        rate stored in it. High-speed cameras often store a playback rate instead:
        give the capture rate then.
    px_per_mm : float, optional
        Scale, px per mm (the thesis: about 1.25). Exactly one of ``px_per_mm`` and
        ``stroke_px`` is required.
    stroke_px : float or "auto", optional
        The full stroke seen in the image, px; with ``"auto"`` the tracked vertical
        extent of this video is the full stroke (a full-stroke calibration trial,
        thesis 2.5). The scale is then ``stroke_px / stroke``.
    stroke : float
        Full stroke, m, for ``stroke_px`` (default the thesis cylinder's 12 in).
    y0_px : float, optional
        Image row of z = 0 (the LED with the piston on its bottom stop), px; by
        default the lowest LED position seen (the largest y).
    t0 : float
        Time of frame 0, s.
    roi : (x, y, width, height), optional
        Only search this rectangle of each frame, px; positions stay full-frame.
    hue_tol, s_min, v_min : int
        HSV threshold of "red" in OpenCV units (hue 0-180, S and V 0-255).
    min_area : int
        Smallest blob that counts as an LED (or as a second, ambiguous one), px.
    max_area : int, optional
        Largest blob accepted as the LED, px (no limit by default).
    pad : int, optional
        Margin around the blob's bounding box for the centroid window, px
        (default ``max(3, half the blob's larger side)``).
    channel_order : {"bgr", "rgb"}
        Channel order of the frames (OpenCV reads BGR).
    max_frames : int, optional
        Stop after this many frames.
    progress : bool, optional
        Show a tqdm progress bar; by default only on a terminal and from 200 frames.

    Returns
    -------
    TrackResult
        Per-frame times, z (m, up positive), pixel positions and rejected frames.

    Raises
    ------
    ImportError
        OpenCV is missing (``pip install jbr[video]``).
    FileNotFoundError
        The video file does not exist.
    ValueError
        Bad options, an unreadable video, frames of the wrong shape or dtype, or no
        frame with a usable LED when the calibration needs one.
    """
    cv2 = require_cv2("jbr.measure.track_led")
    px_per_m = _scale(px_per_mm, stroke_px, stroke)
    if fps is not None:
        fps = _positive("fps", fps)
    _check_track_options(channel_order, hue_tol, s_min, v_min, min_area, max_area, pad, t0)

    with open_frames(video, colour=True, max_frames=max_frames, arg="video",
                     label="<frames>") as frames:
        source = frames.name
        if fps is None:
            if frames.file_fps is None:
                raise ValueError(
                    "fps: required for frames (and for a video that does "
                    "not store its frame rate), Hz"
                )
            fps = frames.file_fps
        xs, ys, rejected = _track(
            frames,
            cv2,
            fps=fps,
            t0=float(t0),
            roi=roi,
            hue_tol=int(hue_tol),
            s_min=int(s_min),
            v_min=int(v_min),
            min_area=int(min_area),
            max_area=max_area,
            pad=pad,
            rgb=channel_order == "rgb",
            progress=progress,
            total=frames.n_hint,
        )
    n = xs.size  # >= 1: a source without frames raises ValueError when read
    x = np.asarray(xs)
    y = np.asarray(ys)
    px_per_m, y0 = _calibrate(y, px_per_m, stroke, y0_px, source)
    t = float(t0) + np.arange(n) / fps
    z = (y0 - y) / px_per_m
    return TrackResult(
        t=t,
        z=z,
        x_px=x,
        y_px=y,
        rejected=tuple(rejected),
        fps=fps,
        px_per_m=px_per_m,
        y0_px=y0,
        source=source,
    )


def _scale(px_per_mm: Any, stroke_px: Any, stroke: Any) -> float:
    """Pixels per metre from ``px_per_mm`` or ``stroke_px`` (exactly one); NaN for
    ``stroke_px="auto"`` (found from the track)."""
    if (px_per_mm is None) == (stroke_px is None):
        raise ValueError(
            f"px_per_mm={px_per_mm!r}, stroke_px={stroke_px!r}: give exactly "
            f"one scale (e.g. px_per_mm={THESIS_PX_PER_MM} or "
            "stroke_px='auto' on a full-stroke trial)"
        )
    if px_per_mm is not None:
        return _positive("px_per_mm", px_per_mm) * 1000.0
    stroke_m = _positive("stroke", stroke)
    if isinstance(stroke_px, str):
        if stroke_px != "auto":
            raise ValueError(f"stroke_px={stroke_px!r}: must be a number of px or 'auto'")
        return math.nan
    return _positive("stroke_px", stroke_px) / stroke_m


def _check_track_options(channel_order: str, hue_tol: Any, s_min: Any, v_min: Any,
                         min_area: Any, max_area: Any, pad: Any, t0: Any) -> None:
    """The LED detector's options, each against what is allowed."""
    if channel_order not in ("bgr", "rgb"):
        raise ValueError(f"channel_order={channel_order!r}: must be 'bgr' or 'rgb'")
    if not (isinstance(hue_tol, (int, np.integer)) and 0 <= hue_tol < 90):
        raise ValueError(f"hue_tol={hue_tol!r}: must be an integer in [0, 90)")
    for key, val in (("s_min", s_min), ("v_min", v_min)):
        if not (isinstance(val, (int, np.integer)) and 0 <= val <= 255):
            raise ValueError(f"{key}={val!r}: must be an integer in [0, 255]")
    if not (isinstance(min_area, (int, np.integer)) and min_area >= 1):
        raise ValueError(f"min_area={min_area!r}: must be an integer >= 1 px")
    if max_area is not None and not max_area >= min_area:
        raise ValueError(f"max_area={max_area!r}: must be >= min_area={min_area}")
    if pad is not None and not (isinstance(pad, (int, np.integer)) and pad >= 0):
        raise ValueError(f"pad={pad!r}: must be an integer >= 0 px")
    if not math.isfinite(float(t0)):
        raise ValueError(f"t0={t0!r}: must be finite")


def _calibrate(y: np.ndarray, px_per_m: float, stroke: Any, y0_px: Any, source: str
               ) -> tuple[float, float]:
    """(px per m, image row of z = 0): the scale from a full-stroke trial when it is
    NaN ("auto"), the zero from the lowest tracked position unless given."""
    good = np.isfinite(y)
    n = y.size
    if math.isnan(px_per_m):
        if good.sum() < 2:
            raise ValueError(
                f"{source}: stroke_px='auto' needs a tracked LED in at "
                f"least 2 frames; {int(good.sum())} of {n} tracked"
            )
        ext = float(y[good].max() - y[good].min())
        if ext <= 0:
            raise ValueError(f"{source}: stroke_px='auto': the LED did not move")
        px_per_m = ext / float(stroke)
    if y0_px is None:
        y0 = float(y[good].max()) if good.any() else math.nan
    else:
        y0 = float(y0_px)
        if not math.isfinite(y0):
            raise ValueError(f"y0_px={y0_px!r}: must be finite")
    return px_per_m, y0


def _positive(name: str, v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={v!r}: must be a real number") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name}={v!r}: must be finite and > 0")
    return x


def _track(
    frames: Iterable[np.ndarray],
    cv2: Any,
    *,
    fps: float,
    t0: float,
    roi: tuple[int, int, int, int] | None,
    hue_tol: int,
    s_min: int,
    v_min: int,
    min_area: int,
    max_area: int | None,
    pad: int | None,
    rgb: bool,
    progress: bool | None,
    total: int | None,
) -> tuple[np.ndarray, np.ndarray, list[RejectedFrame]]:
    xs: list[float] = []
    ys: list[float] = []
    rejected: list[RejectedFrame] = []
    to_hsv = cv2.COLOR_RGB2HSV if rgb else cv2.COLOR_BGR2HSV
    red = 0 if rgb else 2
    lo1 = np.array([0, s_min, v_min], np.uint8)
    hi1 = np.array([hue_tol, 255, 255], np.uint8)
    lo2 = np.array([180 - hue_tol, s_min, v_min], np.uint8)
    hi2 = np.array([180, 255, 255], np.uint8)
    shape: tuple[int, ...] | None = None
    long = total is None or total >= _AUTO_PROGRESS_FRAMES
    bar = progress_bar(total, "track_led", "frame", progress, long=long)
    try:
        for i, frame in enumerate(frames):  # (H, W, 3) uint8, checked by the source
            if shape is None:
                shape = frame.shape
                x_off, y_off, sub = _roi(roi, shape)
            elif frame.shape != shape:
                raise ValueError(
                    f"frame {i}: shape {frame.shape} differs from frame 0 {shape}"
                )
            img = frame[sub]
            pos, why = _locate(
                img, cv2, to_hsv, red, lo1, hi1, lo2, hi2, min_area, max_area, pad
            )
            if pos is None:
                xs.append(math.nan)
                ys.append(math.nan)
                rejected.append(RejectedFrame(i, t0 + i / fps, why[0], why[1]))
            else:
                xs.append(pos[0] + x_off)
                ys.append(pos[1] + y_off)
            bar.update(1)
    finally:
        bar.close()
    return np.asarray(xs, float), np.asarray(ys, float), rejected


def _roi(
    roi: tuple[int, int, int, int] | None, shape: tuple[int, ...]
) -> tuple[int, int, tuple[slice, slice]]:
    h, w = shape[:2]
    if roi is None:
        return 0, 0, (slice(0, h), slice(0, w))
    try:
        x, y, rw, rh = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"roi={roi!r}: must be (x, y, width, height) in px") from None
    if not (
        0 <= x < w
        and 0 <= y < h
        and rw >= 1
        and rh >= 1
        and x + rw <= w
        and y + rh <= h
    ):
        raise ValueError(f"roi={roi!r}: must lie within the {w} x {h} px frame")
    return x, y, (slice(y, y + rh), slice(x, x + rw))


def _locate(
    img: np.ndarray,
    cv2: Any,
    to_hsv: int,
    red: int,
    lo1: np.ndarray,
    hi1: np.ndarray,
    lo2: np.ndarray,
    hi2: np.ndarray,
    min_area: int,
    max_area: int | None,
    pad: int | None,
) -> tuple[tuple[float, float] | None, tuple[str, str]]:
    hsv = cv2.cvtColor(np.ascontiguousarray(img), to_hsv)
    mask = cv2.bitwise_or(cv2.inRange(hsv, lo1, hi1), cv2.inRange(hsv, lo2, hi2))
    _n, _labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = np.flatnonzero(areas >= min_area) + 1
    if big.size == 0:
        largest = int(areas.max()) if areas.size else 0
        return None, (
            "absent",
            f"no red blob of >= {min_area} px (largest {largest} px)",
        )
    if big.size > 1:
        desc = "; ".join(
            f"{int(stats[k, cv2.CC_STAT_AREA])} px at "
            f"({cents[k, 0]:.1f}, {cents[k, 1]:.1f})"
            for k in big[:5]
        )
        return None, ("ambiguous", f"{big.size} red blobs: {desc}")
    k = int(big[0])
    area = int(stats[k, cv2.CC_STAT_AREA])
    if max_area is not None and area > max_area:
        return None, (
            "too large",
            f"blob of {area} px > max_area={max_area} px at "
            f"({cents[k, 0]:.1f}, {cents[k, 1]:.1f})",
        )
    bx, by = int(stats[k, cv2.CC_STAT_LEFT]), int(stats[k, cv2.CC_STAT_TOP])
    bw, bh = int(stats[k, cv2.CC_STAT_WIDTH]), int(stats[k, cv2.CC_STAT_HEIGHT])
    H, W = mask.shape
    if bx == 0 or by == 0 or bx + bw >= W or by + bh >= H:
        return None, (
            "edge",
            f"blob of {area} px touches the image border at "
            f"({cents[k, 0]:.1f}, {cents[k, 1]:.1f})",
        )
    m = max(3, (max(bw, bh) + 1) // 2) if pad is None else int(pad)
    x0, y0 = max(bx - m, 0), max(by - m, 0)
    x1, y1 = min(bx + bw + m, W), min(by + bh + m, H)
    win = img[y0:y1, x0:x1, red].astype(np.float64)
    border = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
    bg = float(np.median(border))
    noise = 1.4826 * float(np.median(np.abs(border - bg)))
    wgt = np.clip(win - (bg + 3.0 * noise), 0.0, None)
    total = float(wgt.sum())
    if total <= 0.0:
        return None, (
            "absent",
            f"blob of {area} px at ({cents[k, 0]:.1f}, "
            f"{cents[k, 1]:.1f}) has no red signal above background",
        )
    yy, xx = np.mgrid[y0:y1, x0:x1]
    return (float((wgt * xx).sum() / total), float((wgt * yy).sum() / total)), ("", "")
