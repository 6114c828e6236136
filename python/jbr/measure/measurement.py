"""One recorded JBR run: piston displacement and chamber pressures over time.

A :class:`Measurement` holds what the rig recorded (thesis 4.1.4: the red-LED video
gives z(t); thesis 2.5, 4.1.1: two absolute transducers give the chamber pressures)
together with the operating point it was recorded at, as a :class:`jbr.Params`. Every
array is checked on construction, with plausibility tests that catch the usual unit
mistakes (z in mm, gauge pressures, t in ms, p_feed in psig).
"""

from __future__ import annotations

import json
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util import as_1d
from ..params import PSI, Params
from ._format import CHANNELS, OPERATING_POINT, write_measurement

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    import xarray as xr
    from matplotlib.figure import Figure

__all__ = ["Measurement", "OPERATING_POINT", "CHANNELS", "UNITS"]

#: Units of the channels (SI; pressures absolute).
UNITS: dict[str, str] = {
    "t": "s",
    "z": "m",
    "p_lower": "Pa (absolute)",
    "p_upper": "Pa (absolute)",
}

# Plausibility limits (documented in the class docstring).
_P_MIN_ABS = 0.5e5  # Pa: no chamber goes below 0.5 bar absolute
_Z_SPAN_FACTOR = 1.5  # z may span at most 1.5 strokes
_Z_ABS_LIMIT = 5.0  # m: the largest stroke Params allows
_P_FEED_MIN = 1000.0  # Pa gauge: below this p_feed is surely psig or bar


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _nan_runs(mask: np.ndarray) -> tuple[tuple[int, int], ...]:
    """Runs of True in ``mask`` as half-open index ranges ``(start, stop)``."""
    if not mask.any():
        return ()
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return tuple((int(a), int(b)) for a, b in zip(starts, stops, strict=True))


