"""The one frame source of jbr's video code (:mod:`jbr.measure.video`, :mod:`jbr.mixing`).

:func:`open_frames` opens a video file with OpenCV, or takes frames already in memory
(an array, or any iterable of frames), checks them and hands them out one by one, in
the form the caller asks for:

- ``colour=True`` (the LED tracker of :mod:`jbr.measure`): ``(H, W, 3)`` ``uint8``
  frames as given, in the channel order of the source (OpenCV reads BGR);
- ``colour=False`` (:mod:`jbr.mixing`): 2-D ``uint8`` gray images (0 = black,
  255 = white), by :func:`to_gray`. Colour frames given in memory are taken as BGR
  and converted with the ITU-R BT.601 weights ``0.299 R + 0.587 G + 0.114 B``; frames
  read from a file with OpenCV's own conversion; ``bool`` frames (already classified)
  become 0/255; floating-point frames must lie in [0, 1] and are scaled by 255 and
  rounded.

Frames are read lazily, so a long video is never held in memory here. A source that
yields no frame at all raises ValueError when it is read. OpenCV is imported only when
a file is opened, so frames in memory need no OpenCV (``pip install jbr[video]`` adds
it).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._util import require_cv2

__all__ = ["FrameSource", "open_frames", "to_gray", "check_max_frames"]


@dataclass
class FrameSource:
    """An iterator of checked frames with what is known about them before reading.

    Attributes
    ----------
    frames : iterator of ndarray
        The frames (see :func:`open_frames` for their form).
    name : str
        The video file's path, or what the frames in memory are called.
    path : str or None
        The video file's path; None for frames in memory.
    file_fps : float or None
        Frame rate stored in the video file, Hz, if any.
    n_hint : int or None
        Expected number of frames (at most ``max_frames``), if known; a file's frame
        count is the container's claim, good for a progress bar, not for arithmetic.
    """

    frames: Iterator[np.ndarray]
    name: str
    path: str | None
    file_fps: float | None
    n_hint: int | None
    _release: Callable[[], None] | None = field(default=None, repr=False)

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.frames

    def close(self) -> None:
        """Release the video file (at once, without reading it to the end)."""
        if self._release is not None:
            self._release()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_max_frames(max_frames: Any) -> int | None:
    """``max_frames`` as an int or None; ValueError unless it is a positive integer."""
    if max_frames is not None and (not isinstance(max_frames, (int, np.integer))
                                   or isinstance(max_frames, bool) or max_frames < 1):
        raise ValueError(f"max_frames={max_frames!r}: must be an integer >= 1 (or None "
                         "for all frames)")
    return None if max_frames is None else int(max_frames)


def open_frames(source: Any, *, colour: bool = False, max_frames: int | None = None,
                arg: str = "source", label: str | None = None) -> FrameSource:
    """Open a video file or wrap an array/iterable of frames as checked frames.

    Parameters
    ----------
    source : str, os.PathLike, ndarray or iterable of ndarray
        A video file readable by OpenCV (needs ``jbr[video]``); an array of frames;
        or any iterable of frames. With ``colour=True`` an array has shape
        ``(n, H, W, 3)`` and each frame ``(H, W, 3)`` ``uint8``; with
        ``colour=False`` an array is ``(n, H, W)`` gray or ``(n, H, W, 3)`` BGR, and
        each frame anything :func:`to_gray` takes.
    colour : bool
        Hand out colour frames as given (True) or 2-D ``uint8`` gray frames (False).
    max_frames : int, optional
        Read at most this many frames.
    arg : str
        The caller's name for ``source``, for error messages.
    label : str, optional
        What to call frames in memory (``name``); by default a description such as
        ``"array(30, 200, 160)"`` or ``"list"``.

    Returns
    -------
    FrameSource

    Raises
    ------
    FileNotFoundError
        The video file does not exist.
    ValueError
        An empty or unreadable file, a bad ``max_frames``, an array of the wrong shape,
        a source that is none of the above; when read: a frame of the wrong shape or
        dtype, or no frame at all.
    ImportError
        A video file is given and OpenCV is not installed.
    """
    max_frames = check_max_frames(max_frames)
    if isinstance(source, (str, os.PathLike)):
        return _open_file(os.fspath(source), colour, max_frames)
    if isinstance(source, np.ndarray):
        _check_array(source.shape, colour, arg)
        name = f"array{tuple(source.shape)}" if label is None else label
    elif isinstance(source, Iterable):
        name = type(source).__name__ if label is None else label
    else:
        allowed = "(n, h, w, 3)" if colour else "(n, h, w) or (n, h, w, 3)"
        raise ValueError(f"{arg}={source!r}: must be a video path, an array {allowed} or "
                         "an iterable of frames")
    n_hint = len(source) if hasattr(source, "__len__") else None
    if n_hint is not None and max_frames is not None:
        n_hint = min(n_hint, max_frames)
    check = _colour_frame if colour else to_gray

    def gen() -> Iterator[np.ndarray]:
        k = -1
        for k, f in enumerate(source):
            if max_frames is not None and k >= max_frames:
                return
            yield check(f, name=f"frame {k}")
        if k < 0:
            raise ValueError(_no_frames(name))

    return FrameSource(gen(), name, None, None, n_hint)


def _no_frames(name: str) -> str:
    return (f"{name}: no frames could be read (the source contains no frames; allowed: "
            "at least one frame)")


def _check_array(shape: tuple[int, ...], colour: bool, arg: str) -> None:
    """An array of frames has the shape the frame form needs."""
    if colour:
        if len(shape) != 4:
            raise ValueError(f"{arg}: an array of frames must have shape (n, height, width, "
                             f"3), got {shape}")
    elif len(shape) not in (3, 4) or (len(shape) == 4 and shape[3] not in (1, 3)):
        raise ValueError(f"frames array has shape {shape}; allowed: (T, H, W) gray or "
                         "(T, H, W, 3) BGR")


def _colour_frame(frame: Any, *, name: str) -> np.ndarray:
    """A colour frame, checked: ``(H, W, 3)`` ``uint8``."""
    a = np.asarray(frame)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"{name}: must be a colour image (height, width, 3) of uint8, got "
                         f"shape {a.shape} dtype {a.dtype}")
    return a


def _open_file(path: str, colour: bool, max_frames: int | None) -> FrameSource:
    if not os.path.isfile(path):
        why = "it is not a file" if os.path.exists(path) else "the path does not exist"
        raise FileNotFoundError(f"{path}: no such video file ({why})")
    if os.path.getsize(path) == 0:
        raise ValueError(f"{path}: the video file is empty (0 bytes); allowed: a video "
                         "with at least one frame")
    cv2 = require_cv2(f"reading the video file {path!r} (frames in memory work without "
                      "it)")
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        cap.release()
        raise ValueError(f"{path}: OpenCV could not open this video (a truncated file, not "
                         "a video, or an unknown container or codec)")
    fps = float(cap.get(cv2.CAP_PROP_FPS))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    file_fps = fps if math.isfinite(fps) and fps > 0 else None
    n_hint = n if n > 0 else None
    if n_hint is not None and max_frames is not None:
        n_hint = min(n_hint, max_frames)

    def gen() -> Iterator[np.ndarray]:
        k = 0
        try:
            while max_frames is None or k < max_frames:
                ok, frame = cap.read()
                if not ok:
                    break
                if colour:
                    yield _colour_frame(frame, name=f"frame {k}")
                else:
                    if frame.ndim == 3 and frame.shape[2] == 3:
                        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                    yield to_gray(frame, name=f"frame {k} of {path!r}")
                k += 1
        finally:
            cap.release()
        if k == 0:
            raise ValueError(_no_frames(path))

    return FrameSource(gen(), path, path, file_fps, n_hint, cap.release)


# -------------------------------------------------------------------- gray frames
def to_gray(frame: Any, *, name: str = "frame") -> np.ndarray:
    """One frame as a 2-D ``uint8`` gray image.

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, 3)
        Gray or BGR frame: ``uint8``; ``bool`` (already classified: 0/255); another
        integer type with values in 0-255; or floating point in [0, 1] (scaled by 255
        and rounded). BGR is converted with the BT.601 weights
        ``0.299 R + 0.587 G + 0.114 B``.
    name : str
        How to call the frame in error messages.

    Returns
    -------
    ndarray of uint8, shape (H, W)
    """
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[2] == 3:
        a = _gray_from_bgr(a, name)
    elif a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise ValueError(
            f"{name} has shape {a.shape}; allowed: (H, W) gray or (H, W, 3) BGR"
        )
    return _gray_2d(a, name)


def _gray_2d(a: np.ndarray, name: str) -> np.ndarray:
    if a.dtype == np.uint8:
        return a
    if a.dtype == np.bool_:
        return a.view(np.uint8) * np.uint8(255)
    if np.issubdtype(a.dtype, np.integer):
        lo, hi = (int(a.min()), int(a.max())) if a.size else (0, 0)
        if lo < 0 or hi > 255:
            raise ValueError(
                f"{name} has integer values in [{lo}, {hi}]; allowed: 0-255 "
                "(convert to uint8 first)"
            )
        return a.astype(np.uint8)
    if np.issubdtype(a.dtype, np.floating):
        if a.size and not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or infinite values; allowed: [0, 1]")
        lo, hi = (float(a.min()), float(a.max())) if a.size else (0.0, 0.0)
        if lo < 0.0 or hi > 1.0:
            raise ValueError(
                f"{name} has floating-point values in [{lo:g}, {hi:g}]; allowed: [0, 1]"
            )
        return np.rint(a * 255.0).astype(np.uint8)
    raise ValueError(f"{name} has dtype {a.dtype}; allowed: uint8, bool, integer, float")


def _gray_from_bgr(a: np.ndarray, name: str) -> np.ndarray:
    if a.dtype != np.uint8:  # validate and convert each channel, then combine
        a = np.stack([_gray_2d(np.ascontiguousarray(a[:, :, i]), name) for i in range(3)],
                     axis=2)
    # BT.601 in 14-bit fixed point (within one gray level of OpenCV's cvtColor).
    b, g, r = (a[:, :, i].astype(np.uint32) for i in range(3))
    return ((b * 1868 + g * 9617 + r * 4899 + 8192) >> 14).astype(np.uint8)
