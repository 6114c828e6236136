"""Video files for :mod:`jbr.mixing`: read into gray frames, written from them.

Frames come from the one frame source of jbr's video code (:func:`jbr._video.open_frames`,
re-exported here with :class:`FrameSource` and :func:`to_gray`): every frame reaching
the analysis is a 2-D ``uint8`` gray image (0 = black, 255 = white). Colour frames are
taken as BGR (OpenCV's order) and converted with the ITU-R BT.601 weights
``0.299 R + 0.587 G + 0.114 B``; ``bool`` frames (already classified) become 0/255;
floating-point frames must lie in [0, 1] and are scaled by 255 and rounded.

OpenCV is imported only when a video file is read or written, so the rest of
:mod:`jbr.mixing` works on NumPy arrays without it (``pip install jbr[video]`` adds it).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .._util import require_cv2
from .._video import FrameSource, open_frames, to_gray

__all__ = ["read_video", "write_video", "FrameSource", "open_frames", "to_gray"]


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
    with open_frames(os.fspath(path), max_frames=max_frames, arg="path") as src:
        return np.stack(list(src)), src.file_fps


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
    cv2 = require_cv2("jbr.mixing.write_video")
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
