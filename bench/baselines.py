"""The base JBR piston model written the way a Python user would, for bench_engine.py.

Written from MODEL.md §1-§7 alone (no §8 effects, no flow table), independently of the
C++ kernel: the closed-form spool (§3), the Table 3-2 passages, the circular-segment
valve area capped by the tube (eq. 3-11, 3-12), the port local resistance and the
series path area (§5), the nozzle flow law of eq. 3-7 with its linear tail computed
exactly (§4.1), the tube attenuation (eq. 3-20 to 3-23), the virtual tube, the
polytropic chambers (§6) and the piston with friction and end stops (§7).

One source, two baselines: every physics function is plain Python decorated with
``numba.extending.register_jitable``, so it runs as ordinary Python when SciPy calls it
and is compiled when the numba RK4 loops call it.

- :func:`simulate_numba` / :func:`simulate_numba_batch`: classical fixed-step RK4 in an
  ``@njit`` loop (the batch is a ``numba.prange`` loop over runs, ``parallel=True``,
  on numba's default threading layer).
- :func:`simulate_scipy`: ``scipy.integrate.solve_ivp`` on the Python RHS, RK45 at
  ``rtol=1e-6`` and the default ``atol=1e-6`` (SI units: 1 µm, 1 µm/s, 1e-6 Pa).

Both return a dict of 1-D arrays t, z, v, a, p_lower, p_upper on the sample grid of
``jbr.simulate`` (every ``sample_dt`` from t = 0; ``a`` is the model acceleration, stop
force included, at the sampled state).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

# §1 constants
GAMMA = 1.4
R_AIR = 287.0  # J/(kg K)
G_ACC = 9.81  # m/s^2
MU_AIR = 1.81e-5  # Pa s
C1 = math.sqrt(GAMMA / R_AIR * (2.0 / (GAMMA + 1.0)) ** ((GAMMA + 1.0) / (GAMMA - 1.0)))
C2 = math.sqrt(2.0 * GAMMA / (R_AIR * (GAMMA - 1.0)))
OMEGA = (2.0 / (GAMMA + 1.0)) ** (GAMMA / (GAMMA - 1.0))  # eq. 3-6c

# Per-run constants, computed once per parameter set (a user hoists these too).
CONST_NAMES = (
    "p_in", "p_atm", "T", "sqrt_T", "RT", "period", "t_up", "M", "A_L", "A_U", "A_r",
    "V_dead", "z0_lower", "z0_upper", "stroke", "A_t", "A_eq", "Rh", "cf", "r_lin",
    "psi_lin", "tube_d", "tube_lc", "fric_beta", "fric_alpha", "v_eps", "k_in", "k_out",
    "k_vol", "stop_k", "stop_c", "travel", "a_s",
)
(P_IN, P_ATM, T_GAS, SQRT_T, RT, PERIOD, T_UP, MASS, A_L, A_U, A_R, V_DEAD, Z0_L, Z0_U,
 STROKE, A_T, A_EQ, RH, CF, R_LIN, PSI_LIN, TUBE_D, TUBE_LC, BETA, ALPHA, V_EPS, K_IN,
 K_OUT, K_VOL, STOP_K, STOP_C, TRAVEL, A_S) = range(len(CONST_NAMES))


@register_jitable
def psi_exact(r, r_lin, psi_lin):
    """Flow function ψ(r) of eq. 3-7 with the linear tail above r_lin (§4.1)."""
    if r <= OMEGA:
        return C1
    if r <= r_lin:
        return C2 * r ** (1.0 / GAMMA) * math.sqrt(1.0 - r ** ((GAMMA - 1.0) / GAMMA))
    return psi_lin * (1.0 - r) / (1.0 - r_lin)


def constants(p) -> np.ndarray:
    """The per-run constant vector (order of CONST_NAMES) of a ``jbr.Params``."""
    if p.flow_law != "nozzle":
        raise ValueError("the baselines implement the nozzle law only")
    a_l = math.pi * p.bore**2 / 4.0
    a_r = p.n_rods * math.pi * p.rod_d**2 / 4.0
    a_t = math.pi * p.tube_d**2 / 4.0
    a_port = math.pi * p.port_d**2 / 4.0
    zeta = 0.5 * (1.0 - a_port / a_t) + (1.0 - a_port / a_l) ** 2  # Tables 3-5, 3-6
    r_lin = p.r_lin
    psi_lin = psi_exact(r_lin, 2.0, 0.0) if r_lin < 1.0 else 0.0
    c = {
        "p_in": p.p_atm + p.p_feed, "p_atm": p.p_atm, "T": p.T, "sqrt_T": math.sqrt(p.T),
        "RT": R_AIR * p.T, "period": 1.0 / p.frequency, "t_up": p.duty / p.frequency,
        "M": p.m_piston + p.m_load, "A_L": a_l, "A_U": a_l - a_r, "A_r": a_r,
        "V_dead": a_t * (p.tube_l + p.lv),  # virtual tube, eq. 3-1
        "z0_lower": p.z0_lower, "z0_upper": p.z0_upper, "stroke": p.stroke, "A_t": a_t,
        "A_eq": a_port / math.sqrt(zeta), "Rh": p.valve_rh, "cf": p.cf, "r_lin": r_lin,
        "psi_lin": psi_lin, "tube_d": p.tube_d,
        "tube_lc": p.tube_l / math.sqrt(GAMMA * R_AIR * p.T),
        "fric_beta": p.fric_beta, "fric_alpha": p.fric_alpha, "v_eps": p.v_eps,
        "k_in": p.k_in, "k_out": p.k_out, "k_vol": p.k_vol, "stop_k": p.stop_k,
        "stop_c": p.stop_c, "travel": p.spool_travel,
        "a_s": 2.0 * p.spool_travel / p.spool_time**2,  # eq. 3-9
    }
    return np.array([c[n] for n in CONST_NAMES])


def spool_edges(c: np.ndarray, t_end: float) -> np.ndarray:
    """Spool position (m) at every command change up to past t_end (§3, eq. 3-9, 3-10).

    Edge j is at s_j = (j // 2)·period + (j % 2)·t_up; even edges command UP. The spool
    is at rest at x = 0 at t = 0; from each edge it moves with constant acceleration
    toward its target, so its position at the next edge is closed-form.
    """
    n = 2 * (int(t_end / c[PERIOD]) + 3)
    xe = np.zeros(n)
    for j in range(n - 1):
        s0 = (j // 2) * c[PERIOD] + (j % 2) * c[T_UP]
        s1 = ((j + 1) // 2) * c[PERIOD] + ((j + 1) % 2) * c[T_UP]
        dx = 0.5 * c[A_S] * (s1 - s0) ** 2
        xe[j + 1] = min(xe[j] + dx, c[TRAVEL]) if j % 2 == 0 else max(xe[j] - dx, 0.0)
    return xe


@register_jitable
def spool(t, c, xe):
    """Spool position x (m) and command (1.0 = UP) at time t (§3)."""
    k = math.floor(t / c[PERIOD])
    s = k * c[PERIOD]
    if t - s < c[T_UP]:
        dx = 0.5 * c[A_S] * (t - s) ** 2
        return min(xe[2 * int(k)] + dx, c[TRAVEL]), 1.0
    s += c[T_UP]
    dx = 0.5 * c[A_S] * (t - s) ** 2
    return max(xe[2 * int(k) + 1] - dx, 0.0), 0.0


@register_jitable
def passages(x):
    """Table 3-2: (mode, xe) of the lower and of the upper passage; mode +1 inflow,
    -1 outflow, 0 closed; xe the effective displacement in m."""
    xm = x * 1e3  # the table is in mm
    if xm < 1.0:
        return -1.0, (6.35 + xm) * 1e-3, 1.0, (6.35 - xm) * 1e-3
    if xm < 6.35:
        return -1.0, (8.35 - xm) * 1e-3, 1.0, (6.35 - xm) * 1e-3
    if xm < 8.35:
        return -1.0, (8.35 - xm) * 1e-3, 0.0, 0.0
    if xm < 8.65:
        return 0.0, 0.0, 0.0, 0.0
    if xm < 10.65:
        return 0.0, 0.0, -1.0, (xm - 8.65) * 1e-3
    if xm < 16.0:
        return 1.0, (xm - 10.65) * 1e-3, -1.0, (xm - 8.65) * 1e-3
    return 1.0, (xm - 10.65) * 1e-3, -1.0, (3.0 * 6.35 + 4.3 - xm) * 1e-3


@register_jitable
def segment_area(h, rh):
    """Uncovered area of a circular port of radius rh at opening h, m² (eq. 3-11, 3-12)."""
    if h <= 0.0:
        return 0.0
    if h >= 2.0 * rh:
        return math.pi * rh * rh
    return rh * rh * math.acos((rh - h) / rh) - (rh - h) * math.sqrt(h * (2.0 * rh - h))


@register_jitable
def path_area(xe, c):
    """Series area of the valve opening and the port's equivalent orifice, m² (§5)."""
    if xe <= 0.0:
        return 0.0
    a_v = min(segment_area(xe, c[RH]), c[A_T])
    if a_v <= 0.0:
        return 0.0
    return 1.0 / math.sqrt(1.0 / (a_v * a_v) + 1.0 / (c[A_EQ] * c[A_EQ]))


@register_jitable
def mass_flow(p1, p2, area, c):
    """G(p1 → p2) through a restriction of area m², kg/s, positive from 1 to 2 (eq. 3-7)."""
    if p1 >= p2:
        pu, pd, sgn = p1, p2, 1.0
    else:
        pu, pd, sgn = p2, p1, -1.0
    return sgn * c[CF] * area * psi_exact(pd / pu, c[R_LIN], c[PSI_LIN]) * pu / c[SQRT_T]


@register_jitable
def chamber_inflow(mode, xe, p_ch, c):
    """Net mass flow into a chamber, kg/s: valve path, then tube attenuation (§5)."""
    if mode == 0.0:
        return 0.0
    area = path_area(xe, c)
    if mode > 0.0:
        g_v = mass_flow(c[P_IN], p_ch, area, c)
    else:
        g_v = -mass_flow(p_ch, c[P_ATM], area, c)
    re = 4.0 * abs(g_v) / (math.pi * c[TUBE_D] * MU_AIR)
    if re < 2300.0:
        r_t = 32.0 * MU_AIR / c[TUBE_D] ** 2
    else:
        r_t = 0.1582 * MU_AIR * re**0.75 / c[TUBE_D] ** 2  # Blasius
    phi = math.exp(-(r_t * c[RT] / (2.0 * p_ch)) * c[TUBE_LC])  # eq. 3-20 to 3-23
    return phi * g_v


@register_jitable
def rhs(t, z, v, p_l, p_u, c, xe):
    """d(z, v, p_L, p_U)/dt of the base model (MODEL.md §3-§7)."""
    x, _ = spool(t, c, xe)
    mode_l, xe_l, mode_u, xe_u = passages(x)
    g_l = chamber_inflow(mode_l, xe_l, p_l, c)
    g_u = chamber_inflow(mode_u, xe_u, p_u, c)
    # §6 chambers (virtual tube in V_dead)
    vol_l = c[A_L] * (c[Z0_L] + z) + c[V_DEAD]
    vol_u = c[A_U] * (c[Z0_U] + c[STROKE] - z) + c[V_DEAD]
    dp_l = (c[RT] / vol_l) * (c[K_IN] * max(g_l, 0.0) - c[K_OUT] * max(-g_l, 0.0)) \
        - c[K_VOL] * (p_l / vol_l) * (c[A_L] * v)
    dp_u = (c[RT] / vol_u) * (c[K_IN] * max(g_u, 0.0) - c[K_OUT] * max(-g_u, 0.0)) \
        - c[K_VOL] * (p_u / vol_u) * (-c[A_U] * v)
    # §7 piston
    f_f = c[BETA] * abs(v) ** c[ALPHA] * math.tanh(v / c[V_EPS])
    if z < 0.0:
        f_stop = max(0.0, -c[STOP_K] * z - c[STOP_C] * v)
    elif z > c[STROKE]:
        f_stop = min(0.0, -c[STOP_K] * (z - c[STROKE]) - c[STOP_C] * v)
    else:
        f_stop = 0.0
    acc = (p_l * c[A_L] - p_u * c[A_U] - c[P_ATM] * c[A_R] - c[MASS] * G_ACC - f_f
           + f_stop) / c[MASS]
    return v, acc, dp_l, dp_u


# ----------------------------------------------------------------------------- numba RK4
@numba.njit
def rk4_run(c, xe, dt, every, n_samples, out):
    """Classical RK4 from the §7 initial state; out[:, i] = (z, v, a, p_L, p_U) at
    sample i (every ``every`` steps)."""
    z, v, p_l, p_u = 0.0, 0.0, c[P_ATM], c[P_ATM]
    n_steps = (n_samples - 1) * every
    h2 = 0.5 * dt
    for n in range(n_steps + 1):
        t = n * dt
        k1 = rhs(t, z, v, p_l, p_u, c, xe)
        if n % every == 0:
            i = n // every
            out[0, i] = z
            out[1, i] = v
            out[2, i] = k1[1]
            out[3, i] = p_l
            out[4, i] = p_u
        if n == n_steps:
            break
        k2 = rhs(t + h2, z + h2 * k1[0], v + h2 * k1[1], p_l + h2 * k1[2],
                 p_u + h2 * k1[3], c, xe)
        k3 = rhs(t + h2, z + h2 * k2[0], v + h2 * k2[1], p_l + h2 * k2[2],
                 p_u + h2 * k2[3], c, xe)
        k4 = rhs(t + dt, z + dt * k3[0], v + dt * k3[1], p_l + dt * k3[2],
                 p_u + dt * k3[3], c, xe)
        z += dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        v += dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        p_l += dt / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        p_u += dt / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])


