"""Run the compiled RK4 kernel: one parameter set or a batch (MODEL.md §3–§9)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import _core
from ._effects import REGISTRY
from .params import FIELD_NAMES, GAMMA, PSI, R_AIR, Params

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    import xarray as xr

__all__ = [
    "SimulationError",
    "StopEvents",
    "Trajectory",
    "BatchResult",
    "simulate",
    "simulate_batch",
    "pack_params",
    "stable_dt_limit",
    "rhs",
    "DEFAULT_DT",
    "default_dt",
]

#: The default RK4 step, s: every function that integrates takes its ``dt`` from here
#: (``dt=None``: this step, or where it does not divide ``sample_dt`` the largest step
#: below it that does, :func:`default_dt`). Chosen from the measured error against the
#: independent reference (SciPy at rtol 1e-11, 13 cycles of every
#: tests/test_independent.py case): at 1/3000 s every case is within 1 µm and 50 Pa
#: (bench/RESULTS.md, engine; measured while choosing: worst 0.74 µm, coulomb_friction;
#: at 5e-4 s three cases were over 1 µm, up to 1.7 µm). The step plan (MODEL.md §7) lands
#: on the valve law's kinks (with three more sub-steps on the open side of each instant
#: a passage opens or closes, where its area grows as t^1.5) and cuts a step, or a
#: sub-step between kinks, where a switch of the RHS changes sign (Re = 2300, the
#: k_in/k_out flow reversal, the r_lin tail, choking, the valve flows', the leaks' and the
#: delayed valve flow's reversals, the stop's release, and the friction's reversal; the
#: reversals graded toward them and taken before any other switch, since ψ turns as
#: √(1 − r) and tanh(v/v_eps) turns over in tens of µs) or where the piston enters a stop.
#: A step on an end stop is taken as equal sub-steps that resolve the contact's
#: oscillation (unless the piston rests there: on the stop at both ends, its
#: oscillation's speed amplitude under 1 mm/s), and so is a step where the friction
#: turns. The default was 2e-4 before the leaks' and the delayed flow's switches, the
#: reversals' precedence and the opening sub-steps (at 1/3000 then: 3.4 µm worst), 1e-4
#: before the contact sub-steps and the flow-reversal cut, 5e-5 before the switch cuts.
DEFAULT_DT = 1 / 3000

#: Where the kernel cuts steps (``step_plan`` of :func:`simulate_batch`): MODEL.md §7's
#: plan, or the plain grid of dt (split only at stop entries).
STEP_PLANS = ("kinks", "grid")

def default_dt(sample_dt: float = 1e-3) -> float:
    """The RK4 step (s) used when ``dt`` is not given: ``DEFAULT_DT``, or where it does
    not divide ``sample_dt`` the largest step below it that does (``sample_dt`` = 2e-4 s
    gives 2e-4, 5e-4 gives 2.5e-4), so that every output interval is reachable and no
    run takes a longer step than the default's."""
    if not (isinstance(sample_dt, (int, float, np.floating, np.integer))
            and math.isfinite(sample_dt) and sample_dt > 0):
        return DEFAULT_DT  # _check_common names the bad sample_dt
    n = round(sample_dt / DEFAULT_DT)
    if n >= 1 and abs(sample_dt / DEFAULT_DT - n) <= 1e-6 * n:
        return DEFAULT_DT
    return float(sample_dt) / math.ceil(sample_dt / DEFAULT_DT)


class SimulationError(RuntimeError):
    """A run blew up numerically: its state became non-finite, or a pressure
    non-positive or above 1000 times the regulated supply pressure (a step beyond a
    stiff mode's stability can overshoot to a huge, finite, positive pressure). The
    message names the run, the time and the state."""

CHANNELS = ("t", "z", "v", "a", "p_lower", "p_upper", "spool", "command", "p_supply",
            "m_supply")
UNITS = {
    "t": "s", "z": "m", "v": "m/s", "a": "m/s^2", "p_lower": "Pa", "p_upper": "Pa",
    "spool": "m", "command": "1 = UP", "p_supply": "Pa", "m_supply": "kg",
}
#: Kinds of :class:`StopEvents`, by code (the kernel's StopEventKind).
STOP_EVENT_KINDS = ("bottom entry", "bottom exit", "top entry", "top exit")


