"""Frames in, frames out: video files through OpenCV, arrays through NumPy.

OpenCV is imported only here and only when a video file is read or written, so the
rest of :mod:`jbr.mixing` works on NumPy arrays without it (``pip install jbr[video]``
adds it).

Every frame reaching the analysis is a 2-D ``uint8`` gray image (0 = black,
255 = white). Colour frames are taken as BGR (OpenCV's order) and converted with
the ITU-R BT.601 weights ``0.299 R + 0.587 G + 0.114 B``; ``bool`` frames (already
classified) become 0/255; floating-point frames must lie in [0, 1] and are scaled by
255 and rounded.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util import require_cv2

__all__ = ["read_video", "write_video", "FrameSource", "open_frames"]




def _opencv() -> Any:
    return require_cv2("jbr.mixing (reading or writing video files; arrays of frames "
                       "work without it)")


def to_gray(frame: np.ndarray, *, name: str = "frame") -> np.ndarray:
    """One frame as a 2-D ``uint8`` gray image (see the module docstring for the rules).

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, 3)
        Gray or BGR frame, ``uint8``, ``bool``, another integer type with values in
        0-255, or floating point in [0, 1].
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


@dataclass
class FrameSource:
    """An iterator of gray frames with what is known about them before reading."""

    frames: Iterator[np.ndarray]
    name: str
    file_fps: float | None  #: frame rate stored in the video file (Hz), if any
    n_hint: int | None  #: expected number of frames, if known (for progress bars)
    close: Any = None

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.frames


def open_frames(source: Any, *, max_frames: int | None = None) -> FrameSource:
    """Open a video file or wrap an array/iterable of frames as gray ``uint8`` frames.

    Parameters
    ----------
    source : str, os.PathLike, ndarray or iterable of ndarray
        A video file readable by OpenCV; an array of frames of shape (T, H, W) or
        (T, H, W, 3); or any iterable of 2-D/3-D frames.
    max_frames : int, optional
        Read at most this many frames.
    """
    if max_frames is not None and (not isinstance(max_frames, (int, np.integer))
                                   or isinstance(max_frames, bool) or max_frames < 1):
        raise ValueError(f"max_frames={max_frames!r}; allowed: a positive integer or None")
    if isinstance(source, (str, os.PathLike)):
        return _open_video(os.fspath(source), max_frames)
    if isinstance(source, np.ndarray):
        if source.ndim not in (3, 4) or (source.ndim == 4 and source.shape[3] not in (1, 3)):
            raise ValueError(
                f"frames array has shape {source.shape}; allowed: (T, H, W) gray or "
                "(T, H, W, 3) BGR"
            )
        n = source.shape[0] if max_frames is None else min(source.shape[0], max_frames)
        it = (to_gray(source[k], name=f"frame {k}") for k in range(n))
        return FrameSource(it, f"array{tuple(source.shape)}", None, n)
    if isinstance(source, Iterable):
        n_hint = len(source) if hasattr(source, "__len__") else None  # type: ignore[arg-type]

        def gen() -> Iterator[np.ndarray]:
            for k, f in enumerate(source):
                if max_frames is not None and k >= max_frames:
                    return
                yield to_gray(f, name=f"frame {k}")

        if n_hint is not None and max_frames is not None:
            n_hint = min(n_hint, max_frames)
        return FrameSource(gen(), type(source).__name__, None, n_hint)
    raise ValueError(
        f"video_or_frames={type(source).__name__}; allowed: a video file path, an array "
        "(T, H, W) or (T, H, W, 3), or an iterable of frames"
    )


def _open_video(path: str, max_frames: int | None) -> FrameSource:
    if not os.path.exists(path):
        raise FileNotFoundError(f"video file {path!r} does not exist")
    if os.path.isfile(path) and os.path.getsize(path) == 0:
        raise ValueError(f"video file {path!r} is empty (0 bytes); allowed: a video with "
                         "at least one frame")
    cv2 = _opencv()
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        cap.release()
        raise ValueError(f"video file {path!r} could not be opened by OpenCV (an empty or "
                         "truncated file, not a video, or an unsupported codec)")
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
                    return
                if frame.ndim == 3 and frame.shape[2] == 3:
                    frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                yield to_gray(frame, name=f"frame {k} of {path!r}")
                k += 1
        finally:
            cap.release()

    return FrameSource(gen(), path, file_fps, n_hint, close=cap.release)


def read_video(path: str | os.PathLike[str], *, max_frames: int | None = None
               ) -> tuple[np.ndarray, float | None]:
    """Read a whole video file into memory as gray frames.

    Parameters
    ----------
    path : str or os.PathLike
        Video file readable by OpenCV (needs ``jbr[video]``).
    max_frames : int, optional
        Read at most this many frames.

    Returns
    -------
    frames : ndarray of uint8, shape (T, H, W)
    fps : float or None
        Frame rate stored in the file (Hz), None if the file has none.
    """
    src = _open_video(os.fspath(path), max_frames)
    frames = list(src)
    if not frames:
        raise ValueError(f"video file {os.fspath(path)!r} contains no frames")
    return np.stack(frames), src.file_fps


def write_video(path: str | os.PathLike[str], frames: Any, fps: float, *,
                codec: str = "mp4v") -> None:
    """Write frames to a video file with OpenCV (needs ``jbr[video]``).

    Parameters
    ----------
    path : str or os.PathLike
        Output file; its extension must suit the codec (``.mp4`` for ``mp4v``,
        ``.avi`` for ``MJPG``/``FFV1``).
    frames : ndarray (T, H, W) or (T, H, W, 3), or iterable of frames
        Gray or BGR frames (see :func:`to_gray` for the accepted types).
    fps : float
        Frame rate stored in the file, Hz.
    codec : str
        Four-character code, e.g. ``"mp4v"`` (lossy) or ``"FFV1"`` (lossless).
    """
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps={fps!r}; allowed: a positive frame rate in Hz")
    if not (isinstance(codec, str) and len(codec) == 4):
        raise ValueError(f"codec={codec!r}; allowed: a four-character code like 'mp4v'")
    cv2 = _opencv()
    writer = None
    try:
        for k, f in enumerate(frames):
            g = to_gray(f, name=f"frame {k}")
            if writer is None:
                h, w = g.shape
                writer = cv2.VideoWriter(os.fspath(path), cv2.VideoWriter_fourcc(*codec),
                                         float(fps), (w, h), False)
                if not writer.isOpened():
                    raise ValueError(f"OpenCV cannot write {os.fspath(path)!r} with "
                                     f"codec={codec!r}")
                shape = g.shape
            elif g.shape != shape:
                raise ValueError(f"frame {k} has shape {g.shape}; all frames must be "
                                 f"{shape}")
            writer.write(g)
        if writer is None:
            raise ValueError("frames is empty; allowed: at least one frame")
    finally:
        if writer is not None:
            writer.release()
