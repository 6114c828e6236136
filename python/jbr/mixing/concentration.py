"""Sand pixels, cell concentrations and the concentration variance of thesis 1.2.

The vessel region is divided into cells; the concentration of cell i is the fraction
of its pixels that are white sand, c_i = (white pixels) / (pixels in the cell), and the
mixing measure is the sample variance across the n cells (thesis 1.2, after Liu et al.
2015)::

    variance = 1/(n - 1) * sum_i (c_i - c_avg)**2,    c_avg = 1/n * sum_i c_i

with its coefficient of variation CV = sqrt(variance) / c_avg. The *lateral* version
(thesis Figure 5-8) takes the variance over the column averages of the field (one value
per column of cells), the *vertical* version (Figure 5-9) over the row averages. A cell
is one pixel by default (the thesis' choice for fine sand) or an n x n block.

Everything here is NumPy; OpenCV is not needed.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "ConcentrationStats",
    "histogram",
    "otsu_threshold",
    "resolve_threshold",
    "classify",
    "cell_concentration",
    "concentration_stats",
]


# --------------------------------------------------------------------------- Otsu


def otsu_threshold(gray: Any = None, *, hist: Any = None) -> int:
    """Otsu's (1979) threshold of a gray image or of a 256-bin histogram.

    Pixels with gray level **greater than** the returned value are sand (white). The
    threshold maximises the between-class variance of the two classes; when a range of
    levels ties (e.g. a histogram with only the levels 0 and 255), the middle of the
    range is returned (127 for 0/255).

    Parameters
    ----------
    gray : array_like of uint8, optional
        Gray levels 0-255 (any shape).
    hist : array_like, shape (256,), optional
        Counts per gray level, instead of ``gray``.

    Returns
    -------
    int
        The threshold t in 0-254: sand is ``gray > t``.

    Raises
    ------
    ValueError
        If there are fewer than two distinct gray levels (no threshold separates them).
    """
    if (gray is None) == (hist is None):
        raise ValueError("otsu_threshold: pass exactly one of gray= or hist=")
    if hist is None:
        g = np.asarray(gray)
        if g.dtype != np.uint8:
            raise ValueError(f"gray has dtype {g.dtype}; allowed: uint8")
        h = histogram(g).astype(np.float64)
    else:
        h = np.asarray(hist, dtype=np.float64)
        if h.shape != (256,) or np.any(h < 0) or not np.all(np.isfinite(h)):
            raise ValueError(f"hist has shape {h.shape}; allowed: 256 non-negative counts")
    levels = np.arange(256, dtype=np.float64)
    w0 = np.cumsum(h)  # pixels with level <= t
    m0 = np.cumsum(h * levels)
    total, mtot = w0[-1], m0[-1]
    w1 = total - w0
    valid = (w0 > 0) & (w1 > 0)
    if not np.any(valid):
        present = np.flatnonzero(h)
        lv = int(present[0]) if present.size else None
        raise ValueError(
            f"cannot choose an Otsu threshold: all pixels have the single gray level {lv}; "
            "allowed: at least two gray levels (or pass a numeric threshold)"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        sb = np.where(valid, (mtot * w0 - total * m0) ** 2 / (w0 * w1), -1.0)
    best = sb.max()
    top = sb >= best * (1.0 - 1e-12)
    first = int(np.argmax(top))
    last = first
    while last + 1 < 256 and top[last + 1]:
        last += 1
    return (first + last) // 2


def histogram(gray: np.ndarray) -> np.ndarray:
    """Exact 256-bin histogram (int64 counts) of a ``uint8`` array of any shape.

    Uses OpenCV's ``calcHist`` (in blocks of 2**24 pixels, where its float32 counts
    are exact) when OpenCV is already imported, else a NumPy route that counts pixel
    pairs; both are several times faster than ``np.bincount`` on large frames.
    """
    flat = np.ascontiguousarray(gray).reshape(-1)
    if flat.dtype != np.uint8:
        raise ValueError(f"gray has dtype {flat.dtype}; allowed: uint8")
    h = np.zeros(256, np.int64)
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        step = 1 << 24
        for i in range(0, flat.size, step):
            part = flat[i: i + step].reshape(1, -1)
            h += cv2.calcHist([part], [0], None, [256], [0, 256]).ravel().astype(np.int64)
        return h
    n2 = flat.size // 2
    if n2:  # two pixels as one uint16: half the elements, then fold the 256 x 256 table
        h2 = np.bincount(flat[: 2 * n2].view(np.uint16), minlength=65536).reshape(256, 256)
        h += h2.sum(axis=0) + h2.sum(axis=1)
    if flat.size % 2:
        h[flat[-1]] += 1
    return h


def resolve_threshold(threshold: Any, hist: np.ndarray | None = None) -> int | float:
    """Check a ``threshold=`` argument; for ``"otsu"`` compute it from ``hist``."""
    if isinstance(threshold, str):
        if threshold.lower() != "otsu":
            raise ValueError(f"threshold={threshold!r}; allowed: 'otsu' or a gray level "
                             "0 <= t < 255 (sand is gray > t)")
        if hist is None:
            raise ValueError("threshold='otsu' needs the gray-level histogram")
        return otsu_threshold(hist=hist)
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.number)):
        raise ValueError(f"threshold={threshold!r}; allowed: 'otsu' or a gray level "
                         "0 <= t < 255 (sand is gray > t)")
    t = float(threshold)
    if not (0.0 <= t < 255.0):
        raise ValueError(f"threshold={threshold!r}; allowed: 'otsu' or a gray level "
                         "0 <= t < 255 (sand is gray > t)")
    return threshold


def classify(gray: Any, threshold: Any = "otsu") -> np.ndarray:
    """Class each pixel as sand (True, white) or background (False, black).

    Parameters
    ----------
    gray : array_like of uint8
        Gray frames, any shape (e.g. (H, W) or (T, H, W)).
    threshold : "otsu" or float
        ``"otsu"``: Otsu's threshold of the histogram of all of ``gray``; a number t in
        [0, 255): sand is ``gray > t``.

    Returns
    -------
    ndarray of bool, same shape as ``gray``
    """
    g = np.asarray(gray)
    if g.dtype != np.uint8:
        raise ValueError(f"gray has dtype {g.dtype}; allowed: uint8 (see jbr.mixing.to_gray)")
    hist = histogram(g) if isinstance(threshold, str) else None
    t = resolve_threshold(threshold, hist)
    return g > t


# ---------------------------------------------------------------- cells and statistics


def check_cell(cell: Any, shape: tuple[int, int]) -> int:
    if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)) or cell < 1:
        raise ValueError(f"cell={cell!r}; allowed: a positive integer (cell side, pixels)")
    h, w = shape
    if h // cell < 2 or w // cell < 2:
        raise ValueError(
            f"cell={cell} leaves fewer than 2 x 2 cells in the {w} x {h} px vessel region; "
            f"allowed: cell <= {max(1, min(h, w) // 2)}"
        )
    return int(cell)


def cell_counts(binary: np.ndarray, cell: int) -> np.ndarray:
    """White-pixel count per ``cell`` x ``cell`` block over the last two axes.

    Rows and columns that do not fill a whole cell (at the bottom and right edges) are
    dropped. For ``cell == 1`` the (boolean) input is returned unchanged.
    """
    if cell == 1:
        return binary
    *lead, h, w = binary.shape
    r, c = h // cell, w // cell
    b = binary[..., : r * cell, : c * cell].reshape(*lead, r, cell, c, cell)
    return b.sum(axis=(-3, -1), dtype=np.int32)


def cell_concentration(binary: Any, cell: int = 1) -> np.ndarray:
    """Concentration (sand fraction, 0-1) of each cell of a classified frame.

    Parameters
    ----------
    binary : array_like of bool, shape (..., H, W)
        Sand pixels (True).
    cell : int
        Cell side in pixels; the frame is cut into ``H // cell`` x ``W // cell`` blocks
        (edge rows/columns that do not fill a cell are dropped).

    Returns
    -------
    ndarray of float64, shape (..., H // cell, W // cell)
    """
    b = np.asarray(binary, dtype=bool)
    if b.ndim < 2:
        raise ValueError(f"binary has shape {b.shape}; allowed: (..., H, W)")
    cell = check_cell(cell, b.shape[-2:])
    return cell_counts(b, cell).astype(np.float64) / float(cell * cell)


@dataclass(frozen=True)
class ConcentrationStats:
    """Concentration variance and CV of one field, or of each field of a series.

    Every value is a float for one field or an array (one value per frame) for a
    series. Concentrations are sand fractions (dimensionless, 0-1); variances use the
    n - 1 denominator of thesis 1.2; a CV is NaN where the mean is zero (no sand).

    Attributes
    ----------
    n_rows, n_cols : int
        Cells per column and per row of the field.
    mean : float or ndarray
        Mean concentration c_avg over all cells (= the sand fraction).
    variance, cv : float or ndarray
        Over all n_rows * n_cols cells (thesis 1.2).
    variance_lateral, cv_lateral : float or ndarray
        Over the n_cols column averages (thesis Figure 5-8).
    variance_vertical, cv_vertical : float or ndarray
        Over the n_rows row averages (thesis Figure 5-9).
    """

    n_rows: int
    n_cols: int
    mean: Any
    variance: Any
    cv: Any
    variance_lateral: Any
    cv_lateral: Any
    variance_vertical: Any
    cv_vertical: Any

    _VALUES = ("mean", "variance", "cv", "variance_lateral", "cv_lateral",
               "variance_vertical", "cv_vertical")

    def __repr__(self) -> str:
        if np.ndim(self.mean) == 0:
            vals = ", ".join(f"{k}={float(getattr(self, k)):.6g}" for k in self._VALUES)
            return f"ConcentrationStats({self.n_rows} x {self.n_cols} cells, {vals})"
        n = np.size(self.mean)
        return (f"ConcentrationStats({n} frames of {self.n_rows} x {self.n_cols} cells, "
                f"mean CV {np.nanmean(self.cv):.4g}, lateral {np.nanmean(self.cv_lateral):.4g}"
                f", vertical {np.nanmean(self.cv_vertical):.4g})")

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict."""
        return asdict(self)

    def to_pandas(self) -> Any:
        """A ``pandas.Series`` (one field) or ``DataFrame`` (a series, one row a frame)."""
        import pandas as pd

        data = {k: getattr(self, k) for k in self._VALUES}
        if np.ndim(self.mean) == 0:
            out = pd.Series({k: float(v) for k, v in data.items()}, name="concentration")
        else:
            out = pd.DataFrame({k: np.asarray(v) for k, v in data.items()})
        out.attrs.update(n_rows=self.n_rows, n_cols=self.n_cols, units="dimensionless")
        return out


def _cv(var: Any, mean: Any) -> Any:
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.sqrt(var) / mean
    return np.where(np.asarray(mean) > 0, out, np.nan) if np.ndim(out) else (
        float(out) if mean > 0 else float("nan"))


def concentration_stats(field: Any, cell: int = 1) -> ConcentrationStats:
    """Variance and CV of a concentration field (thesis 1.2, Figures 5-8 and 5-9).

    Parameters
    ----------
    field : array_like, shape (..., R, C)
        Cell concentrations (sand fractions, 0-1), e.g. a time-averaged frame; or a
        boolean classified frame, which is first cut into ``cell`` x ``cell`` cells.
        Leading axes (frames) give one value per field.
    cell : int
        Cell side in pixels, used only when ``field`` is boolean.

    Returns
    -------
    ConcentrationStats
        Floats for one field, arrays over the leading axes otherwise.

    Notes
    -----
    This is the floating-point route (two-pass :func:`numpy.var` with ``ddof=1``).
    :func:`jbr.mixing.analyse` computes the same quantities from integer pixel counts.
    """
    a = np.asarray(field)
    if a.dtype == np.bool_:
        a = cell_concentration(a, cell)
    elif not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"field has dtype {a.dtype}; allowed: float concentrations or bool")
    a = a.astype(np.float64, copy=False)
    if a.ndim < 2 or a.shape[-2] < 2 or a.shape[-1] < 2:
        raise ValueError(f"field has shape {a.shape}; allowed: (..., R, C) with R, C >= 2")
    if not np.all(np.isfinite(a)):
        raise ValueError("field contains NaN or infinite values; allowed: finite 0-1")
    r, c = a.shape[-2:]
    flat = a.reshape(*a.shape[:-2], r * c)
    mean = flat.mean(axis=-1)
    var = flat.var(axis=-1, ddof=1)
    cols = a.mean(axis=-2)  # one average per column -> lateral
    rows = a.mean(axis=-1)  # one average per row -> vertical
    var_l = cols.var(axis=-1, ddof=1)
    var_v = rows.var(axis=-1, ddof=1)
    out = [mean, var, _cv(var, mean), var_l, _cv(var_l, cols.mean(axis=-1)),
           var_v, _cv(var_v, rows.mean(axis=-1))]
    if a.ndim == 2:
        out = [float(x) for x in out]
    return ConcentrationStats(r, c, *out)