@dataclass(frozen=True, eq=False, init=False, repr=False)
class Measurement:
    """One recorded run: ``t``, ``z`` and optionally ``p_lower``, ``p_upper``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s. Finite and strictly increasing (need not be uniform).
    z : array_like, shape (n,)
        Piston displacement up from the bottom stop (MODEL.md §7), m. NaN marks a
        gap (e.g. a video frame where the LED was lost); gaps are reported in
        :attr:`gaps`. At least two samples must be finite.
    p_lower, p_upper : array_like, shape (n,), optional
        Lower / upper chamber pressure, Pa **absolute**. Finite (no gaps).
    params : jbr.Params, optional
        The operating point (and rig) of the run. Either this or the fields below.
    p_feed, frequency, m_load, duty : float, optional
        Operating-point fields (Pa gauge, Hz, kg, -). Without ``params`` the first
        three are required and ``duty`` defaults to 0.5; with ``params`` they
        override its fields.
    name : str
        A label (the file stem when read from disk).
    metadata : mapping, optional
        Free JSON-serialisable information (date, operator, source files, ...).

    Raises
    ------
    ValueError
        Naming the field, its value and what is allowed, for: wrong shapes or
        lengths, NaN or inf anywhere but as gaps in z, duplicate or decreasing
        times, non-physical pressures, and these unit plausibility checks:

        - ``z`` spans more than 1.5 × ``params.stroke`` (or any value beyond 5 m):
          z is probably in mm; z outside [-0.5, 1.5] × stroke: z is not measured
          from the bottom stop.
        - a pressure below 0.5 bar absolute: a gauge pressure (or kPa, psi, bar);
          a pressure above ``3 (p_atm + p_feed) + 1 bar``: a wrong unit or a wrong
          ``p_feed`` (a heavy load landing on the closed lower chamber can compress
          it to about twice the absolute supply, so the margin is wide).
        - a median sampling rate below twice the relay frequency: t is probably in
          ms.
        - ``p_feed`` below 1 kPa: p_feed is probably in psig (use ``jbr.psig``).

    Attributes
    ----------
    gaps : tuple of (int, int)
        Half-open index ranges ``[start, stop)`` of consecutive NaNs in z.

    Notes
    -----
    All arrays are read-only copies (float64). Use :meth:`to_pandas`,
    :meth:`to_xarray`, :meth:`plot`, :meth:`to_csv` (with a JSON sidecar, see
    :func:`jbr.read_measurement`).
    """

    t: np.ndarray
    z: np.ndarray
    p_lower: np.ndarray | None
    p_upper: np.ndarray | None
    params: Params
    name: str
    metadata: Mapping[str, Any]
    gaps: tuple[tuple[int, int], ...] = field(init=False)

    def __init__(
        self,
        t: Any,
        z: Any,
        p_lower: Any = None,
        p_upper: Any = None,
        *,
        params: Params | None = None,
        p_feed: float | None = None,
        frequency: float | None = None,
        m_load: float | None = None,
        duty: float | None = None,
        name: str = "",
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        params = _operating_point(
            params, p_feed=p_feed, frequency=frequency, m_load=m_load, duty=duty
        )
        if not isinstance(name, str):
            raise ValueError(f"name={name!r}: must be a str")
        meta = {} if metadata is None else metadata
        if not isinstance(meta, Mapping):
            raise ValueError(f"metadata={meta!r}: must be a mapping (a JSON object)")
        try:
            meta = json.loads(json.dumps(dict(meta)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"metadata: must be JSON-serialisable ({exc})") from None

        ta = as_1d(t, "t")
        za = as_1d(z, "z")
        n = ta.size
        if n < 2:
            raise ValueError(f"t: needs at least 2 samples, got {n}")
        _check_time(ta, params)
        if za.size != n:
            raise ValueError(f"z: length {za.size} does not match t (length {n})")
        _check_z(ta, za, params)
        pressures = {}
        for key, p in (("p_lower", p_lower), ("p_upper", p_upper)):
            if p is None:
                pressures[key] = None
                continue
            pa = as_1d(p, key)
            if pa.size != n:
                raise ValueError(
                    f"{key}: length {pa.size} does not match t (length {n})"
                )
            _check_pressure(key, ta, pa, params)
            pressures[key] = _readonly(pa)

        object.__setattr__(self, "t", _readonly(ta))
        object.__setattr__(self, "z", _readonly(za))
        object.__setattr__(self, "p_lower", pressures["p_lower"])
        object.__setattr__(self, "p_upper", pressures["p_upper"])
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "metadata", types.MappingProxyType(meta))
        object.__setattr__(self, "gaps", _nan_runs(np.isnan(za)))

    # ------------------------------------------------------------------ views
    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    def __len__(self) -> int:
        return self.n

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]``, s."""
        return float(self.t[-1] - self.t[0])

    @property
    def sample_rate(self) -> float:
        """Median sampling rate ``1 / median(diff(t))``, Hz."""
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def n_missing(self) -> int:
        """Number of NaN samples of z (the total length of :attr:`gaps`)."""
        return sum(b - a for a, b in self.gaps)

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of the samples where z is finite."""
        v = np.isfinite(self.z)
        v.setflags(write=False)
        return v

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels present, in file order (always starting ``t, z``)."""
        return tuple(c for c in CHANNELS if getattr(self, c) is not None)

    @property
    def operating_point(self) -> dict[str, float]:
        """``{p_feed, frequency, m_load, duty}`` (SI; p_feed gauge)."""
        return {k: getattr(self.params, k) for k in OPERATING_POINT}

    def __repr__(self) -> str:
        p = self.params
        label = f"{self.name!r}, " if self.name else ""
        zmin, zmax = np.nanmin(self.z), np.nanmax(self.z)
        parts = [
            f"{self.n} samples over {self.duration:.4g} s at {self.sample_rate:.4g} Hz",
            f"z {zmin * 1e3:.4g}..{zmax * 1e3:.4g} mm",
        ]
        for key in ("p_lower", "p_upper"):
            a = getattr(self, key)
            if a is not None:
                parts.append(f"{key} {a.min() / 1e3:.4g}..{a.max() / 1e3:.4g} kPa abs")
        op = (
            f"p_feed={p.p_feed / PSI:.4g} psig, frequency={p.frequency:.4g} Hz, "
            f"m_load={p.m_load:.4g} kg, duty={p.duty:.4g}"
        )
        if self.gaps:
            spans = ", ".join(
                f"{self.t[a]:.4g}..{self.t[b - 1]:.4g} s" for a, b in self.gaps[:3]
            )
            more = ", ..." if len(self.gaps) > 3 else ""
            gap = (
                f"; {len(self.gaps)} gap(s) in z, {self.n_missing} sample(s) "
                f"missing at t = {spans}{more}"
            )
        else:
            gap = "; no gaps"
        return f"Measurement({label}{', '.join(parts)}; {op}{gap})"

    # ------------------------------------------------------------- converters
    def to_pandas(self) -> pd.DataFrame:
        """The channels as a DataFrame indexed by ``t`` (s).

        Columns ``z`` (m) and the pressures present (Pa absolute); ``df.attrs``
        holds ``name``, ``units``, ``params`` (a dict) and ``metadata``.
        """
        import pandas as pd

        data = {c: getattr(self, c) for c in self.channels[1:]}
        df = pd.DataFrame(data, index=pd.Index(self.t, name="t"))
        df.attrs.update(
            name=self.name,
            units={c: UNITS[c] for c in self.channels},
            params=self.params.to_dict(),
            metadata=dict(self.metadata),
        )
        return df

    def to_xarray(self) -> xr.Dataset:
        """The channels as an ``xarray.Dataset`` on coordinate ``t``, units in attrs."""
        import xarray as xr

        ds = xr.Dataset(
            {
                c: ("t", getattr(self, c), {"units": UNITS[c]})
                for c in self.channels[1:]
            },
            coords={"t": ("t", self.t, {"units": "s"})},
        )
        ds.attrs.update(
            name=self.name,
            params=json.dumps(self.params.to_dict()),
            metadata=json.dumps(dict(self.metadata)),
        )
        return ds

    def to_csv(self, path: Any) -> Any:
        """Write ``<path>.csv`` and its JSON sidecar ``<path>.json``.

        See :func:`jbr.read_measurement` for the format. Returns the CSV path.
        """
        return write_measurement(self, path)

    def plot(self, axes: Sequence[Any] | None = None) -> Figure:
        """Plot z (mm) and, if present, the pressures (psig) against t (s).

        Parameters
        ----------
        axes : sequence of matplotlib Axes, optional
            One axis for z and, with pressures, a second one; new ones by default.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        has_p = self.p_lower is not None or self.p_upper is not None
        n_ax = 2 if has_p else 1
        if axes is None:
            fig, ax = plt.subplots(
                n_ax, 1, sharex=True, squeeze=False, figsize=(7, 2.6 * n_ax)
            )
            axes = list(ax[:, 0])
        else:
            axes = list(np.atleast_1d(axes))
            if len(axes) < n_ax:
                raise ValueError(
                    f"axes: need {n_ax} axes for this measurement, got {len(axes)}"
                )
            fig = axes[0].figure
        axes[0].plot(self.t, self.z * 1e3, lw=1, label="z")
        axes[0].set_ylabel("z (mm)")
        title = self.name or "measurement"
        if self.gaps:
            title += f"  ({self.n_missing} samples missing in z)"
        axes[0].set_title(title)
        if has_p:
            for key, style in (("p_lower", "-"), ("p_upper", "--")):
                a = getattr(self, key)
                if a is not None:
                    axes[1].plot(
                        self.t, (a - self.params.p_atm) / PSI, style, lw=1, label=key
                    )
            axes[1].set_ylabel("pressure (psig)")
            axes[1].legend(loc="best", fontsize="small")
        axes[n_ax - 1].set_xlabel("t (s)")
        return fig


