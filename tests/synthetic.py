"""Synthetic measurements made by the engine, with the corruption of a real rig:
positions rounded to 0.8 mm (1.25 px/mm video), 0.5 kPa pressure noise, a 2 ms
first-order transducer lag and a sub-frame camera offset."""

from __future__ import annotations

import numpy as np

import jbr
from jbr.observe import Observation, observe

OPERATING_POINTS = [
    dict(p_feed=jbr.psig(25), frequency=5.3, m_load=3.951),
    dict(p_feed=jbr.psig(35), frequency=7.0, m_load=3.0),
    dict(p_feed=jbr.psig(45), frequency=4.0, m_load=6.0),
    dict(p_feed=jbr.psig(30), frequency=6.0, m_load=5.0),
    dict(p_feed=jbr.psig(50), frequency=8.0, m_load=2.5),
    dict(p_feed=jbr.psig(20), frequency=4.5, m_load=2.0),
]
TRUE_RIG = jbr.Params(cf=0.65, lv=0.9, fric_beta=45.0, fric_alpha=1.15)


def make_runs(rig: jbr.Params = TRUE_RIG, points=OPERATING_POINTS[:4], *, n_cycles: int = 6,
              seed: int = 0, z_step: float = 0.8e-3, p_noise: float = 500.0,
              lag: float = 2e-3, time_offset: float | None = 0.0, fps: float = 1000.0,
              pressures: bool = True) -> list[jbr.Measurement]:
    """One Measurement per operating point; time_offset=None draws one per run in
    [-1, 1] frame."""
    rng = np.random.default_rng(seed)
    plist = [rig.replace(**op) for op in points]
    t_end = [n_cycles / p.frequency for p in plist]
    sims = jbr.simulate_batch(plist, t_end=[t + 0.01 for t in t_end], sample_dt=2e-4, throw=True)
    runs = []
    for k, (p, tr, te) in enumerate(zip(plist, sims, t_end)):
        t = np.arange(0.0, te, 1.0 / fps)
        off = rng.uniform(-1, 1) / fps if time_offset is None else time_offset
        y = observe(tr, t, Observation(lag=lag, time_offset=off))
        z = np.round(y["z"] / z_step) * z_step if z_step else y["z"]
        kw = {}
        if pressures:
            kw = dict(p_lower=y["p_lower"] + rng.normal(0, p_noise, t.size),
                      p_upper=y["p_upper"] + rng.normal(0, p_noise, t.size))
        op = {k2: getattr(p, k2) for k2 in ("p_feed", "frequency", "m_load", "duty")}
        runs.append(jbr.Measurement(t, z, params=jbr.Params(**op), name=f"run{k}", **kw))
    return runs


# --- hidden-effect cases for the discrepancy workflow (issue 5) -----------------------
#: One §8 effect per case at a magnitude that matters: the leaks, Coulomb friction and
#: supply droop change a_mix or the amplitude by >= 10 % at these operating points; the
#: delay pair shifts every response by several frames (a pure delay leaves the steady
#: a_mix and amplitude unchanged, so the 10 % rule cannot apply to it).
HIDDEN = {
    "cross_leakage": dict(leak_cross_area=1.5e-6),
    "rod_leakage": dict(leak_rod_area=1.5e-6),
    "valve_dead_time": dict(valve_dead_time=8e-3),
    "coulomb_friction": dict(coulomb_force=12.0),
    "supply_droop": dict(supply_volume=1.5e-4, supply_area=3e-6),
    "tube_delay": dict(tube_delay=True),
}
#: the rig of the tube_delay case has 3 m tubes (transit 8.7 ms); the others the default
LONG_TUBE = dict(tube_l=3.0)


def hidden_case(effect: str | None, *, seed: int = 0, n_points: int = 4, n_cycles: int = 4,
                rig: jbr.Params = TRUE_RIG, extra: dict | None = None):
    """(measurements, base) for the workflow: the truth has ``effect`` (None: nuisances
    only) and non-default empirical parameters; ``base`` is the rig as the user knows it
    (geometry right, empirical parameters at their defaults, no effect)."""
    geometry = LONG_TUBE if effect == "tube_delay" else {}
    truth = rig.replace(**geometry, **(HIDDEN[effect] if effect else {}), **(extra or {}))
    runs = make_runs(truth, OPERATING_POINTS[:n_points], n_cycles=n_cycles, seed=seed,
                     time_offset=None)
    base = jbr.Params(**geometry)
    return runs, base
