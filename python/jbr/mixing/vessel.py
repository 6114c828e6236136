"""Where the vessel is in each frame: a calibration box, the white wrap, tracking.

The camera is fixed and the vessel moves up and down with the piston, so the vessel
region is a box that keeps its columns and shifts by a whole number of rows from frame
to frame. The box is calibrated once on the first frame, either given by the user
(``VesselBox(x, y, w, h)``, pixels, origin at the top-left corner, y downwards) or
found from the *white wrap* of thesis 4.3.1 (Figures 4-16 to 4-19).

The wrap model
    The thesis' text for 4.3.1 is not available to us; what is implemented is this
    reading of its figures: everything in view is black except the sand and a white
    wrap, a band of the same width on all four sides that frames the vessel window.
    :func:`find_wrap` takes the white connected region that encloses the largest dark
    hole (or, given a box, the smallest white region around it), measures the band
    width as the smallest of the per-side median run lengths (sand touching one side
    of the band only lengthens that side), and the vessel is the window inside the band.

Tracking
    The vertical offset of each frame is found by matching a *marker* (a region that
    moves with the vessel and has vertical contrast: by default the wrap's left and
    right bands, whose ends are sharp edges) against the first frame: the column-
    averaged gray profile of the marker rows is compared, by zero-mean normalised
    cross-correlation, with the same profile shifted by every whole number of rows that
    keeps the vessel and the marker inside the frame. Offsets are whole pixels.

    Each match has a quality score, the normalised cross-correlation of the marker
    profile with the first frame's (1: the same up to brightness and contrast). A track
    that is lost is an error, never a silent clamp to the nearest offset searched
    (:class:`TrackLostError`): a best score below ``min_score`` (the marker occluded or
    changed), or a best match beyond the offsets searched, found by matching the part
    of the marker still in view at the offsets past the search range (the vessel left
    the frame, or moved more than ``max_shift``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._video import to_gray
from .concentration import classify

__all__ = ["VesselBox", "Wrap", "Marker", "find_wrap", "find_vessel", "VesselTracker",
           "track_vessel", "TrackMatch", "VesselTrack", "TrackLostError", "MIN_SCORE"]

_BOX_HELP = "allowed: four integers x,y,w,h (pixels) with x, y >= 0 and w, h >= 1"

#: Default least match score (normalised cross-correlation) of a followed marker.
MIN_SCORE = 0.8


class TrackLostError(ValueError):
    """The vessel could not be followed in a frame: the marker is occluded or changed
    (its best match scores below ``min_score``), the vessel left the frame, or it moved
    further than ``max_shift``. The message names the frame and what was found."""


@dataclass(frozen=True)
class TrackMatch:
    """One frame's match: the offset (rows, + down) and its score (normalised
    cross-correlation of the marker profile with the first frame's, at most 1)."""

    offset: int
    score: float


@dataclass(frozen=True, eq=False)
class VesselTrack:
    """What :func:`track_vessel` found: per frame the offset (rows, + down, int64) and
    the match score (1 for the first frame, which is the reference)."""

    offset: np.ndarray
    score: np.ndarray

    @property
    def min_score(self) -> float:
        """The worst match of the track."""
        return float(self.score.min())

    def __repr__(self) -> str:
        return (f"VesselTrack({self.offset.size} frames, offsets {int(self.offset.min())}.."
                f"{int(self.offset.max())} px, least match score {self.min_score:.3f})")