# ---------------------------------------------------------------- validation
def _operating_point(params: Params | None, **fields: float | None) -> Params:
    given = {k: v for k, v in fields.items() if v is not None}
    if params is None:
        missing = [k for k in ("p_feed", "frequency", "m_load") if k not in given]
        if missing:
            raise ValueError(
                f"operating point: {', '.join(missing)} missing; give "
                "params=jbr.Params(...) or the fields p_feed (Pa gauge), "
                "frequency (Hz), "
                "m_load (kg) and optionally duty (default 0.5)"
            )
        params = Params(**given)
    elif not isinstance(params, Params):
        raise ValueError(f"params={params!r}: must be a jbr.Params")
    elif given:
        params = params.replace(**given)
    if params.p_feed < _P_FEED_MIN:
        raise ValueError(
            f"p_feed={params.p_feed!r} Pa (gauge) is implausibly low for a JBR run "
            f"(< {_P_FEED_MIN:g} Pa); p_feed is in Pa gauge: did you mean "
            f"jbr.psig({params.p_feed:g}) = {params.p_feed * PSI:.6g} Pa?"
        )
    return params


def _check_time(t: np.ndarray, params: Params) -> None:
    bad = ~np.isfinite(t)
    if bad.any():
        i = _first(bad)
        raise ValueError(
            f"t[{i}]={float(t[i])!r}: times must be finite (NaN is allowed only "
            "as a gap in z)"
        )
    dt = np.diff(t)
    if (dt == 0).any():
        i = _first(dt == 0)
        raise ValueError(
            f"t[{i + 1}]={float(t[i + 1])!r}: duplicate time (same as t[{i}]); "
            "times must be strictly increasing"
        )
    if (dt < 0).any():
        i = _first(dt < 0)
        raise ValueError(
            f"t[{i + 1}]={float(t[i + 1])!r} < t[{i}]={float(t[i])!r}: times must be "
            "strictly increasing (non-monotonic t)"
        )
    rate = 1.0 / float(np.median(dt))
    if rate < 2.0 * params.frequency:
        raise ValueError(
            f"t: median sampling rate {rate:.4g} Hz is below twice the relay frequency "
            f"{params.frequency:g} Hz; allowed: >= {2 * params.frequency:g} Hz. "
            "Is t in ms? Give seconds"
        )