def stats_from_sums(n_rows: int, n_cols: int, scale: int, s1: Any, s2: Any,
                    s2_rows: Any, s2_cols: Any) -> ConcentrationStats:
    """Statistics of fields given only integer sums of their cell counts.

    A field's cells hold ``k_ij / scale`` with integer counts k. With s1 = sum k,
    s2 = sum k**2, and s2_rows / s2_cols the sums of squares of the row and column
    sums of k, every variance is (n * S2 - S1**2) / (n (n - 1)) / scale'**2 with an
    exact integer numerator, so results are exact up to the final rounding.
    """
    scalar = np.ndim(s1) == 0

    def var(n: int, sq: Any, sc: int) -> Any:
        if scalar:
            num = n * int(sq) - int(s1) * int(s1)  # Python ints: no overflow
            return num / (n * (n - 1)) / (sc * sc)
        num = n * np.asarray(sq, np.int64) - np.asarray(s1, np.int64) ** 2
        return num / float(n * (n - 1)) / float(sc) ** 2

    n = n_rows * n_cols
    mean = (int(s1) if scalar else np.asarray(s1, np.float64)) / (n * scale)
    v = var(n, s2, scale)
    v_l = var(n_cols, s2_cols, scale * n_rows)  # column averages: sum of n_rows cells
    v_v = var(n_rows, s2_rows, scale * n_cols)
    fields_ = [mean, v, _cv(v, mean), v_l, _cv(v_l, mean), v_v, _cv(v_v, mean)]
    if scalar:
        fields_ = [float(x) for x in fields_]
    return ConcentrationStats(n_rows, n_cols, *fields_)