@dataclass(frozen=True)
class VesselBox:
    """A box in frame pixels: left column ``x``, top row ``y``, width ``w``, height ``h``.

    The box covers columns ``x .. x + w - 1`` and rows ``y .. y + h - 1``.
    """

    x: int
    y: int
    w: int
    h: int

    def __post_init__(self) -> None:
        vals = (self.x, self.y, self.w, self.h)
        ok = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in vals)
        if not ok or self.x < 0 or self.y < 0 or self.w < 1 or self.h < 1:
            raise ValueError(f"vessel box {vals!r}; {_BOX_HELP}")
        for k, v in zip("xywh", vals):
            object.__setattr__(self, k, int(v))

    @classmethod
    def parse(cls, value: Any, *, name: str = "vessel") -> VesselBox:
        """A box from a ``VesselBox``, a 4-sequence or the text ``"x,y,w,h"``."""
        if isinstance(value, VesselBox):
            return value
        if isinstance(value, str):
            parts = [p.strip() for p in value.replace(" ", ",").split(",") if p.strip()]
            try:
                nums = [int(p) for p in parts]
            except ValueError:
                raise ValueError(f"{name}={value!r}; {_BOX_HELP}") from None
        else:
            try:
                nums = list(value)
            except TypeError:
                raise ValueError(f"{name}={value!r}; {_BOX_HELP}") from None
            if not all(isinstance(v, (int, np.integer)) or
                       (isinstance(v, float) and v.is_integer()) for v in nums):
                raise ValueError(f"{name}={value!r}; {_BOX_HELP}")
            nums = [int(v) for v in nums]
        if len(nums) != 4:
            raise ValueError(f"{name}={value!r}; {_BOX_HELP}")
        try:
            return cls(*nums)
        except ValueError:
            raise ValueError(f"{name}={value!r}; {_BOX_HELP}") from None

    def check_inside(self, shape: tuple[int, ...], *, name: str = "vessel") -> None:
        """Raise ValueError unless the box lies inside a frame of ``shape`` (H, W)."""
        fh, fw = shape[:2]
        if self.x + self.w > fw or self.y + self.h > fh:
            raise ValueError(
                f"{name}={self.as_tuple()} (x,y,w,h) lies outside the {fw} x {fh} px "
                f"frame; allowed: x + w <= {fw} and y + h <= {fh}"
            )

    def as_tuple(self) -> tuple[int, int, int, int]:
        """``(x, y, w, h)``."""
        return (self.x, self.y, self.w, self.h)

    def __str__(self) -> str:
        return f"{self.x},{self.y},{self.w},{self.h}"


@dataclass(frozen=True)
class Marker:
    """Frame region whose vertical motion is the vessel's: column ranges and a row range.

    ``columns`` is a tuple of half-open ``(c0, c1)`` ranges, ``rows`` one ``(r0, r1)``.
    """

    columns: tuple[tuple[int, int], ...]
    rows: tuple[int, int]

    @classmethod
    def from_box(cls, box: Any, *, name: str = "marker") -> Marker:
        """The marker covering a box ``(x, y, w, h)``."""
        b = VesselBox.parse(box, name=name)
        return cls(((b.x, b.x + b.w),), (b.y, b.y + b.h))

    def check_inside(self, shape: tuple[int, ...], *, name: str = "marker") -> None:
        """Raise ValueError unless the marker lies inside a frame of ``shape``."""
        fh, fw = shape[:2]
        r0, r1 = self.rows
        bad = not (0 <= r0 < r1 <= fh) or any(not (0 <= c0 < c1 <= fw)
                                              for c0, c1 in self.columns)
        if bad:
            raise ValueError(f"{name} columns {self.columns}, rows {self.rows} lie outside "
                             f"the {fw} x {fh} px frame; allowed: inside the frame")


@dataclass(frozen=True)
class Wrap:
    """A white wrap framing the vessel: its outer box and its band width (pixels)."""

    outer: VesselBox
    thickness: int

    def vessel(self, margin: int = 0) -> VesselBox:
        """The vessel window inside the band, shrunk by ``margin`` more pixels a side."""
        if isinstance(margin, bool) or not isinstance(margin, (int, np.integer)) or margin < 0:
            raise ValueError(f"margin={margin!r}; allowed: a non-negative integer (pixels)")
        d = self.thickness + int(margin)
        o = self.outer
        if o.w - 2 * d < 2 or o.h - 2 * d < 2:
            raise ValueError(f"margin={margin} leaves no vessel inside the wrap {o.as_tuple()}"
                             f" of band width {self.thickness}; allowed: a smaller margin")
        return VesselBox(o.x + d, o.y + d, o.w - 2 * d, o.h - 2 * d)

    def marker(self, shape: tuple[int, ...]) -> Marker:
        """The wrap's left and right bands, with a few rows of background above/below."""
        o, t = self.outer, self.thickness
        pad = max(3, t)
        r0, r1 = max(0, o.y - pad), min(shape[0], o.y + o.h + pad)
        return Marker(((o.x, o.x + t), (o.x + o.w - t, o.x + o.w)), (r0, r1))


def _run_from_edge(mask: np.ndarray) -> np.ndarray:
    """Length of the leading run of True along axis 1, per row."""
    first_false = np.argmin(mask, axis=1)
    return np.where(mask.all(axis=1), mask.shape[1], first_false)