def _check_z(t: np.ndarray, z: np.ndarray, params: Params) -> None:
    inf = np.isinf(z)
    if inf.any():
        i = _first(inf)
        raise ValueError(
            f"z[{i}]={float(z[i])!r} (t={t[i]:g} s): must be finite or NaN (a gap)"
        )
    fin = np.isfinite(z)
    if fin.sum() < 2:
        raise ValueError(
            f"z: only {int(fin.sum())} finite sample(s) of {z.size}; "
            "need at least 2 (NaN marks gaps)"
        )
    zmin, zmax = float(z[fin].min()), float(z[fin].max())
    stroke = params.stroke
    span = zmax - zmin
    if span > _Z_SPAN_FACTOR * stroke or max(abs(zmin), abs(zmax)) > _Z_ABS_LIMIT:
        raise ValueError(
            f"z: spans {zmin:.6g}..{zmax:.6g} m ({span:.6g} m), more than "
            f"{_Z_SPAN_FACTOR:g} x the stroke {stroke:g} m (allowed span <= "
            f"{_Z_SPAN_FACTOR * stroke:.6g} m, |z| <= {_Z_ABS_LIMIT:g} m). Is z in mm? "
            "Give metres (z_mm / 1000)"
        )
    lo, hi = -0.5 * stroke, 1.5 * stroke
    if zmin < lo or zmax > hi:
        raise ValueError(
            f"z: values {zmin:.6g}..{zmax:.6g} m lie outside [{lo:.6g}, {hi:.6g}] m "
            f"(-0.5..1.5 x stroke {stroke:g} m); z is measured up from the bottom stop "
            "(MODEL.md §7): subtract the offset of your origin"
        )


def _check_pressure(key: str, t: np.ndarray, p: np.ndarray, params: Params) -> None:
    bad = ~np.isfinite(p)
    if bad.any():
        i = _first(bad)
        raise ValueError(
            f"{key}[{i}]={float(p[i])!r} (t={t[i]:g} s): pressures must be finite "
            "(NaN is allowed only as a gap in z); drop or interpolate it"
        )
    i = int(np.argmin(p))
    if p[i] <= 0.0:
        raise ValueError(
            f"{key}[{i}]={float(p[i])!r} Pa (t={t[i]:g} s): must be an absolute "
            "pressure > 0 Pa. "
            f"A gauge pressure? Add p_atm={params.p_atm:g} Pa"
        )
    if p[i] < _P_MIN_ABS:
        raise ValueError(
            f"{key}[{i}]={float(p[i])!r} Pa (t={t[i]:g} s) is below {_P_MIN_ABS:g} Pa "
            "(0.5 bar absolute), which no chamber reaches: allowed >= "
            f"{_P_MIN_ABS:g} Pa absolute. Is it gauge (add p_atm={params.p_atm:g} Pa) "
            "or in kPa/psi/bar (convert to Pa)?"
        )
    p_sup = params.p_atm + params.p_feed
    limit = 3.0 * p_sup + 1e5
    j = int(np.argmax(p))
    if p[j] > limit:
        raise ValueError(
            f"{key}[{j}]={float(p[j])!r} Pa (t={t[j]:g} s) exceeds the supply pressure "
            f"p_atm + p_feed = {p_sup:.6g} Pa by far (allowed <= {limit:.6g} Pa = "
            "3 x supply + 1 bar): a wrong unit, or a wrong p_feed "
            f"({params.p_feed:g} Pa gauge = {params.p_feed / PSI:.4g} psig)?"
        )
