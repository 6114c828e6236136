"""Batch parameter sweeps: the cartesian product of any Params fields, simulated in
chunks through the batch kernel (locally on all cores, or on any executor such as a
Dask cluster) and reduced to the MODEL.md §9 metrics."""

from __future__ import annotations

import datetime as _dt
import itertools
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Executor, Future, as_completed
from typing import Any

import numpy as np

from ._util import progress_bar
from .metrics import METRIC_DOCS, METRIC_NAMES, METRIC_UNITS, STEADY_CLASSES, metrics_arrays
from .params import FIELD_NAMES, FIELDS, Params, lab_units
from .simulate import DEFAULT_DT, simulate_batch

__all__ = ["sweep", "run_grid", "lab_units", "estimate_seconds", "lane_steps_per_second"]


def check_axes(base: Params, axes: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Sweep axes (field -> values) checked against ``base``: known fields, non-empty
    1-D lists of distinct finite numbers, each value valid on the rig. ValueError names
    the axis, the value and what is allowed."""
    if not isinstance(base, Params):
        raise TypeError(f"base must be jbr.Params, got {type(base).__name__}")
    if not axes:
        raise ValueError("give at least one axis, e.g. sweep(p_feed=[...], frequency=[...])")
    out: dict[str, np.ndarray] = {}
    for name, values in axes.items():
        if name not in FIELDS:
            raise ValueError(f"unknown Params field {name!r} as a sweep axis; known fields: "
                             f"{', '.join(FIELD_NAMES)}")
        kind = FIELDS[name].type
        arr = np.asarray(list(values) if not np.isscalar(values) else [values])
        if arr.ndim != 1 or arr.size == 0:
            raise ValueError(f"axis {name}: needs a non-empty 1-D list of values, got "
                             f"shape {arr.shape}")
        if kind in ("float", "int", float, int):
            try:
                arr = arr.astype(float)
            except (TypeError, ValueError):
                raise ValueError(f"axis {name}: values must be numbers, got {arr!r}") from None
            bad = ~np.isfinite(arr)
            if bad.any():
                raise ValueError(f"axis {name}: non-finite value {float(arr[bad][0])!r} at index "
                                 f"{int(np.flatnonzero(bad)[0])}")
        if len(set(arr.tolist())) != arr.size:
            raise ValueError(f"axis {name}: values repeat ({arr.tolist()})")
        for v in arr.tolist():  # each value alone must be valid on the base rig
            try:
                base.replace(**{name: v})
            except ValueError as exc:
                raise ValueError(f"axis {name}: {exc}") from None
        out[name] = arr
    return out


_measured_rate: list[float] = []


def lane_steps_per_second() -> float:
    """The kernel throughput of this machine (lane-steps per second per thread), measured
    once per process on one block of the default rig (a few milliseconds)."""
    if not _measured_rate:
        from . import _core

        block = [Params()] * _core.N_LANES
        simulate_batch(block, t_end=0.01, threads=1)  # warm up
        t0 = time.perf_counter()
        simulate_batch(block, t_end=0.1, threads=1)
        el = time.perf_counter() - t0
        _measured_rate.append(max(_core.N_LANES * 0.1 / DEFAULT_DT / el, 1e5))
    return _measured_rate[0]


def estimate_seconds(params: Sequence[Params], n_cycles: float, dt: float,
                     threads: int | None = None) -> float:
    """Wall time (s) to simulate ``params`` locally, from the measured throughput."""
    steps = sum(n_cycles / p.frequency / dt for p in params)
    lanes = math.ceil(len(params) / 8) * 8 / max(len(params), 1)
    cores = threads or os.cpu_count() or 1
    return steps * lanes / (lane_steps_per_second() * cores)


def _chunk_metrics(params: list[Params], dt: float, sample_dt: float, n_cycles: int,
                   n_measure: int, fps: float, threads: int | None,
                   y0: np.ndarray | None = None, lead: np.ndarray | None = None,
                   keep_state: bool = False) -> dict[str, np.ndarray]:
    """Simulate one chunk and reduce it to §9 metrics (runs on a worker). Runs that
    cannot be integrated at this dt, or blow up, get success=False and a message.
    ``y0``, ``lead``, ``keep_state``: a continuation's start and end (:func:`run_grid`)."""
    from .simulate import check_run_args

    n = len(params)
    out = _empty_result(n, keep_state)
    lead = np.zeros(n) if lead is None else np.asarray(lead, dtype=float)
    # a run that starts `lead` before its cycle boundary: its valve schedule is that much
    # later (every spool motion waits `lead` more, MODEL.md §8 valve_dead_time), and it
    # runs that much longer, so that its cycles are the continued run's
    rigs = [p.replace(valve_dead_time=p.valve_dead_time + ld) if ld > 0 else p
            for p, ld in zip(params, lead)]
    ends = [(n_cycles + 1) / p.frequency + ld for p, ld in zip(params, lead)]
    ok_idx = []
    for i, p in enumerate(rigs):
        try:
            check_run_args(p, ends[i], dt, sample_dt)
            ok_idx.append(i)
        except ValueError as exc:
            out["message"][i] = str(exc)
    res = simulate_batch([rigs[i] for i in ok_idx], t_end=[ends[i] for i in ok_idx], dt=dt,
                         sample_dt=sample_dt, threads=threads, throw=False,
                         check_stability=False,  # checked just above, run by run
                         y0=None if y0 is None else np.asarray(y0)[ok_idx])
    groups: dict[tuple[float, float, int, float], list[int]] = {}
    for k, (i, tr) in enumerate(zip(ok_idx, res.runs)):
        out["success"][i] = tr.success
        out["message"][i] = res.messages[k]
        if tr.success:
            groups.setdefault((params[i].frequency, params[i].duty, len(tr.t), lead[i]),
                              []).append(k)
            if keep_state:
                _end_state(out, i, tr, ends[i], sample_dt)
    for (f, duty, _, ld), ks in groups.items():
        runs = [res.runs[k] for k in ks]
        # the metrics on the cycles' own clock: t = 0 at the boundary, `ld` after the start
        m = metrics_arrays(runs[0].t - ld, np.stack([r.z for r in runs]), f, duty,
                           n_cycles=n_cycles, n_measure=n_measure, fps=fps,
                           m_supply=np.stack([r.m_supply for r in runs]),
                           stop_events=[r.stop_events.shifted(-ld) if ld else r.stop_events
                                        for r in runs])
        idx = [ok_idx[k] for k in ks]
        for name in METRIC_NAMES:
            out[name][idx] = m[name]
        out["steady"][idx] = m["steady"]
    return out


def _end_state(out: dict[str, np.ndarray], i: int, tr: Any, t_cycle: float,
               sample_dt: float) -> None:
    """Run ``i``'s state at the last sample at or before the end of its last simulated
    cycle, run time ``t_cycle`` (where the next UP command starts), its spool position
    there and how long before ``t_cycle`` that sample lies."""
    k = min(math.floor(t_cycle / sample_dt + 1e-9), len(tr.t) - 1)
    out["y_end"][i] = (tr.z[k], tr.v[k], tr.p_lower[k], tr.p_upper[k])
    out["spool_end"][i] = tr.spool[k]
    out["t_before_end"][i] = t_cycle - tr.t[k]


def _empty_result(n: int, keep_state: bool = False) -> dict[str, np.ndarray]:
    """Metric arrays for n runs, NaN (steady -1) until a run fills them."""
    out: dict[str, np.ndarray] = {k: np.full(n, np.nan) for k in METRIC_NAMES}
    out["steady"] = np.full(n, -1, dtype=np.int64)
    out["success"] = np.zeros(n, dtype=bool)
    out["message"] = np.full(n, "", dtype=object)
    if keep_state:
        out["y_end"] = np.full((n, 4), np.nan)
        out["spool_end"] = np.full(n, np.nan)
        out["t_before_end"] = np.full(n, np.nan)
    return out


def _resolve_executor(executor: Any) -> Executor | None:
    if executor is None:
        return None
    if hasattr(executor, "get_executor") and not isinstance(executor, Executor):
        return executor.get_executor()  # a dask.distributed.Client
    if isinstance(executor, Executor) or hasattr(executor, "submit"):
        return executor
    raise TypeError(f"executor must be a concurrent.futures.Executor or a dask Client, got "
                    f"{type(executor).__name__}")


def run_grid(params: list[Params], *, dt: float = DEFAULT_DT, sample_dt: float = 1e-3,
             n_cycles: int = 12, n_measure: int = 5, fps: float = 1000.0,
             threads: int | None = None, executor: Any = None, progress: bool | None = None,
             chunk_size: int | None = None, desc: str = "jbr", y0: Any = None,
             lead: Any = None, keep_state: bool = False) -> dict[str, np.ndarray]:
    """Metrics of a flat list of parameter sets, in chunks (locally or on ``executor``).

    Each run simulates ``n_cycles + 1`` cycles and measures the last ``n_measure`` of
    the first ``n_cycles`` (MODEL.md §9). Returns metric name -> array (NaN where the
    run failed), ``steady`` (codes of ``STEADY_CLASSES``, -1 where the run failed),
    ``success`` and ``message`` (why a run failed; empty where it succeeded).

    Continuing runs: ``y0`` (rows of z m, v m/s, p_lower Pa, p_upper Pa, one per run)
    starts each run from that state instead of MODEL.md §7's rest state
    (:func:`jbr.simulate_batch`), and ``lead`` (s, per run, default 0) says how long
    before a cycle boundary that state was taken: the run's valve schedule is delayed
    by ``lead`` (every spool motion waits that much longer, as ``valve_dead_time``
    does), it runs ``lead`` longer, and its metrics are taken on the cycles' clock
    (t − lead), so a run continued from a state taken off the boundary has the cycles
    of the run it continues. With ``keep_state`` the result also has, per run,
    ``y_end`` (n × 4: the state at the last output sample at or before the end of the
    last simulated cycle, where the next UP command is due), ``spool_end`` (the spool
    position there, m; a continuation from it is faithful when it is 0, the spool at
    rest where MODEL.md §7 starts it) and ``t_before_end`` (how long before the end of
    the cycle that sample lies, s, below ``sample_dt``: the next ``lead``). The state
    holds z, v and the chamber pressures only: a rig with supply droop (p_s) or the
    tube delay (a history of the valve flow) is not continued faithfully by it.
    """
    if int(n_cycles) != n_cycles or n_cycles < 1:
        raise ValueError(f"n_cycles={n_cycles!r}: sweeps need a whole number of cycles >= 1")
    if not 1 <= n_measure <= n_cycles:
        raise ValueError(f"n_measure={n_measure!r}: must be in [1, n_cycles={n_cycles}]")
    n = len(params)
    if y0 is not None:
        y0 = np.asarray(y0, dtype=float)
        if y0.shape != (n, 4):
            raise ValueError(f"y0 has shape {y0.shape}; allowed: ({n}, 4), one row of "
                             "(z m, v m/s, p_lower Pa, p_upper Pa) per run")
    if lead is not None:
        lead = np.asarray(lead, dtype=float)
        bad = ~(np.isfinite(lead) & (lead >= 0)) if lead.shape == (n,) else None
        if bad is None or bad.any():
            what = (f"shape {lead.shape}" if bad is None else
                    f"lead={float(lead[bad][0])!r} s at run {int(np.flatnonzero(bad)[0])}")
            raise ValueError(f"{what}; allowed: ({n},) times >= 0 s, one per run")
    ex = _resolve_executor(executor)
    if chunk_size is None:
        chunk_size = 128 if ex is None else 64
    if int(chunk_size) != chunk_size or chunk_size < 1:
        raise ValueError(f"chunk_size={chunk_size!r}: must be a positive integer")
    out = _empty_result(n, keep_state)
    if n == 0:
        return out
    chunks = [(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]
    est = estimate_seconds(params, n_cycles + 1, dt, threads)
    bar = progress_bar(n, desc, "run", progress, long=est > 2.0)
    args = (dt, sample_dt, int(n_cycles), n_measure, fps)

    def cont(a: int, b: int) -> tuple[np.ndarray | None, np.ndarray | None, bool]:
        return (None if y0 is None else y0[a:b], None if lead is None else lead[a:b],
                keep_state)

    try:
        if ex is None:
            for a, b in chunks:
                _store(out, a, _chunk_metrics(params[a:b], *args, threads, *cont(a, b)))
                bar.update(b - a)
        else:
            futs: dict[Future, tuple[int, int]] = {
                ex.submit(_chunk_metrics, params[a:b], *args, None, *cont(a, b)): (a, b)
                for a, b in chunks}
            for fut in as_completed(futs):
                a, b = futs[fut]
                _store(out, a, fut.result())
                bar.update(b - a)
    finally:
        bar.close()
    return out


def _store(out: dict[str, np.ndarray], a: int, part: dict[str, np.ndarray]) -> None:
    for k, v in part.items():
        out[k][a:a + len(v)] = v


def sweep(base: Params | None = None, *, threads: int | None = None, executor: Any = None,
          progress: bool | None = None, dt: float = DEFAULT_DT, sample_dt: float = 1e-3,
          n_cycles: int = 12, n_measure: int = 5, fps: float = 1000.0,
          chunk_size: int | None = None, **axes: Iterable[Any]):
    """Simulate the cartesian product of parameter axes and reduce it to §9 metrics.

    Parameters
    ----------
    base : Params, optional
        The rig and the values of every field not swept (default ``Params()``).
    threads : int, optional
        Kernel threads per chunk (default: all cores). Results do not depend on it.
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Run the chunks there (e.g. ``client`` or ``client.get_executor()``) instead of
        in this process; results are identical to the local run.
    progress : bool, optional
        Show a tqdm bar; default: when on a terminal and the sweep takes more than a
        moment.
    dt, sample_dt, n_cycles, n_measure, fps
        Integration step (s), output interval (s), simulated cycles, cycles averaged by
        the metrics, and the camera frame rate of the acceleration estimator (Hz).
    chunk_size : int, optional
        Runs per kernel call / task (default 128 locally, 64 on an executor).
    **axes
        ``field=values`` for any Params field, SI units (``p_feed`` is gauge Pa; use
        ``jbr.psig``), e.g. ``p_feed=jbr.psig(np.arange(15, 46)), frequency=[3, 5, 8]``.

    Returns
    -------
    xarray.Dataset
        One dimension per axis (in the order given), data variables ``a_up, a_down,
        a_mix`` (m/s²), ``amplitude, z_mean`` (m), ``success`` and ``message``; the
        metrics are NaN exactly where ``success`` is False, and ``message`` says why
        (a dt that cannot be stable there, or a blow-up and when). The base Params, the package version and
        the integration settings are in ``attrs``.
    """
    base = Params() if base is None else base
    ax = check_axes(base, axes)
    names = list(ax)
    shape = tuple(len(v) for v in ax.values())
    combos = itertools.product(*(v.tolist() for v in ax.values()))
    plist = []
    for values in combos:
        change = dict(zip(names, values))
        try:
            plist.append(base.replace(**change))
        except ValueError as exc:
            raise ValueError(f"sweep point {change}: {exc}") from None
    t0 = time.perf_counter()
    res = run_grid(plist, dt=dt, sample_dt=sample_dt, n_cycles=n_cycles, n_measure=n_measure,
                   fps=fps, threads=threads, executor=executor, progress=progress,
                   chunk_size=chunk_size, desc="jbr sweep")
    elapsed = time.perf_counter() - t0
    return _dataset(base, ax, shape, res, dict(dt=dt, sample_dt=sample_dt, n_cycles=n_cycles,
                                                n_measure=n_measure, fps=fps,
                                                elapsed_s=elapsed, n_simulations=len(plist)))


def axis_coord(name: str, values: np.ndarray) -> tuple[str, np.ndarray, dict[str, Any]]:
    """An xarray coordinate for a Params-field axis: SI values, units, lab units."""
    unit, factor = lab_units(name)
    attrs = {"units": FIELDS[name].metadata.get("unit", "-"), "lab_units": unit,
             "si_per_lab_unit": factor, "long_name": FIELDS[name].metadata.get("doc", name)}
    return (name, values, attrs)


def provenance(base: Params, settings: Mapping[str, Any]) -> dict[str, Any]:
    from ._version import __version__

    attrs = {"jbr_version": __version__, "base_params": base.to_json(),
             "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
             "model": "MODEL.md v2 (Cai 2018 / Richer & Hurmuzlu 2000)"}
    attrs.update({k: v for k, v in settings.items()})
    return attrs


def _dataset(base: Params, ax: Mapping[str, np.ndarray], shape: tuple[int, ...],
             res: Mapping[str, np.ndarray], settings: Mapping[str, Any]):
    import xarray as xr

    dims = list(ax)
    data = metric_variables(dims, shape, res)
    data["success"] = (dims, res["success"].reshape(shape),
                       {"long_name": "run integrated without numerical failure"})
    data["message"] = (dims, res["message"].astype(str).reshape(shape),
                       {"long_name": "why the run failed (empty where it succeeded)"})
    coords = {n: axis_coord(n, v) for n, v in ax.items()}
    return xr.Dataset(data, coords=coords, attrs=provenance(base, settings))


def metric_variables(dims: Sequence[str], shape: tuple[int, ...], res: Mapping[str, Any],
                     suffix: str = "", where: str = "") -> dict[str, Any]:
    """The §9 metrics of a result of :func:`run_grid` as Dataset variables (units and
    long names in attrs, the steady class as its label), named ``<metric><suffix>``."""
    data: dict[str, Any] = {}
    for k in METRIC_NAMES:
        data[k + suffix] = (dims, np.asarray(res[k], dtype=float).reshape(shape),
                            {"units": METRIC_UNITS[k], "long_name": METRIC_DOCS[k] + where})
    labels = np.array([*list(STEADY_CLASSES), ""], dtype=object)
    data["steady" + suffix] = (dims, labels[np.asarray(res["steady"])].astype(str).reshape(shape),
                               {"long_name": "steady-state class (periodic, period-2, "
                                             "unsettled; empty: run failed)" + where})
    return data
