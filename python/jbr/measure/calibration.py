"""Pressure-transducer calibration: volts -> Pa absolute (thesis 2.5, 4.1.1).

The rig's transducers are absolute, 0-100 psia over 0.5-5.0 V, linear; each is
calibrated against a reference gauge at a few static pressures. :func:`fit_transducer`
fits the line ``p = slope * V + offset`` by least squares and refuses a set that is
out of range or not linear; :meth:`TransducerCalibration.apply` and
:func:`apply_calibration` convert recorded volts, refusing volts outside the span the
line was fitted on (plus a margin).

The linearity test
------------------
With ``r`` the reference gauge's resolution (Pa, ``resolution=``):

1. *Scatter*: the RMS residual of the line must not exceed ``r``. A quantised reading
   alone gives ``r / sqrt(12) ~ 0.29 r``; an RMS above ``r`` means errors of a whole
   gauge division or more on average: a curved, hysteretic or mis-recorded set.
2. *Curvature* (4 points or more): a quadratic ``p = a + b u + c u^2`` (``u`` = volts
   minus their mean) is fitted; the set is refused when ``c`` is significant, a
   two-sided t-test with ``n - 3`` degrees of freedom at level ``alpha`` (0.001),
   **and** it matters: its sagitta ``|c| (V_max - V_min)^2 / 4`` (the gap between
   the parabola and its chord at mid-span) exceeds ``r``. Curvature smaller than one
   gauge division is accepted even when significant.

In both tests the scatter is never taken below ``r / sqrt(12)`` (the gauge's
quantisation), which also keeps the reported standard errors honest for very few or
exact points.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util import as_1d
from ..params import PSI

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = [
    "TransducerCalibration",
    "fit_transducer",
    "apply_calibration",
    "SENSOR_VOLTS",
    "SENSOR_PRESSURES",
    "DEFAULT_RESOLUTION",
]

#: The thesis transducers' output span, V.
SENSOR_VOLTS: tuple[float, float] = (0.5, 5.0)
#: ... over this pressure span, Pa absolute (0-100 psia).
SENSOR_PRESSURES: tuple[float, float] = (0.0, 100.0 * PSI)
#: Default reference-gauge resolution, Pa (0.1 psi, a digital test gauge).
DEFAULT_RESOLUTION: float = 0.1 * PSI
#: Default margin of :meth:`TransducerCalibration.apply`: this fraction of the
#: calibrated volt span on either side.
DEFAULT_MARGIN_FRACTION: float = 0.1


def _vec(name: str, x: Any) -> np.ndarray:
    a = as_1d(x, name)
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{i}]={float(a[i])!r}: must be finite")
    return a


def _pos(name: str, x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={x!r}: must be a real number") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}={x!r}: must be finite and > 0")
    return v


@dataclass(frozen=True, repr=False)
class TransducerCalibration:
    """A fitted linear transducer calibration ``p = slope * V + offset``.

    Made by :func:`fit_transducer`; all pressures Pa absolute, volts V.

    Attributes
    ----------
    slope : float
        Pa/V.
    offset : float
        Pa (the pressure at 0 V).
    slope_se, offset_se : float
        Standard errors of slope (Pa/V) and offset (Pa).
    cov_offset_slope : float
        Covariance of offset and slope, Pa^2/V.
    residual_rms : float
        RMS of the residuals ``p_ref - (slope V + offset)``, Pa.
    max_residual : float
        Largest absolute residual, Pa.
    sigma : float
        The scatter used for the uncertainties: ``max(sqrt(SSR / (n - 2)),
        resolution / sqrt(12))``, Pa.
    n_points : int
        Number of calibration points.
    volt_range : (float, float)
        Lowest and highest calibration volts, V: the span :meth:`apply` trusts.
    pressure_range : (float, float)
        Lowest and highest reference pressures, Pa absolute.
    resolution : float
        Reference-gauge resolution assumed by the fit, Pa.
    curvature : float
        Quadratic coefficient of the linearity test, Pa/V^2 (NaN below 4 points).
    curvature_p : float
        Its two-sided p-value (NaN below 4 points).
    name : str
        A label (e.g. ``"lower"``).
    """

    slope: float
    offset: float
    slope_se: float
    offset_se: float
    cov_offset_slope: float
    residual_rms: float
    max_residual: float
    sigma: float
    n_points: int
    volt_range: tuple[float, float]
    pressure_range: tuple[float, float]
    resolution: float
    curvature: float = math.nan
    curvature_p: float = math.nan
    name: str = ""

    def __post_init__(self) -> None:
        for key in (
            "slope",
            "offset",
            "slope_se",
            "offset_se",
            "cov_offset_slope",
            "residual_rms",
            "max_residual",
            "sigma",
            "resolution",
        ):
            v = getattr(self, key)
            if (
                not isinstance(v, (int, float))
                or isinstance(v, bool)
                or not math.isfinite(v)
            ):
                raise ValueError(f"{key}={v!r}: must be a finite real number")
            object.__setattr__(self, key, float(v))
        if self.slope <= 0:
            raise ValueError(f"slope={self.slope!r}: must be > 0 Pa/V")
        lo, hi = (float(v) for v in self.volt_range)
        if not lo < hi:
            raise ValueError(
                f"volt_range={self.volt_range!r}: must be (low, high), low < high"
            )
        object.__setattr__(self, "volt_range", (lo, hi))
        object.__setattr__(
            self, "pressure_range", tuple(float(v) for v in self.pressure_range)
        )
        object.__setattr__(self, "n_points", int(self.n_points))
        object.__setattr__(self, "curvature", float(self.curvature))
        object.__setattr__(self, "curvature_p", float(self.curvature_p))

    # ------------------------------------------------------------- conversion
    @property
    def volt_span(self) -> float:
        """``volt_range[1] - volt_range[0]``, V."""
        return self.volt_range[1] - self.volt_range[0]

    def allowed_volts(self, margin: float | None = None) -> tuple[float, float]:
        """The volts :meth:`apply` accepts, V: the calibrated span widened by ``margin``
        (default 10 % of the span) on each side."""
        m = (
            DEFAULT_MARGIN_FRACTION * self.volt_span
            if margin is None
            else float(margin)
        )
        if not (math.isfinite(m) and m >= 0):
            raise ValueError(f"margin={margin!r}: must be finite and >= 0 V")
        return self.volt_range[0] - m, self.volt_range[1] + m

    def apply(
        self, volts: Any, *, margin: float | None = None, check: bool = True
    ) -> Any:
        """Convert volts to Pa absolute.

        Parameters
        ----------
        volts : float or array_like
            Transducer output, V.
        margin : float, optional
            How far beyond the calibrated :attr:`volt_range` a reading may lie, V
            (default: 10 % of the calibrated span).
        check : bool
            If False, convert any finite volts (extrapolate) without the range check.

        Returns
        -------
        float or numpy.ndarray
            Pressure, Pa absolute (same shape as ``volts``).

        Raises
        ------
        ValueError
            A non-finite reading, or one outside the calibrated span by more than
            ``margin``, naming its index and value.
        """
        v = np.asarray(volts, dtype=np.float64)
        flat = v.reshape(-1)
        bad = ~np.isfinite(flat)
        label = f"{self.name}: " if self.name else ""
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{label}volts[{i}]={float(flat[i])!r}: must be finite")
        if check:
            lo, hi = self.allowed_volts(margin)
            out = (flat < lo) | (flat > hi)
            if out.any():
                i = int(np.flatnonzero(out)[0])
                raise ValueError(
                    f"{label}volts[{i}]={float(flat[i])!r} V: outside the calibrated "
                    "span "
                    f"{self.volt_range[0]:.4g}..{self.volt_range[1]:.4g} V widened by "
                    f"the margin to {lo:.4g}..{hi:.4g} V ({int(out.sum())} reading(s) "
                    "out); recalibrate over a wider range or pass a larger margin"
                )
        p = self.slope * v + self.offset
        return float(p) if p.ndim == 0 else p

    def line_uncertainty(self, volts: Any) -> Any:
        """Standard error of the calibration line at ``volts``, Pa.

        This part is common to all readings converted with this calibration (a
        systematic error of one run).
        """
        v = np.asarray(volts, dtype=np.float64)
        var = (
            self.offset_se**2 + 2 * v * self.cov_offset_slope + v**2 * self.slope_se**2
        )
        u = np.sqrt(np.maximum(var, 0.0))
        return float(u) if u.ndim == 0 else u

    def uncertainty(self, volts: Any) -> Any:
        """Standard uncertainty of one converted reading at ``volts``, Pa.

        ``sqrt(line_uncertainty(V)^2 + sigma^2)``: the line's standard error plus the
        scatter of a single reading about it.
        """
        u = np.sqrt(np.asarray(self.line_uncertainty(volts)) ** 2 + self.sigma**2)
        return float(u) if u.ndim == 0 else u

    # ---------------------------------------------------------- persistence
    def to_dict(self) -> dict[str, Any]:
        """Field name -> value (JSON-serialisable)."""
        d = asdict(self)
        d["volt_range"] = list(self.volt_range)
        d["pressure_range"] = list(self.pressure_range)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TransducerCalibration:
        """Inverse of :meth:`to_dict`; unknown or missing keys are an error."""
        names = list(cls.__dataclass_fields__)
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(
                f"unknown TransducerCalibration field(s) {unknown}; "
                f"known fields: {', '.join(names)}"
            )
        try:
            return cls(**dict(d))
        except TypeError as exc:
            raise ValueError(f"TransducerCalibration: {exc}") from None

    def __repr__(self) -> str:
        label = f"{self.name!r}: " if self.name else ""
        (v0, v1), (p0, p1) = self.volt_range, self.pressure_range
        return (
            f"TransducerCalibration({label}p = {self.slope:.6g} Pa/V * V "
            f"{'+' if self.offset >= 0 else '-'} {abs(self.offset):.6g} Pa; "
            f"slope ± {self.slope_se:.3g} Pa/V, offset ± {self.offset_se:.3g} Pa; "
            f"{self.n_points} points over {v0:.4g}..{v1:.4g} V "
            f"({p0 / 1e3:.4g}..{p1 / 1e3:.4g} kPa "
            f"abs); residual RMS {self.residual_rms:.3g} Pa "
            f"({self.residual_rms / PSI:.3g} psi), max {self.max_residual:.3g} Pa)"
        )


def fit_transducer(
    volts: Any,
    reference_pressures: Any,
    *,
    resolution: float = DEFAULT_RESOLUTION,
    alpha: float = 0.001,
    sensor_volts: tuple[float, float] = SENSOR_VOLTS,
    sensor_pressures: tuple[float, float] = SENSOR_PRESSURES,
    volt_margin: float = 0.25,
    check_nominal: bool = True,
    nominal_tolerance: float = 0.1,
    name: str = "",
) -> TransducerCalibration:
    """Fit a linear transducer calibration ``p = slope * V + offset``.

    Parameters
    ----------
    volts : array_like, shape (n,)
        Transducer output at each calibration point, V.
    reference_pressures : array_like, shape (n,)
        Reference-gauge pressures at those points, Pa **absolute** (add the
        atmospheric pressure to a gauge reading).
    resolution : float
        Resolution of the reference gauge, Pa (default 0.1 psi = 689 Pa). Sets the
        linearity test (module docstring) and the floor ``resolution / sqrt(12)`` of
        the scatter.
    alpha : float
        Significance level of the curvature test (0 < alpha < 1); a linear set is
        refused by chance with a probability below ``alpha``.
    sensor_volts, sensor_pressures : (float, float)
        The sensor's nominal output span (V) and pressure span (Pa absolute); the
        thesis' 0.5-5.0 V over 0-100 psia by default.
    volt_margin : float
        How far calibration volts may lie outside ``sensor_volts``, V.
    check_nominal : bool
        Also require the fitted line to agree with the nominal one (slope within
        ``nominal_tolerance`` relative, pressure at the lower nominal volts within
        ``nominal_tolerance`` of the full-scale pressure). This catches reference
        pressures in the wrong unit or gauge instead of absolute.
    nominal_tolerance : float
        See ``check_nominal`` (default 0.1).
    name : str
        A label for the calibration (e.g. ``"lower"``).

    Returns
    -------
    TransducerCalibration

    Raises
    ------
    ValueError
        Fewer than 3 points, mismatched lengths, non-finite values, (nearly)
        constant volts, volts outside the sensor span by more than ``volt_margin``,
        pressures outside ``sensor_pressures``, a line far from the nominal one, or
        a set that fails the linearity test.
    """
    v = _vec("volts", volts)
    p = _vec("reference_pressures", reference_pressures)
    res = _pos("resolution", resolution)
    if not (0.0 < float(alpha) < 1.0):
        raise ValueError(f"alpha={alpha!r}: must be in (0, 1)")
    span_v = tuple(float(x) for x in sensor_volts)
    span_p = tuple(float(x) for x in sensor_pressures)
    _check_points(v, p, span_v, span_p, float(volt_margin))
    fit = _line(v, p, res)
    if check_nominal:
        _check_nominal(fit.slope, fit.offset, span_v, span_p, nominal_tolerance)
    if fit.rms > res:
        i = fit.i_max
        raise ValueError(
            f"residual RMS {fit.rms:.4g} Pa exceeds the reference-gauge resolution "
            f"{res:.4g} Pa (allowed <= resolution): not a linear set. Worst point "
            f"{i}: {v[i]:g} V, {p[i]:g} Pa, residual {fit.resid[i]:+.4g} Pa. "
            "Check the readings, or pass the gauge's real resolution="
        )
    curv, curv_p = _curvature(v, p, res, alpha)
    return TransducerCalibration(
        slope=fit.slope,
        offset=fit.offset,
        slope_se=math.sqrt(fit.var_slope),
        offset_se=math.sqrt(fit.var_offset),
        cov_offset_slope=fit.cov_offset_slope,
        residual_rms=fit.rms,
        max_residual=float(abs(fit.resid[fit.i_max])),
        sigma=fit.sigma,
        n_points=v.size,
        volt_range=(float(v.min()), float(v.max())),
        pressure_range=(float(p.min()), float(p.max())),
        resolution=res,
        curvature=curv,
        curvature_p=curv_p,
        name=str(name),
    )


def _check_points(v: np.ndarray, p: np.ndarray, sensor_volts: tuple[float, ...],
                  sensor_pressures: tuple[float, ...], vm: float) -> None:
    """The calibration points: as many volts as pressures, at least 3, volts spread
    and inside the sensor's span (with the margin), pressures inside its range."""
    if v.size != p.size:
        raise ValueError(
            f"reference_pressures: length {p.size} does not match volts "
            f"(length {v.size})"
        )
    n = v.size
    if n < 3:
        raise ValueError(
            f"volts: {n} calibration point(s); need at least 3 (a line "
            "and its residual)"
        )
    v0, v1 = sensor_volts
    p0, p1 = sensor_pressures
    if not (v0 < v1 and p0 < p1):
        raise ValueError(
            f"sensor_volts={sensor_volts!r}, sensor_pressures="
            f"{sensor_pressures!r}: must be increasing pairs (low, high)"
        )
    span = float(v.max() - v.min())
    if span < 0.01:
        raise ValueError(
            f"volts: span {span:.3g} V over {n} points (from "
            f"{v.min():.6g} V): the volts are (nearly) constant; allowed "
            ">= 0.01 V. Spread the reference pressures over the working range"
        )
    lo, hi = v0 - vm, v1 + vm
    out = (v < lo) | (v > hi)
    if out.any():
        i = int(np.flatnonzero(out)[0])
        raise ValueError(
            f"volts[{i}]={float(v[i])!r} V: outside the sensor's {v0:g}-{v1:g} V "
            f"span by more than the margin {vm:g} V (allowed {lo:g}..{hi:g} "
            "V): a wiring fault, a saturated sensor or the wrong channel?"
        )
    tol = 1e-9 * (p1 - p0)
    out = (p < p0 - tol) | (p > p1 + tol)
    if out.any():
        i = int(np.flatnonzero(out)[0])
        hint = (
            " A gauge pressure with vacuum? Give absolute Pa"
            if p[i] < p0
            else " Give Pa absolute"
        )
        raise ValueError(
            f"reference_pressures[{i}]={float(p[i])!r} Pa: outside the sensor's "
            f"range {p0:g}..{p1:g} Pa absolute ({p0 / PSI:g}-{p1 / PSI:g} "
            f"psia).{hint}"
        )
    if float(p.max() - p.min()) <= 0.0:
        raise ValueError(
            f"reference_pressures: all {n} points are {float(p[0])!r} Pa; they "
            "must vary to fit a slope"
        )