@dataclass(frozen=True, repr=False)
class StopEvents:
    """The instants the piston entered or left an end stop, as the kernel integrated
    them (an entry is where the RK4 step is split, MODEL.md §7), and |v| there.

    ``t`` (s), ``speed`` (m/s) and ``kind`` (codes of ``STOP_EVENT_KINDS``: 0 bottom
    entry, 1 bottom exit, 2 top entry, 3 top exit), in time order.
    """

    t: np.ndarray
    speed: np.ndarray
    kind: np.ndarray

    def __post_init__(self) -> None:
        for name, dtype in (("t", float), ("speed", float), ("kind", np.int64)):
            arr = np.array(getattr(self, name), dtype=dtype)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        nb, nt = int(np.sum(self.kind == 0)), int(np.sum(self.kind == 2))
        return f"StopEvents({nb} bottom and {nt} top impacts)"

    def shifted(self, dt: float) -> StopEvents:
        """The same events with every instant moved by ``dt`` (s)."""
        return StopEvents(self.t + dt, self.speed, self.kind)

    def entries(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(times, entry speeds) of the impacts at ``side`` ("bottom" or "top")."""
        code = {"bottom": 0, "top": 2}.get(side)
        if code is None:
            raise ValueError(f"side={side!r}: must be 'bottom' or 'top'")
        sel = self.kind == code
        return self.t[sel], self.speed[sel]

    def contact_intervals(self) -> np.ndarray:
        """(start, end) of every interval in contact with a stop, (n, 2) in s; a
        contact still on at the end of the run ends at +inf."""
        out = []
        for entry, exit_ in ((0, 1), (2, 3)):
            start = None
            for t, k in zip(self.t, self.kind):
                if k == entry and start is None:
                    start = t
                elif k == exit_ and start is not None:
                    out.append((start, t))
                    start = None
            if start is not None:
                out.append((start, math.inf))
        return np.array(sorted(out), dtype=float).reshape(-1, 2)
# RK4's stability boundary on the negative real axis is -2.785; keep a margin.
_RK4_REAL_LIMIT = 2.5
_RK4_IMAG_LIMIT = 2.5


@dataclass(frozen=True, repr=False)
class Trajectory:
    """One simulated (or measured) run, sampled every ``sample_dt`` from t = 0.

    Arrays are read-only NumPy float64, time-major: ``t`` (s), ``z`` (m, up from the
    bottom stop), ``v`` (m/s), ``a`` (m/s², stop force included), ``p_lower`` and
    ``p_upper`` (Pa absolute), ``spool`` (m), ``command`` (1 = UP, 0 = DOWN),
    ``p_supply`` (Pa absolute, only with the supply-droop effect, else None) and
    ``m_supply`` (kg: the mass drawn from the feed since t = 0, for the air consumption
    of MODEL.md §9). ``stop_events`` holds every entry into and exit from an end stop.
    """

    t: np.ndarray
    z: np.ndarray
    v: np.ndarray
    a: np.ndarray
    p_lower: np.ndarray
    p_upper: np.ndarray
    spool: np.ndarray
    command: np.ndarray
    params: Params
    p_supply: np.ndarray | None = None
    m_supply: np.ndarray | None = None
    stop_events: StopEvents | None = None
    success: bool = True
    message: str = ""
    dt: float = float("nan")
    #: RK4 steps of the fixed grid (t = 0 .. last sample), and what the kernel integrated:
    #: ``step_plan`` = {"plan" ("kinks" or "grid", see :func:`simulate_batch`), "dt",
    #: "grid_steps", "kink_substeps" (sub-steps of the steps cut at the valve law's known
    #: kinks, MODEL.md §7, or taken as equal sub-steps), "contact_splits" (steps split at a
    #: stop entry), "switch_splits" (steps cut where a switch of the RHS changes sign),
    #: "fine_steps" (grid steps taken as equal sub-steps: on an end stop unless the
    #: piston rests there, and where the friction turns)};
    #: ``status`` 0 ok, 1 numerical blow-up (simulated runs only).
    n_steps: int = 0
    step_plan: dict | None = None
    status: int = 0

    def __post_init__(self) -> None:
        for name in CHANNELS:
            arr = getattr(self, name)
            if arr is not None:
                arr = np.asarray(arr, dtype=float)
                arr.flags.writeable = False
                object.__setattr__(self, name, arr)

    def __repr__(self) -> str:
        n = len(self.t)
        span = f"t=0..{self.t[-1]:.4g} s" if n else "empty"
        status = "ok" if self.success else f"FAILED: {self.message}"
        zr = f", z in [{np.nanmin(self.z) * 1e3:.1f}, {np.nanmax(self.z) * 1e3:.1f}] mm" if n else ""
        return (f"Trajectory({n} samples, {span}{zr}, p_feed={self.params.p_feed / PSI:.3g} psig, "
                f"f={self.params.frequency:g} Hz, m_load={self.params.m_load:g} kg, {status})")

    @property
    def sample_dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else float("nan")

    def channels(self) -> dict[str, np.ndarray]:
        """Channel name -> array (p_supply only when present)."""
        return {c: getattr(self, c) for c in CHANNELS if getattr(self, c) is not None}

    def to_pandas(self) -> pd.DataFrame:
        """A DataFrame indexed by t (s), one column per channel."""
        import pandas as pd

        ch = self.channels()
        t = ch.pop("t")
        return pd.DataFrame(ch, index=pd.Index(t, name="t"))

    def to_xarray(self) -> xr.Dataset:
        """An xarray Dataset along t with units in attrs and the Params in attrs."""
        import xarray as xr

        ch = self.channels()
        t = ch.pop("t")
        ds = xr.Dataset({k: ("t", v, {"units": UNITS[k]}) for k, v in ch.items()},
                        coords={"t": ("t", t, {"units": "s"})})
        ds.attrs["params"] = self.params.to_json()
        if self.stop_events is not None:
            ev = self.stop_events
            ds["stop_event_t"] = ("stop_event", ev.t, {"units": "s"})
            ds["stop_event_speed"] = ("stop_event", ev.speed, {"units": "m/s"})
            ds["stop_event_kind"] = ("stop_event", ev.kind, {
                "flag_values": list(range(4)), "flag_meanings": " ".join(
                    k.replace(" ", "_") for k in STOP_EVENT_KINDS)})
        if self.step_plan is not None:
            for k, v in self.step_plan.items():
                ds.attrs[f"step_plan_{k}"] = v
        ds.attrs["success"] = int(self.success)
        ds.attrs["message"] = self.message
        return ds

    def plot(self, axes: Any = None) -> Any:
        """z, both pressures and the acceleration against time, command UP shaded."""
        from .plot import trajectory as _plot

        return _plot(self, axes=axes)


@dataclass(frozen=True)
class BatchResult:
    """The runs of one batch, in input order: ``success`` and ``status`` per run (codes
    of ``Trajectory.status``), and ``messages``, the kernel's account of each failure
    ("" where the run succeeded; each Trajectory's ``message`` adds the run index)."""

    runs: tuple[Trajectory, ...]
    success: np.ndarray = field(repr=False)
    messages: tuple[str, ...] = field(repr=False)
    status: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, dtype=int))

    def __len__(self) -> int:
        return len(self.runs)

    def __getitem__(self, i: int) -> Trajectory:
        return self.runs[i]

    def __iter__(self):
        return iter(self.runs)

    def __repr__(self) -> str:
        ok = int(np.sum(self.success))
        return f"BatchResult({len(self.runs)} runs, {ok} ok, {len(self.runs) - ok} failed)"