def _band_width(m: np.ndarray) -> int:
    h, w = m.shape
    mid_r = m[h // 4: h - h // 4 or None]
    mid_c = m[:, w // 4: w - w // 4 or None].T
    sides = [_run_from_edge(mid_r), _run_from_edge(mid_r[:, ::-1]),
             _run_from_edge(mid_c), _run_from_edge(mid_c[:, ::-1])]
    return int(min(np.median(s) for s in sides))


def find_wrap(frame: Any, *, near: Any = None, threshold: Any = "otsu") -> Wrap:
    """Find the white wrap that frames the vessel (thesis 4.3.1; see the module notes).

    Parameters
    ----------
    frame : array_like, shape (H, W) or (H, W, 3)
        One frame (gray or BGR; see :func:`jbr.mixing.to_gray`), ideally with the bed
        at rest.
    near : VesselBox or (x, y, w, h), optional
        A vessel box given by the user: the wrap is then the smallest white region
        whose bounding box contains it. Without it, the white region enclosing the
        largest dark hole is taken.
    threshold : "otsu" or float
        How white is told from black (see :func:`jbr.mixing.classify`).

    Returns
    -------
    Wrap

    Raises
    ------
    ValueError
        If no white region frames a dark window (or the given box).
    """
    from scipy import ndimage

    gray = to_gray(frame)
    white = classify(gray, threshold)
    labels, n = ndimage.label(white)
    if n == 0:
        raise ValueError("no white wrap found: the frame has no white pixels")
    sizes = np.bincount(labels.ravel())[1:]
    order = np.argsort(sizes)[::-1][:50]  # the wrap is among the large regions
    slices = ndimage.find_objects(labels)
    box = VesselBox.parse(near, name="vessel") if near is not None else None
    best: tuple[float, int, tuple[slice, slice]] | None = None
    for i in order:
        sl = slices[i]
        if sl is None:
            continue
        r, c = sl
        if r.stop - r.start < 3 or c.stop - c.start < 3:
            continue
        if box is not None:
            inside = (c.start <= box.x and box.x + box.w <= c.stop and
                      r.start <= box.y and box.y + box.h <= r.stop)
            if not inside:
                continue
            score = -float((r.stop - r.start) * (c.stop - c.start))  # smallest box wins
        else:
            m = labels[sl] == i + 1
            score = float(ndimage.binary_fill_holes(m).sum() - m.sum())  # hole area
            if score < 4:
                continue
        if best is None or score > best[0]:
            best = (score, int(i), sl)
    if best is None:
        where = f" around vessel={box.as_tuple()}" if box is not None else ""
        raise ValueError(f"no white wrap found{where}: no white region frames a dark "
                         "window; pass the vessel box (and marker) explicitly")
    _, i, (r, c) = best
    m = labels[r, c] == i + 1
    t = _band_width(m)
    outer = VesselBox(c.start, r.start, c.stop - c.start, r.stop - r.start)
    if t < 1 or 2 * t + 2 > min(outer.w, outer.h):
        raise ValueError(f"no white wrap found: the white region {outer.as_tuple()} is not "
                         "a band around a window")
    return Wrap(outer, t)


def find_vessel(frame: Any, *, margin: int = 0, threshold: Any = "otsu") -> VesselBox:
    """The vessel window inside the white wrap of one frame (see :func:`find_wrap`).

    Parameters
    ----------
    frame : array_like
        One frame, gray or BGR.
    margin : int
        Extra pixels to leave out on each side inside the wrap (e.g. the vessel wall).
    threshold : "otsu" or float
        White/black threshold for finding the wrap.

    Returns
    -------
    VesselBox
    """
    return find_wrap(frame, threshold=threshold).vessel(margin)


class VesselTracker:
    """Vertical offset (rows, + downwards) of each frame's vessel against the first.

    Parameters
    ----------
    reference : ndarray of uint8, shape (H, W)
        The calibration frame (gray) in which ``vessel`` and ``marker`` are given.
    vessel : VesselBox
        The vessel box in the reference frame; every offset keeps it inside the frame.
    marker : Marker
        The region matched from frame to frame.
    max_shift : int, optional
        Largest offset searched, pixels (default: any that keeps the boxes in frame).
    min_score : float
        Least match score (normalised cross-correlation, in (-1, 1)) of a frame; a worse
        best match raises :class:`TrackLostError`.
    """

    def __init__(self, reference: np.ndarray, vessel: VesselBox, marker: Marker,
                 max_shift: int | None = None, min_score: float = MIN_SCORE) -> None:
        h = reference.shape[0]
        marker.check_inside(reference.shape)
        vessel.check_inside(reference.shape)
        if (isinstance(min_score, bool) or not isinstance(min_score, (int, float, np.number))
                or not -1.0 < float(min_score) < 1.0):
            raise ValueError(f"min_score={min_score!r}; allowed: a number in (-1, 1), the "
                             f"least normalised cross-correlation (default {MIN_SCORE})")
        r0, r1 = marker.rows
        lo = max(-r0, -vessel.y)
        hi = min(h - r1, h - vessel.y - vessel.h)
        self.frame_lo, self.frame_hi = lo, hi  # the offsets that keep both in frame
        if max_shift is not None:
            if (isinstance(max_shift, bool) or not isinstance(max_shift, (int, np.integer))
                    or max_shift < 0):
                raise ValueError(f"max_shift={max_shift!r}; allowed: a non-negative "
                                 "integer (pixels) or None")
            lo, hi = max(lo, -int(max_shift)), min(hi, int(max_shift))
        self.shape = reference.shape
        self.vessel, self.marker = vessel, marker
        self.max_shift = None if max_shift is None else int(max_shift)
        self.min_score = float(min_score)
        self.columns = marker.columns
        self.n_cols = sum(c1 - c0 for c0, c1 in marker.columns)
        self.length = r1 - r0
        self.lo, self.hi = lo, hi
        self.rows = (r0 + lo, r1 + hi)
        tmpl = self._profile(reference, r0, r1)
        tmpl -= tmpl.mean()
        if float(np.sqrt(np.mean(tmpl**2))) < 1.0:
            raise ValueError(
                f"marker columns {marker.columns}, rows {marker.rows} has no vertical "
                "contrast to follow (its gray profile is flat); allowed: a region that "
                "moves with the vessel and contains a horizontal edge (e.g. the ends of "
                "the white wrap), or marker=None for a fixed vessel"
            )
        self.template = tmpl
        self._tnorm = float(np.sqrt(tmpl @ tmpl))

    def _profile(self, gray: np.ndarray, a: int, b: int) -> np.ndarray:
        acc = np.zeros(b - a, dtype=np.int64)
        for c0, c1 in self.columns:
            acc += gray[a:b, c0:c1].sum(axis=1, dtype=np.int64)
        return acc / float(self.n_cols)

    def _scores(self, p: np.ndarray) -> np.ndarray:
        """Normalised cross-correlation of the template with every full window of p."""
        n = self.length
        num = np.correlate(p, self.template, mode="valid")  # template is zero-mean
        cs = np.concatenate(([0.0], np.cumsum(p)))
        cs2 = np.concatenate(([0.0], np.cumsum(p * p)))
        s1 = cs[n:] - cs[:-n]
        ss = (cs2[n:] - cs2[:-n]) - s1 * s1 / n
        den = np.sqrt(np.maximum(ss, 0.0)) * self._tnorm
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(den > 1e-9 * n, num / den, -np.inf)

    def _beyond(self, gray: np.ndarray) -> TrackMatch | None:
        """The best match over every offset at which a quarter or more of the marker is
        still in the frame (partial windows: the rows in view against the same rows of
        the template), if it lies outside the offsets searched and beats them."""
        h = self.shape[0]
        r0, r1 = self.marker.rows
        n = self.length
        keep = max(3, n // 4)
        full = self._profile(gray, 0, h)
        best: TrackMatch | None = None
        for s in range(-r0 - (n - keep), h - r1 + (n - keep) + 1):
            if self.lo <= s <= self.hi:
                continue
            a, b = max(0, r0 + s), min(h, r1 + s)
            t = self.template[a - (r0 + s): b - (r0 + s)]
            p = full[a:b]
            t, p = t - t.mean(), p - p.mean()
            den = float(np.sqrt((t @ t) * (p @ p)))
            if den <= 1e-9 * n:
                continue
            sc = float(t @ p) / den
            if best is None or sc > best.score:
                best = TrackMatch(s, sc)
        return best

    def match(self, gray: np.ndarray, frame: int | None = None) -> TrackMatch:
        """The offset of ``gray`` (a frame of the reference's shape) and its score.

        Raises
        ------
        TrackLostError
            If the best match scores below ``min_score``, or lies beyond the offsets
            searched (the vessel left the frame or moved more than ``max_shift``).
        """
        score = self._scores(self._profile(gray, *self.rows))
        k = int(np.argmax(score))
        m = TrackMatch(self.lo + k, float(score[k]))
        where = "" if frame is None else f" at frame {frame}"
        if m.offset in (self.lo, self.hi) or not m.score >= self.min_score:
            # at the edge of the search, or no good match in it: look past it
            out = self._beyond(gray)
            if out is not None and out.score > m.score and out.score >= self.min_score:
                self._raise_beyond(out, where)
        if not m.score >= self.min_score:
            raise TrackLostError(
                f"lost the vessel{where}: the best match of the marker (columns "
                f"{self.columns}, rows {self.marker.rows}) scores {m.score:.3f}, below "
                f"min_score={self.min_score:g} (the marker occluded or changed); allowed: "
                "frames in which the marker is in view and unchanged, or a lower min_score"
            )
        return m

    def _raise_beyond(self, out: TrackMatch, where: str) -> None:
        way = f"{abs(out.offset)} px {'down' if out.offset > 0 else 'up'}"
        if not self.frame_lo <= out.offset <= self.frame_hi:
            fh, fw = self.shape[:2]
            raise TrackLostError(
                f"the vessel left the frame{where}: it moved {way} (match score "
                f"{out.score:.3f} on the part of the marker still in view), but only "
                f"offsets {self.frame_lo}..{self.frame_hi} px keep the vessel box "
                f"{self.vessel.as_tuple()} and the marker rows {self.marker.rows} inside "
                f"the {fw} x {fh} px frame; allowed: frames in which the vessel and the "
                "marker stay in view"
            )
        raise TrackLostError(
            f"the vessel moved {way}{where} (match score {out.score:.3f}), more than "
            f"max_shift={self.max_shift}; allowed: max_shift >= {abs(out.offset)}, or "
            "max_shift=None"
        )

    def __call__(self, gray: np.ndarray) -> int:
        """The offset of ``gray`` (a frame of the reference's shape), whole rows; see
        :meth:`match`."""
        return self.match(gray).offset


def track_vessel(frames: Any, vessel: Any, marker: Any = "wrap", *,
                 max_shift: int | None = None, min_score: float = MIN_SCORE) -> VesselTrack:
    """Vertical offset of the vessel in each frame against the first (pixels, + down).

    Parameters
    ----------
    frames : array_like (T, H, W) or (T, H, W, 3), or iterable of frames
        The frames; the first is the calibration frame.
    vessel : VesselBox or (x, y, w, h)
        The vessel box in the first frame.
    marker : "wrap" or (x, y, w, h)
        What to follow: the white wrap around ``vessel`` or any region of the first
        frame that moves with the vessel and has a horizontal edge.
    max_shift : int, optional
        Largest offset searched, pixels.
    min_score : float
        Least match score (normalised cross-correlation) accepted in a frame.

    Returns
    -------
    VesselTrack
        ``offset``: row offsets, int64, shape (T,); the vessel of frame k covers rows
        ``y + offset[k]`` onwards. ``score``: the match score of each frame.

    Raises
    ------
    TrackLostError
        If the track is lost in a frame (see :meth:`VesselTracker.match`).
    """
    it = iter(frames)
    try:
        first = to_gray(next(it), name="frame 0")
    except StopIteration:
        raise ValueError("frames is empty; allowed: at least one frame") from None
    box = VesselBox.parse(vessel)
    box.check_inside(first.shape)
    tracker = VesselTracker(first, box, resolve_marker(marker, first, box), max_shift,
                            min_score)
    off, score = [0], [1.0]
    for k, f in enumerate(it, start=1):
        g = to_gray(f, name=f"frame {k}")
        if g.shape != first.shape:
            raise ValueError(f"frame {k} has shape {g.shape}; all frames must be "
                             f"{first.shape}")
        m = tracker.match(g, frame=k)
        off.append(m.offset)
        score.append(m.score)
    return VesselTrack(np.asarray(off, dtype=np.int64), np.asarray(score, dtype=float))


def resolve_marker(marker: Any, first: np.ndarray, vessel: VesselBox,
                   wrap: Wrap | None = None) -> Marker:
    """A Marker from a ``marker=`` argument ("wrap", a box, or a Marker)."""
    if isinstance(marker, Marker):
        return marker
    if isinstance(marker, str):
        if marker.lower() != "wrap":
            raise ValueError(f"marker={marker!r}; allowed: 'wrap', a box (x, y, w, h), "
                             "or None")
        if wrap is None:
            wrap = find_wrap(first, near=vessel)
        return wrap.marker(first.shape)
    m = Marker.from_box(marker, name="marker")
    m.check_inside(first.shape)
    return m