@dataclass(frozen=True)
class _Line:
    """A least-squares line p = slope V + offset with its (co)variances."""

    slope: float
    offset: float
    var_slope: float
    var_offset: float
    cov_offset_slope: float
    resid: np.ndarray
    rms: float
    sigma: float
    i_max: int


def _line(v: np.ndarray, p: np.ndarray, res: float) -> _Line:
    """Linear fit on centred volts (stable), then back to slope and offset; the scatter
    is floored at the gauge's quantisation, resolution / sqrt(12)."""
    n = v.size
    vbar = float(v.mean())
    u = v - vbar
    suu = float(u @ u)
    b = float(u @ (p - p.mean())) / suu
    a = float(p.mean())  # pressure at vbar
    resid = p - (a + b * u)
    ssr = float(resid @ resid)
    sigma = max(math.sqrt(ssr / (n - 2)), res / math.sqrt(12.0))
    var_a, var_b = sigma**2 / n, sigma**2 / suu
    return _Line(slope=b, offset=a - b * vbar, var_slope=var_b,
                 var_offset=var_a + vbar**2 * var_b, cov_offset_slope=-vbar * var_b,
                 resid=resid, rms=math.sqrt(ssr / n), sigma=sigma,
                 i_max=int(np.argmax(np.abs(resid))))