@numba.njit(parallel=True)
def rk4_batch(cs, xes, dt, every, n_samples, out):
    """rk4_run over the runs of a batch, one ``prange`` iteration per run."""
    for r in numba.prange(cs.shape[0]):
        rk4_run(cs[r], xes[r], dt, every, n_samples, out[r])


def _grid(p, t_end, dt, sample_dt, n_cycles):
    t_end = n_cycles / p.frequency if t_end is None else t_end
    every = round(sample_dt / dt)
    n_samples = math.ceil(t_end / sample_dt - 1e-9) + 1  # as jbr.simulate
    return every, n_samples, (n_samples - 1) * every * dt


def _as_dict(t, out):
    return dict(t=t, z=out[0], v=out[1], a=out[2], p_lower=out[3], p_upper=out[4])


def simulate_numba(p, t_end=None, dt=2e-5, sample_dt=1e-3, n_cycles=12):
    """One run of the numba RK4 baseline; dict of sampled arrays (see module doc)."""
    every, n_samples, t_last = _grid(p, t_end, dt, sample_dt, n_cycles)
    c = constants(p)
    xe = spool_edges(c, t_last + dt)
    out = np.empty((5, n_samples))
    rk4_run(c, xe, dt, every, n_samples, out)
    return _as_dict(np.arange(n_samples) * (every * dt), out)