# ----------------------------------------------------------------------------- packing
def pack_params(params: Sequence[Params]) -> np.ndarray:
    """Parameter sets -> the kernel's (n_runs, n_fields) float matrix, column order of
    ``jbr._core.PARAM_NAMES``."""
    names = _core.PARAM_NAMES
    out = np.empty((len(params), len(names)))
    for i, p in enumerate(params):
        if not isinstance(p, Params):
            raise TypeError(f"params[{i}] is a {type(p).__name__}, expected jbr.Params")
        d = p.__dict__
        out[i] = [(1.0 if d[n] == "iso6358" else 0.0) if n == "flow_law" else float(d[n])
                  for n in names]
    return out


assert set(_core.PARAM_NAMES) == set(FIELD_NAMES), "kernel and Params fields differ"
assert set(_core.EFFECT_FIELDS) == {n for e in REGISTRY for n in e.field_names}, (
    "the kernel's effect table (JBR_EFFECT_FIELDS) and the registry (jbr/_effects.py) differ")


def stable_dt_limit(p: Params) -> tuple[float, str]:
    """Largest dt (s) RK4 is expected to be stable at for ``p``, and the limiting mode.

    Estimated from the stiffest linearised modes of the model: the end-stop contact
    (stiffness and damping against the moving mass), the chamber pressure relaxation
    through the most open passage near equal pressures (the linear tail of §4), and the
    smoothed friction near v = 0.
    """
    m = p.m_piston + p.m_load
    modes: list[tuple[float, str]] = []
    # end-stop contact: eigenvalues of m s^2 + c s + k; |lambda| dt must stay in RK4's
    # region, approximated here by a disc of radius 2.5
    wn = math.sqrt(p.stop_k / m)
    zeta = p.stop_c / (2.0 * math.sqrt(p.stop_k * m))
    lam = wn * (zeta + math.sqrt(zeta * zeta - 1.0)) if zeta > 1.0 else wn
    modes.append((_RK4_IMAG_LIMIT / lam, f"end-stop contact (stop_k={p.stop_k:g} N/m, "
                                         f"stop_c={p.stop_c:g} N s/m, mass {m:g} kg)"))
    # chamber pressure relaxation near equal pressures (linear tail of the flow law)
    a_l = math.pi * p.bore**2 / 4
    a_t = math.pi * p.tube_d**2 / 4
    a_port = math.pi * p.port_d**2 / 4
    v_min = min(a_l * p.z0_lower, (a_l - p.n_rods * math.pi * p.rod_d**2 / 4) * p.z0_upper) \
        + a_t * (p.tube_l + p.lv)
    a_u = a_l - p.n_rods * math.pi * p.rod_d**2 / 4
    # the upper port's expansion loss is the smaller (A_U < A_L): its path is the wider
    a_eq = max(float(_core.port_equivalent_area(a_port, a_t, a)) for a in (a_l, a_u))
    a_v = min(math.pi * p.valve_rh**2, a_t)
    a_path = a_v * a_eq / math.hypot(a_v, a_eq)
    # a chamber exchanges air through the valve path and the leaks; the supply volume
    # through the valve path and the regulator's refill orifice, which does not reach
    # the chambers (counting it there refused dt = 2e-4 s at supply_droop's neutral,
    # 1e-4 m² into 5e-3 m³, where the kernel is within 0.4 µm of dt = 1e-5 s)
    cond_area = max(p.cf * a_path, p.leak_cross_area, p.leak_rod_area)
    if p.r_lin < 1.0:
        psi_lin = float(_core.psi_exact(np.array([p.r_lin]), p.flow_law, p.r_lin, p.iso_b)[0])
        k_per_area = psi_lin / ((1.0 - p.r_lin) * math.sqrt(p.T))  # kg/(s Pa m²)
        lam_p = max(p.k_in, p.k_out) * R_AIR * p.T * cond_area * k_per_area / v_min
        modes.append((_RK4_REAL_LIMIT / lam_p, f"chamber pressure relaxation through the "
                                               f"linear flow tail (r_lin={p.r_lin:g})"))
        if p.supply_volume > 0:
            k_supply = max(p.cf * a_path, p.supply_area) * k_per_area
            lam_s = R_AIR * p.T * k_supply / p.supply_volume
            modes.append((_RK4_REAL_LIMIT / lam_s,
                          f"supply pressure relaxation (supply_volume={p.supply_volume:g} m^3)"))
    # friction smoothed by tanh(v/v_eps): slope up to ~ (F_c/v_eps + 2 beta v_eps^(alpha-1))
    slope = p.coulomb_force / p.v_eps + 2.0 * p.fric_beta * max(1.0, p.v_eps ** (p.fric_alpha - 1.0))
    if slope > 0:
        modes.append((_RK4_REAL_LIMIT * m / slope, f"friction near v=0 (v_eps={p.v_eps:g} m/s, "
                                                   f"coulomb_force={p.coulomb_force:g} N, "
                                                   f"fric_beta={p.fric_beta:g})"))
    return min(modes, key=lambda t: t[0])