def _check_nominal(slope: float, offset: float, sensor_volts: tuple[float, ...],
                   sensor_pressures: tuple[float, ...], nominal_tolerance: float) -> None:
    """The fitted line agrees with the sensor's nominal one (catches psi/kPa/bar and
    gauge-for-absolute mistakes)."""
    v0, v1 = sensor_volts
    p0, p1 = sensor_pressures
    nom = (p1 - p0) / (v1 - v0)
    p_at_v0 = offset + slope * v0
    ptol = nominal_tolerance * (p1 - p0)
    if abs(slope / nom - 1.0) > nominal_tolerance:
        raise ValueError(
            f"slope={slope:.6g} Pa/V: the nominal sensor gives {nom:.6g} Pa/V "
            f"({p1 - p0:g} Pa over {v1 - v0:g} V); allowed within "
            f"{nominal_tolerance:.0%}. Are the reference pressures in psi, kPa or "
            "bar? Give Pa absolute (or pass check_nominal=False / sensor_pressures "
            "for another sensor)"
        )
    if abs(p_at_v0 - p0) > ptol:
        raise ValueError(
            f"offset={offset:.6g} Pa: the line gives {p_at_v0:.6g} Pa at {v0:g} V "
            f"where the sensor reads {p0:g} Pa absolute; allowed within "
            f"±{ptol:.6g} Pa. Are the reference pressures gauge? Add the "
            "atmospheric pressure (or pass check_nominal=False)"
        )


