"""Helpers shared by several modules, under public names (a module never imports
another module's private name): 1-D array checks and the one rule for showing a
progress bar."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

__all__ = ["as_1d", "show_progress", "progress_bar", "require_cv2"]


def as_1d(x: Any, name: str, *, finite: bool = False) -> np.ndarray:
    """``x`` as a 1-D float64 array; ValueError naming ``name`` when it is not one (and,
    with ``finite``, when an entry is NaN or infinite)."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a 1-D array of real numbers ({exc})") from None
    if a.ndim != 1:
        raise ValueError(f"{name}: must be a 1-D array, got shape {a.shape}")
    if finite:
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] = {a[bad[0]]}; allowed: finite values")
    return a


def require_cv2(what: str) -> Any:
    """Import OpenCV (the one loader of jbr's video code), or raise an ImportError that
    says ``what`` needs it and how to install it."""
    try:
        import cv2
    except ImportError as exc:
        raise ImportError(
            f"{what} needs OpenCV, which is not installed: pip install jbr[video] "
            f"(or pip install opencv-python-headless) ({exc})"
        ) from exc
    return cv2


def show_progress(progress: bool | None, long: bool = True) -> bool:
    """The progress-bar rule of every long job: an explicit ``progress`` wins;
    otherwise a bar is shown when stderr is a terminal and the job is ``long`` (the
    caller's estimate: more than a couple of seconds, several starts, many frames)."""
    if progress is not None:
        return bool(progress)
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):
        tty = False
    return tty and bool(long)


def progress_bar(total: int | None, desc: str, unit: str, progress: bool | None,
                 long: bool = True) -> Any:
    """A tqdm bar on stderr following :func:`show_progress` (disabled otherwise)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr,
                disable=not show_progress(progress, long))