def check_run_args(p: Params, t_end: float, dt: float, sample_dt: float,
                    check_stability: bool = True) -> int:
    if not isinstance(p, Params):
        raise TypeError(f"expected jbr.Params, got {type(p).__name__}")
    limit, mode = stable_dt_limit(p) if check_stability else (math.inf, "")
    if dt > limit:
        raise ValueError(f"dt={dt:g} s cannot be stable for these parameters: {mode} "
                         f"needs dt < {limit:.3g} s")
    if p.tube_delay:
        tau = p.tube_l / math.sqrt(GAMMA * R_AIR * p.T)
        if dt >= tau:
            raise ValueError(f"dt={dt:g} s: tube_delay needs dt below the tube transit time "
                             f"tube_l/c = {tau:.3g} s")
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end={t_end!r}: must be a finite positive time in s")
    n_steps = t_end / dt
    if n_steps > 5e8:
        raise ValueError(f"t_end={t_end:g} s at dt={dt:g} s is {n_steps:.3g} steps; "
                         "allowed up to 5e8 per run")
    return math.ceil(t_end / sample_dt - 1e-9) + 1


def _check_common(dt: float, sample_dt: float, n_cycles: float) -> int:
    for name, v in (("dt", dt), ("sample_dt", sample_dt), ("n_cycles", n_cycles)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name}={v!r}: must be a finite positive number")
    if dt > 1e-3:
        raise ValueError(f"dt={dt!r}: must be at most 1e-3 s (the valve moves in "
                         f"milliseconds; the default is {DEFAULT_DT:g} s)")
    every = sample_dt / dt
    if abs(every - round(every)) > 1e-6 * every or round(every) < 1:
        raise ValueError(f"sample_dt={sample_dt!r}: must be a whole multiple of dt={dt!r}")
    return round(every)