def _curvature(v: np.ndarray, p: np.ndarray, res: float, alpha: float
               ) -> tuple[float, float]:
    """The quadratic term and its p-value (with 4 or more points; NaN below); a
    significant curvature whose sagitta exceeds the gauge resolution is refused."""
    from scipy import stats

    n = v.size
    if n < 4:
        return math.nan, math.nan
    u = v - float(v.mean())
    span = float(v.max() - v.min())
    X = np.column_stack([np.ones(n), u, u**2])
    coef, *_ = np.linalg.lstsq(X, p, rcond=None)
    r3 = p - X @ coef
    s3 = max(math.sqrt(float(r3 @ r3) / (n - 3)), res / math.sqrt(12.0))
    cov3 = s3**2 * np.linalg.inv(X.T @ X)
    curv = float(coef[2])
    tstat = curv / math.sqrt(float(cov3[2, 2]))
    curv_p = float(2.0 * stats.t.sf(abs(tstat), n - 3))
    sagitta = abs(curv) * span**2 / 4.0
    if curv_p < alpha and sagitta > res:
        raise ValueError(
            f"curvature {curv:.4g} Pa/V^2 is significant (p = {curv_p:.2g} < "
            f"alpha = {alpha:g}) and its sagitta {sagitta:.4g} Pa over "
            f"{v.min():.4g}..{v.max():.4g} V exceeds the gauge resolution "
            f"{res:.4g} Pa (allowed <= resolution): not a linear set "
            "(a saturating sensor or a pressure out of its range?)"
        )
    return curv, curv_p


