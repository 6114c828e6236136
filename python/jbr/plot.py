"""Plots (matplotlib): trajectories, sweeps and the operating map. Lab units at the edge:
mm, psig, kPa."""

from __future__ import annotations

from typing import Any

import numpy as np

from .params import PSI

__all__ = ["trajectory"]


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _shade_up(ax: Any, t: np.ndarray, command: np.ndarray) -> None:
    """Shade the intervals where the command is UP."""
    up = np.asarray(command) > 0.5
    if not up.any():
        return
    edges = np.flatnonzero(np.diff(up.astype(int)))
    starts = [0] if up[0] else []
    starts += [i + 1 for i in edges if not up[i]]
    stops = [i + 1 for i in edges if up[i]]
    if len(stops) < len(starts):
        stops.append(len(t) - 1)
    for a, b in zip(starts, stops):
        ax.axvspan(t[a], t[b], color="tab:orange", alpha=0.12, lw=0)


def trajectory(traj: Any, axes: Any = None, label: str | None = None) -> Any:
    """z (mm), chamber pressures (psig) and acceleration (m/s²) against time, with the
    UP command shaded. Returns the matplotlib Figure."""
    plt = _plt()
    if axes is None:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    else:
        fig = axes[0].figure
    t = traj.t
    p_atm = traj.params.p_atm
    axes[0].plot(t, traj.z * 1e3, label=label or "z")
    axes[0].set_ylabel("z (mm)")
    axes[1].plot(t, (traj.p_lower - p_atm) / PSI, label="p_lower")
    axes[1].plot(t, (traj.p_upper - p_atm) / PSI, label="p_upper")
    if getattr(traj, "p_supply", None) is not None:
        axes[1].plot(t, (traj.p_supply - p_atm) / PSI, label="p_supply", ls="--")
    axes[1].set_ylabel("pressure (psig)")
    axes[1].legend(loc="upper right", fontsize="small")
    axes[2].plot(t, traj.a, lw=0.8)
    axes[2].set_ylabel("a (m/s²)")
    axes[2].set_xlabel("t (s)")
    cmd = getattr(traj, "command", None)
    if cmd is not None:
        for ax in axes:
            _shade_up(ax, t, cmd)
    p = traj.params
    axes[0].set_title(f"p_feed = {p.p_feed / PSI:.3g} psig, f = {p.frequency:g} Hz, "
                      f"m_load = {p.m_load:g} kg (UP command shaded)")
    return fig