def simulate_batch(
    params: Iterable[Params],
    *,
    t_end: float | Sequence[float] | None = None,
    dt: float | None = None,
    sample_dt: float = 1e-3,
    n_cycles: float = 12,
    threads: int | None = None,
    throw: bool = False,
    check_stability: bool = True,
    y0: Any = None,
    step_plan: str = "kinks",
) -> BatchResult:
    """Integrate many parameter sets in one kernel call (all cores, GIL released).

    Parameters
    ----------
    params : iterable of Params
        One parameter set per run.
    t_end : float or sequence of float, optional
        Simulated time per run, s; default ``(n_cycles + 1) / frequency`` of each run:
        one cycle past the ``n_cycles`` whose metrics are taken, so the acceleration
        filter's edge fit never touches a measured cycle (MODEL.md §9).
    dt : float, optional
        RK4 step, s (default :func:`default_dt` of ``sample_dt``: ``DEFAULT_DT`` = 1/3000
        s at the default output interval; steps are cut at the valve law's known kinks,
        MODEL.md §7).
    sample_dt : float
        Output interval, s; a whole multiple of ``dt`` (default 1e-3 = 1000 fps).
    n_cycles : float
        Cycles for the metrics when ``t_end`` is not given (default 12; one more is
        simulated).
    threads : int, optional
        Worker threads; default all cores. Results do not depend on it.
    throw : bool
        Raise :class:`SimulationError` on the first failed run instead of returning
        ``success=False`` and a message for it (default False).
    check_stability : bool
        Refuse a ``dt`` beyond the stability estimate of :func:`stable_dt_limit`
        (default). With False the run goes ahead; a blow-up is still detected and
        reported for that run.
    y0 : array_like of shape (4,) or (n_runs, 4), optional
        Initial state (z m, v m/s, p_lower Pa abs, p_upper Pa abs), for analysis (a
        piston dropped from a height, a restart); default MODEL.md §7's: at rest on the
        bottom stop, both chambers atmospheric.
    step_plan : {"kinks", "grid"}
        ``"kinks"`` (default): MODEL.md §7's plan, steps cut at the instants known in
        advance (valve kinks; the tube delay's instants) and where a switch of the RHS
        changes sign, and steps on an end stop or where the friction turns taken as
        equal sub-steps. ``"grid"``: the plain grid of ``dt``, split only at stop
        entries; RK4 then straddles every kink, so it needs a
        smaller ``dt`` for the same accuracy (for convergence studies and comparisons
        with a textbook RK4). ``Trajectory.step_plan`` records what was integrated.

    Returns
    -------
    BatchResult
        Trajectories in input order.
    """
    plist = list(params)
    if dt is None:
        dt = default_dt(sample_dt)
    every = _check_common(dt, sample_dt, n_cycles)
    if step_plan not in STEP_PLANS:
        raise ValueError(f"step_plan={step_plan!r}: allowed: {', '.join(map(repr, STEP_PLANS))}")
    if threads is not None and (int(threads) != threads or threads < 1):
        raise ValueError(f"threads={threads!r}: must be a positive integer or None")
    if t_end is None:
        ends = [(n_cycles + 1) / p.frequency if isinstance(p, Params) else 0.0
                for p in plist]
    elif np.ndim(t_end) == 0:
        ends = [float(t_end)] * len(plist)
    else:
        ends = [float(x) for x in t_end]  # type: ignore[union-attr]
        if len(ends) != len(plist):
            raise ValueError(f"t_end has {len(ends)} entries for {len(plist)} runs")
    n_samples = np.empty(len(plist), dtype=np.int64)
    for i, (p, te) in enumerate(zip(plist, ends)):
        try:
            n_samples[i] = check_run_args(p, te, dt, sample_dt, check_stability)
        except (ValueError, TypeError) as exc:
            raise type(exc)(f"run {i}: {exc}") from None
    if not plist:
        return BatchResult((), np.zeros(0, dtype=bool), ())
    y0_arr = None if y0 is None else _check_y0(y0, plist)
    raw = _core.run_batch(pack_params(plist), dt, every, n_samples, int(threads or 0),
                          y0_arr, step_plan == "kinks")
    return _unpack(raw, plist, dt, every * dt, throw, step_plan)