def _default_name(col: str) -> str:
    return "p_" + col[2:] if col.startswith("v_") else "p_" + col


def apply_calibration(
    daq: str | os.PathLike[str] | pd.DataFrame,
    calibrations: Mapping[str, TransducerCalibration],
    *,
    time_column: str = "t",
    rename: Mapping[str, str] | None = None,
    margin: float | None = None,
    out: str | os.PathLike[str] | None = None,
) -> pd.DataFrame:
    """Convert the voltage columns of a DAQ recording to pressures, Pa absolute.

    Parameters
    ----------
    daq : path-like or pandas.DataFrame
        A CSV with a header (``#`` lines are comments), e.g. ``t, v_lower, v_upper``
        in s and V, or the same as a DataFrame.
    calibrations : mapping
        Column name -> :class:`TransducerCalibration`, e.g.
        ``{"v_lower": cal_lower, "v_upper": cal_upper}``.
    time_column : str
        The time column (s), required and kept as is.
    rename : mapping, optional
        Output name per converted column; by default ``v_<x>`` -> ``p_<x>`` (and any
        other ``<col>`` -> ``p_<col>``).
    margin : float, optional
        Passed to :meth:`TransducerCalibration.apply`, V.
    out : path-like, optional
        Also write the result there as CSV.

    Returns
    -------
    pandas.DataFrame
        The time column, the converted pressures (Pa absolute) in place of the
        volts, and any other columns unchanged.

    Raises
    ------
    FileNotFoundError
        ``daq`` is a path that does not exist.
    ValueError
        Missing time or voltage columns, a mapping value that is not a
        :class:`TransducerCalibration`, non-numeric or NaN voltages, or volts
        outside a calibrated span by more than the margin (naming column, row and
        time).
    """
    import pandas as pd

    if isinstance(daq, pd.DataFrame):
        df, src = daq.copy(), "daq"
    else:
        path = Path(daq)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such DAQ file")
        src = str(path)
        try:
            df = pd.read_csv(path, comment="#", skipinitialspace=True)
        except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise ValueError(f"{src}: not a readable CSV ({exc})") from None
        df.columns = [str(c).strip() for c in df.columns]
    if not isinstance(calibrations, Mapping) or not calibrations:
        raise ValueError(
            f"calibrations={calibrations!r}: must be a non-empty mapping "
            "column -> TransducerCalibration"
        )
    cols = list(df.columns)
    if time_column not in cols:
        raise ValueError(f"{src}: missing time column {time_column!r}; columns: {cols}")
    rename = dict(rename or {})
    unknown = sorted(set(rename) - set(calibrations))
    if unknown:
        raise ValueError(
            f"rename: key(s) {unknown} are not calibrated columns "
            f"{sorted(calibrations)}"
        )
    for col, cal in calibrations.items():
        if not isinstance(cal, TransducerCalibration):
            raise ValueError(
                f"calibrations[{col!r}]={cal!r}: must be a "
                "TransducerCalibration (from fit_transducer)"
            )
        if col not in cols:
            raise ValueError(f"{src}: missing voltage column {col!r}; columns: {cols}")
    names = {col: rename.get(col, _default_name(col)) for col in calibrations}
    kept = [c for c in cols if c not in calibrations]
    clash = sorted(set(names.values()) & set(kept)) + sorted(
        {n for n in names.values() if list(names.values()).count(n) > 1}
    )
    if clash:
        raise ValueError(
            f"output column(s) {clash} clash with existing or other "
            "output columns; pass rename="
        )
    line0 = 2  # header is line 1 (comment lines aside)
    for col, cal in calibrations.items():
        raw = df[col]
        vals = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
        bad = ~np.isfinite(vals)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"{src}: {col} row {i} (data line {i + line0}) = "
                f"{raw.iloc[i]!r}: voltages must be finite numbers"
            )
        try:
            p = cal.apply(vals, margin=margin)
        except ValueError as exc:
            lo, hi = cal.allowed_volts(margin)
            i = int(np.flatnonzero((vals < lo) | (vals > hi))[0])
            t_i = df[time_column].iloc[i]
            raise ValueError(
                f"{src}: column {col!r}, row {i} (t={t_i}): {exc}"
            ) from None
        df[col] = p
    df = df.rename(columns=names)
    if out is not None:
        df.to_csv(out, index=False)
    return df