def simulate_numba_batch(params, t_end=None, dt=2e-5, sample_dt=1e-3, n_cycles=12,
                         threads=None):
    """A batch of runs with the same sample grid (that of params[0]) in a numba prange
    loop over ``threads`` threads (default: numba's default, all cores)."""
    every, n_samples, t_last = _grid(params[0], t_end, dt, sample_dt, n_cycles)
    cs = np.array([constants(p) for p in params])
    xes = np.array([spool_edges(c, t_last + dt) for c in cs])
    out = np.empty((len(params), 5, n_samples))
    old = numba.get_num_threads()
    numba.set_num_threads(threads or numba.config.NUMBA_NUM_THREADS)
    try:
        rk4_batch(cs, xes, dt, every, n_samples, out)
    finally:
        numba.set_num_threads(old)
    t = np.arange(n_samples) * (every * dt)
    return [_as_dict(t, o) for o in out]


# ----------------------------------------------------------------------------- SciPy
def simulate_scipy(p, t_end=None, sample_dt=1e-3, n_cycles=12, rtol=1e-6, atol=1e-6,
                   method="RK45"):
    """``solve_ivp`` on the plain-Python RHS, sampled at ``sample_dt`` (t_eval).

    Returns the sampled dict plus ``nfev`` and ``nsteps`` (accepted steps, estimated
    from nfev for RK45: 6 evaluations per step, rejected steps included).
    """
    from scipy.integrate import solve_ivp

    t_end = n_cycles / p.frequency if t_end is None else t_end
    n_samples = math.ceil(t_end / sample_dt - 1e-9) + 1
    t_eval = np.arange(n_samples) * sample_dt
    c = constants(p).tolist()  # Python floats: list indexing is the fast path here
    xe = spool_edges(np.asarray(c), t_eval[-1]).tolist()

    def fun(t, y):
        z, v, p_l, p_u = y
        return rhs(t, z, v, p_l, p_u, c, xe)

    sol = solve_ivp(fun, (0.0, t_eval[-1]), [0.0, 0.0, p.p_atm, p.p_atm], method=method,
                    t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    z, v, p_l, p_u = sol.y
    a = np.array([rhs(t, *y, c, xe)[1] for t, y in zip(sol.t, sol.y.T)])
    res = dict(t=sol.t, z=z, v=v, a=a, p_lower=p_l, p_upper=p_u)
    res["nfev"] = sol.nfev
    return res