#: How far beyond an end of the stroke an initial z may lie, as a fraction of the stroke:
#: the end stops are stiff springs (MODEL.md §7), so a state taken from a run in
#: contact (a restart) has z slightly below 0 or above the stroke.
Y0_STOP_REACH = 0.05


def _check_y0(y0: Any, plist: list[Params]) -> np.ndarray:
    """Initial states as an (n_runs, 4) array: z within the stroke (or pressed into a
    stop, see :data:`Y0_STOP_REACH`), v finite, both pressures finite and positive
    (absolute)."""
    arr = np.array(y0, dtype=float)
    if arr.shape == (4,):
        arr = np.tile(arr, (len(plist), 1))
    if arr.shape != (len(plist), 4):
        raise ValueError(f"y0 has shape {np.shape(y0)}; allowed: (4,) or ({len(plist)}, 4) "
                         "rows of (z m, v m/s, p_lower Pa, p_upper Pa)")
    for i, (p, (z, v, pl, pu)) in enumerate(zip(plist, arr.tolist())):
        reach = Y0_STOP_REACH * p.stroke
        if not (np.isfinite(z) and -reach <= z <= p.stroke + reach):
            raise ValueError(f"run {i}: y0 z={z!r} m: must lie in [0, stroke={p.stroke:g}] m "
                             f"(or up to {reach:g} m beyond an end: a piston pressed into "
                             "a stop, as a run in contact is)")
        if not np.isfinite(v):
            raise ValueError(f"run {i}: y0 v={v!r} m/s: must be finite")
        for name, x in (("p_lower", pl), ("p_upper", pu)):
            if not (np.isfinite(x) and x > 0):
                raise ValueError(f"run {i}: y0 {name}={x!r} Pa: must be a finite positive "
                                 "absolute pressure")
    return arr


def _unpack(raw: dict, plist: list[Params], dt: float, sample_dt: float, throw: bool,
            step_plan: str) -> BatchResult:
    off = raw["offset"]
    status = raw["status"]
    ev_off = np.append(raw["event_offset"], len(raw["event_t"]))
    runs = []
    for i, p in enumerate(plist):
        n = int(raw["t"].shape[0] - off[i]) if i == len(plist) - 1 else int(off[i + 1] - off[i])
        sl = slice(int(off[i]), int(off[i]) + n)
        ok = status[i] == 0
        msg = "" if ok else f"run {i}: {raw['message'][i]}"
        if not ok and throw:
            raise SimulationError(msg)
        ch = {c: raw[c][sl] for c in CHANNELS}
        es = slice(int(ev_off[i]), int(ev_off[i + 1]))
        ev_t, ev_v, ev_k = raw["event_t"][es], raw["event_speed"][es], raw["event_kind"][es]
        if not ok:  # keep the samples written before the failure (last good step)
            n_keep = int(np.floor((raw["fail_time"][i] - dt) / sample_dt + 1e-9)) + 1
            for c in CHANNELS:
                ch[c] = ch[c][:max(1, min(n, n_keep))]
            keep = ev_t < raw["fail_time"][i]
            ev_t, ev_v, ev_k = ev_t[keep], ev_v[keep], ev_k[keep]
        order = np.argsort(ev_t, kind="stable")
        n_grid = (n - 1) * round(sample_dt / dt)
        plan = {"plan": step_plan, "dt": dt, "grid_steps": n_grid,
                "kink_substeps": int(raw["n_substeps"][i]),
                "contact_splits": int(raw["n_contact_splits"][i]),
                "switch_splits": int(raw["n_switch_splits"][i]),
                "fine_steps": int(raw["n_fine_steps"][i])}
        droop = p.supply_volume > 0 and p.supply_area > 0
        runs.append(Trajectory(
            t=ch["t"], z=ch["z"], v=ch["v"], a=ch["a"], p_lower=ch["p_lower"],
            p_upper=ch["p_upper"], spool=ch["spool"], command=ch["command"],
            p_supply=ch["p_supply"] if droop else None, m_supply=ch["m_supply"],
            stop_events=StopEvents(ev_t[order], ev_v[order], ev_k[order]), params=p,
            success=bool(ok), message=msg, dt=dt, n_steps=n_grid, step_plan=plan,
            status=int(status[i])))
    return BatchResult(tuple(runs), status == 0,
                       tuple("" if s == 0 else str(m) for s, m in zip(status, raw["message"])),
                       np.asarray(status, dtype=int))


def simulate(
    params: Params | None = None,
    t_end: float | None = None,
    dt: float | None = None,
    sample_dt: float = 1e-3,
    n_cycles: float = 12,
    *,
    throw: bool = True,
    y0: Any = None,
    step_plan: str = "kinks",
) -> Trajectory:
    """Simulate one parameter set with fixed-step RK4.

    Parameters
    ----------
    params : Params, optional
        The rig and operating point (default: the thesis rig, ``Params()``).
    t_end : float, optional
        Simulated time, s; default ``(n_cycles + 1) / params.frequency``: the cycles
        the metrics take and one more, unmeasured (MODEL.md §9).
    dt : float, optional
        RK4 step, s (default :func:`default_dt` of ``sample_dt``: 1/3000 s at 1 ms
        samples; checked against a stability estimate).
    sample_dt : float
        Output interval, s (a whole multiple of dt; default 1e-3).
    n_cycles : float
        Cycles for the metrics when ``t_end`` is not given (default 12).
    throw : bool
        Raise :class:`SimulationError` when the run blows up (default); with False the
        returned Trajectory has ``success=False`` and a message, and holds the samples
        before the failure.
    y0 : (z, v, p_lower, p_upper), optional
        Initial state in SI (default MODEL.md §7's rest state); see
        :func:`simulate_batch`.
    step_plan : {"kinks", "grid"}
        Where steps are cut (default MODEL.md §7's plan); see :func:`simulate_batch`.
    """
    p = Params() if params is None else params
    res = simulate_batch([p], t_end=None if t_end is None else [t_end], dt=dt,
                         sample_dt=sample_dt, n_cycles=n_cycles, threads=1, throw=throw,
                         y0=y0, step_plan=step_plan)
    return res.runs[0]


def rhs(params: Params, y: Sequence[float], x: float, gv_delayed: tuple[float, float] = (0.0, 0.0)
        ) -> np.ndarray:
    """The kernel's right-hand side at one state, for tests and analysis.

    Parameters
    ----------
    params : Params
    y : (z, v, p_lower, p_upper[, p_supply])
        State in SI; p_supply defaults to the regulated pressure.
    x : float
        Spool position, m (the valve state is a function of it alone).
    gv_delayed : (float, float)
        G_v(t − τ) of the lower and upper path, kg/s, used when ``tube_delay`` is on.

    Returns
    -------
    ndarray of 8
        dz/dt, dv/dt, dp_L/dt, dp_U/dt, dp_s/dt, then the valve flows G_v into the lower
        and upper chamber (kg/s, before the tube), then the mass flow drawn from the
        feed (kg/s: the inflow passages' G_v, or the regulator's with supply droop).
    """
    y = list(map(float, y))
    if len(y) == 4:
        y.append(params.p_atm + params.p_feed)
    if len(y) != 5:
        raise ValueError(f"y has {len(y)} entries; expected (z, v, p_lower, p_upper[, p_supply])")
    return np.asarray(_core.rhs(pack_params([params]), y, float(x), *map(float, gv_delayed)))

