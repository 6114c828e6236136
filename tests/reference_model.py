"""An independent, slow reference implementation of the JBR piston model.

Written from ``MODEL.md`` alone (§1-§8 and the trajectory part of §9), in plain
Python/NumPy/SciPy, so that the compiled RK4 kernel can be checked by a second
route. Nothing here is shared with the kernel: the flow function is evaluated
exactly (no table, §4.3), and trajectories come from ``scipy.integrate.solve_ivp``
at tight tolerance, integrated piecewise between the instants where the valve law
has kinks, instead of fixed-step RK4.

Units are SI throughout; pressures are absolute except ``p_feed`` (gauge).
Parameter dictionaries use the ``MODEL.md`` §2 field names (``default_params()``).

Where MODEL.md leaves room, this file reads it as follows:

* ζ of the port (§5, v2) uses each chamber's own piston area: A_L below, A_U above.
* Table 3-2 breakpoints are the table's literal millimetres; they do not scale with
  ``valve_rh`` (only A_seg does).
* Leakage and supply-refill orifices (§8, cf = 1) use the selected ``flow_law`` with
  its ``r_lin`` tail, like the valve paths.
* G⁺/G⁻ of §6 split the *net* flow into a chamber (attenuated valve flow + leaks).
* A command change mid-travel restarts the spool from rest (§3 "starts from rest at
  its current position"); ``valve_dead_time`` also delays the first motion at t = 0.
* ``tube_delay``: G_v(t - τ) is the valve flow computed from the state, spool and
  supply pressure at t - τ; leaks are not delayed, and the supply droop balance uses
  the current (undelayed) G_v of the inflow passage, signed (back-flow refills it).
* Supply droop is isothermal as written: dp_s/dt = (R·T/V_s)·(G_refill - ΣG_v,in).
* Output ``command`` is 1.0 (UP) / 0.0 (DOWN); ``a`` is the acceleration of the
  sampled state (sign of z decides the stop law).

Public API
----------
constants   GAMMA, R_GAS, G_ACC, MU_AIR, OMEGA, C1, C2, RHO0, T0, PSI
flow        psi, mass_flow                         (§4)
valve       segment_area, passages, path_area,     (§3, §5)
            port_zeta, port_area, tube_phi, TABLE_BREAKS
controller  command, SpoolSchedule, spool_position (§3, §8 valve_dead_time)
model       derived, rhs, acceleration             (§5-§8)
solution    solve, rk4_solve, default_params       (§7, §9)
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

# --------------------------------------------------------------------------- §1
GAMMA = 1.4  # heat-capacity ratio of air
R_GAS = 287.0  # J/(kg K)
G_ACC = 9.81  # m/s^2
MU_AIR = 1.81e-5  # Pa s, air viscosity
OMEGA = (2.0 / (GAMMA + 1.0)) ** (GAMMA / (GAMMA - 1.0))  # eq. 3-6c, critical ratio
C1 = math.sqrt(GAMMA / R_GAS
               * (2.0 / (GAMMA + 1.0)) ** ((GAMMA + 1.0) / (GAMMA - 1.0)))  # eq. 3-6a
C2 = math.sqrt(2.0 * GAMMA / (R_GAS * (GAMMA - 1.0)))  # eq. 3-6b
RHO0 = 1.185  # kg/m^3, ISO 6358 reference density (§4.2)
T0 = 293.15  # K, ISO 6358 reference temperature (§4.2)
PSI = 6894.757293168361  # Pa per psi
RE_CRIT = 2300.0  # laminar/turbulent switch of the tube resistance (§5)
#: The state-dependent switches of the RHS, in the order ``_Model.switches`` returns.
SWITCHES = ("re_lower", "re_upper", "inflow_lower", "inflow_upper", "lin_lower",
            "lin_upper", "choke_lower", "choke_upper", "reversal_lower", "reversal_upper",
            "stop_release", "velocity", "reversal_cross", "lin_cross", "choke_cross",
            "reversal_rod", "lin_rod", "choke_rod", "reversal_dlower", "reversal_dupper",
            "lin_dlower", "lin_dupper", "choke_dlower", "choke_dupper")
#: Sub-step ends of a step cut at the friction's reversal (the "velocity" switch) or a
#: valve flow's ("reversal_*"), as fractions: up to 1 of the way to the root, 1 + f of
#: the way from it to the step's end
VEL_CUTS = (0.5, 0.75, 0.875, 1.0, 1.125, 1.25, 1.5, 2.0)
#: The extra sub-step ends after an instant where a passage opens, as fractions of the
#: way to the next end (A_seg grows as (t - t_open)^1.5 there), and before one where a
#: passage closes, of the way from the end before
OPEN_CUTS = (0.125, 0.25, 0.5)
OPEN_CUTS_BEFORE = (0.5, 0.75, 0.875)
#: rk4_kink_solve's equal sub-steps: on a stop, each turns the contact's oscillation
#: (rate √(stop_k/M) + stop_c/2M) by at most CONTACT_THETA rad, and there are at least
#: CONTACT_MIN_SUBSTEPS of them; where the friction
#: turns (|v| < TURN_VEPS·v_eps at a step's start or plain end), TURN_SUBSTEPS of them
#: except where the piston rests on the stop: on the same stop at the step's start and
#: plain end, with the contact oscillation's speed amplitude √(v² + (a/ω)²), ω =
#: √(stop_k/M), below REST_SPEED (m/s) at the start and |v| below it at the end
CONTACT_THETA = 0.07
CONTACT_MIN_SUBSTEPS = 4
REST_SPEED = 1e-3
TURN_VEPS = 8.0
TURN_SUBSTEPS = 8


def default_params() -> dict[str, Any]:
    """The MODEL.md §2 defaults (the thesis' JBR), SI, as a dict of field names."""
    return dict(
        p_feed=25 * PSI, frequency=5.3, duty=0.5, m_load=3.951, m_piston=0.5,
        cf=0.8, lv=0.5, fric_beta=30.0, fric_alpha=1.0,
        bore=0.0508, stroke=0.3048, rod_d=0.00794, n_rods=2,
        z0_lower=0.005, z0_upper=0.005, tube_d=0.009525, tube_l=0.5,
        port_d=0.004, valve_rh=0.00635, spool_travel=0.017, spool_time=0.030,
        k_in=1.4, k_out=1.0, k_vol=1.2, r_lin=0.999, stop_k=5e6, stop_c=2000.0,
        v_eps=1e-3, flow_law="nozzle", iso_b=OMEGA, T=293.15, p_atm=101325.0,
        leak_cross_area=0.0, leak_rod_area=0.0, valve_dead_time=0.0,
        coulomb_force=0.0, supply_volume=0.0, supply_area=0.0, tube_delay=False,
    )


# --------------------------------------------------------------------------- §4
def _psi_mid(r: float, flow_law: str, iso_b: float) -> float:
    """The unlinearised subsonic branch of ψ (eq. 3-7 / §4.2), for r above critical."""
    if flow_law == "nozzle":
        root = math.sqrt(max(0.0, 1.0 - r ** ((GAMMA - 1.0) / GAMMA)))
        return C2 * r ** (1.0 / GAMMA) * root
    s = (r - iso_b) / (1.0 - iso_b)
    return C1 * math.sqrt(max(0.0, 1.0 - s * s))


def psi(r: float, flow_law: str = "nozzle", r_lin: float = 0.999,
        iso_b: float = OMEGA) -> float:
    """Flow function ψ(r) of MODEL.md §4, evaluated exactly, in s·√K/m.

    ``G = sign(p1 - p2)·cf·A·ψ(r)·pu/√T`` with ``r = pd/pu`` (§4.1). For
    ``flow_law="iso6358"`` the ISO law (§4.2) is written in the same form: with the
    sonic conductance ``C = cf·A·C1/(ρ0·√T0)``, ``ρ0·C·pu·√(T0/T) = cf·A·C1·pu/√T``,
    so ψ_iso(r) = C1·(1 for r ≤ b; √(1 - ((r - b)/(1 - b))²) above).

    Both laws are linearised above ``r_lin``: ψ(r) = ψ(r_lin)·(1 - r)/(1 - r_lin).
    """
    r = float(r)
    if not 0.0 <= r <= 1.0:
        raise ValueError(f"pressure ratio r={r!r} must be in [0, 1]")
    if flow_law not in ("nozzle", "iso6358"):
        raise ValueError(f"flow_law={flow_law!r}")
    crit = OMEGA if flow_law == "nozzle" else float(iso_b)
    if r <= crit:
        return C1  # choked, eq. 3-7a
    if r <= r_lin:
        return _psi_mid(r, flow_law, iso_b)  # eq. 3-7b / ISO ellipse
    return _psi_mid(r_lin, flow_law, iso_b) * (1.0 - r) / (1.0 - r_lin)  # §4 tail


def mass_flow(p1: float, p2: float, cf_area: float, T: float, flow_law: str = "nozzle",
              r_lin: float = 0.999, iso_b: float = OMEGA) -> float:
    """Signed mass flow G(p1 → p2), kg/s, positive from 1 to 2 (MODEL.md §4).

    ``cf_area`` is cf·A (m²); pressures absolute (Pa); T in K.
    """
    if p1 == p2:
        return 0.0
    if p1 > p2:
        return cf_area * psi(p2 / p1, flow_law, r_lin, iso_b) * p1 / math.sqrt(T)
    return -cf_area * psi(p1 / p2, flow_law, r_lin, iso_b) * p2 / math.sqrt(T)


# --------------------------------------------------------------------------- §3, §5
def segment_area(h: float, rh: float) -> float:
    """Uncovered area of a circular port of radius ``rh`` at spool opening ``h`` (m²).

    Circular segment, eq. 3-11/3-12:
    A = Rh²·acos((Rh - h)/Rh) - (Rh - h)·√(h(2Rh - h)) for 0 < h < 2Rh,
    0 for h ≤ 0, πRh² for h ≥ 2Rh.
    """
    if h <= 0.0:
        return 0.0
    if h >= 2.0 * rh:
        return math.pi * rh * rh
    if h > rh:  # the complement of the segment of height 2Rh - h
        return math.pi * rh * rh - segment_area(2.0 * rh - h, rh)
    # Same formula with a = acos((Rh - h)/Rh) = 2·asin(√(h/2Rh)):
    # A = Rh²·(a - sin(2a)/2); for small a its series avoids the cancellation.
    a = 2.0 * math.asin(math.sqrt(h / (2.0 * rh)))
    if a < 0.05:
        a2 = a * a
        w = a * a2 * (2.0 / 3 - a2 * (2.0 / 15 - a2 * (4.0 / 315 - a2 * (2.0 / 2835))))
    else:
        w = a - 0.5 * math.sin(2.0 * a)
    return rh * rh * w


#: Spool positions (m) where Table 3-2 changes row.
TABLE_BREAKS = (1e-3, 6.35e-3, 8.35e-3, 8.65e-3, 10.65e-3, 16e-3)

# Table 3-2 as rows (x_lo, x_hi, left_mode, (a, b), right_mode, (a, b)), xe = a + b·x.
_ROWS = (
    (0.0, 1e-3, "out", (6.35e-3, 1.0), "in", (6.35e-3, -1.0)),
    (1e-3, 6.35e-3, "out", (8.35e-3, -1.0), "in", (6.35e-3, -1.0)),
    (6.35e-3, 8.35e-3, "out", (8.35e-3, -1.0), "closed", (0.0, 0.0)),
    (8.35e-3, 8.65e-3, "closed", (0.0, 0.0), "closed", (0.0, 0.0)),
    (8.65e-3, 10.65e-3, "closed", (0.0, 0.0), "out", (-8.65e-3, 1.0)),
    (10.65e-3, 16e-3, "in", (-10.65e-3, 1.0), "out", (-8.65e-3, 1.0)),
    (16e-3, math.inf, "in", (-10.65e-3, 1.0), "out", (3 * 6.35e-3 + 4.3e-3, -1.0)),
)


def passages(x: float) -> tuple[str, float, str, float]:
    """Table 3-2: spool position x (m) -> (left_mode, xeL, right_mode, xeU).

    "left" is the lower chamber, "right" the upper; modes are ``"in"`` (supply →
    chamber), ``"out"`` (chamber → atmosphere) or ``"closed"``; xe in m (0 when
    closed). Rows are half-open ``[lo, hi)`` as in MODEL.md §3; the last row is
    used for every x ≥ 16 mm. The breakpoints are the table's literal millimetres.
    """
    for _lo, hi, lm, (la, lb), rm, (ra, rb) in _ROWS:
        if x < hi:
            xel = la + lb * x if lm != "closed" else 0.0
            xeu = ra + rb * x if rm != "closed" else 0.0
            return lm, xel, rm, xeu
    raise AssertionError("unreachable")  # pragma: no cover


def port_zeta(p: Mapping[str, Any], chamber: str = "lower") -> float:
    """Port local-resistance coefficient ζ (Tables 3-5, 3-6; MODEL.md §5), referenced
    to the port velocity: 0.5(1 - A_port/A_t) + (1 - A_port/A_i)², A_i = A_L for the
    lower chamber and A_U = A_L - A_r for the upper."""
    a_t = math.pi * p["tube_d"] ** 2 / 4
    a_i = math.pi * p["bore"] ** 2 / 4
    if chamber == "upper":
        a_i -= p["n_rods"] * math.pi * p["rod_d"] ** 2 / 4
    elif chamber != "lower":
        raise ValueError(f"chamber={chamber!r}")
    a_port = math.pi * p["port_d"] ** 2 / 4
    return 0.5 * (1.0 - a_port / a_t) + (1.0 - a_port / a_i) ** 2


def port_area(p: Mapping[str, Any], chamber: str = "lower") -> float:
    """Equivalent orifice of a cylinder port, A_eq = A_port/√ζ (m², MODEL.md §5)."""
    return math.pi * p["port_d"] ** 2 / 4 / math.sqrt(port_zeta(p, chamber))


def path_area(mode: str, xe: float, p: Mapping[str, Any], chamber: str = "lower") -> float:
    """Area of the valve-to-chamber path (m², MODEL.md §5).

    A_v = min(A_seg(xe), A_t) (eq. 3-11/12 capped by the tube); the open path is the
    series combination (A_v⁻² + A_eq⁻²)^(-1/2); 0 when the passage is closed or A_v = 0.
    """
    if mode == "closed":
        return 0.0
    a_t = math.pi * p["tube_d"] ** 2 / 4
    a_v = min(segment_area(xe, p["valve_rh"]), a_t)
    if a_v <= 0.0:
        return 0.0
    a_eq = port_area(p, chamber)
    return 1.0 / math.sqrt(a_v ** -2 + a_eq ** -2)


def tube_phi(g_v: float, p_ch: float, p: Mapping[str, Any]) -> float:
    """Tube attenuation φ (eq. 3-20..3-23, MODEL.md §5) for valve flow ``g_v`` (kg/s)
    reaching a chamber at pressure ``p_ch`` (Pa).

    φ = exp(-(R_t·R·T/(2 p_ch))·(tube_l/c)), Re = 4|G_v|/(π·tube_d·μ),
    R_t = 32μ/d² (Re < 2300) else 0.1582·μ·Re^(3/4)/d² (Blasius).
    """
    d = p["tube_d"]
    re = 4.0 * abs(g_v) / (math.pi * d * MU_AIR)
    if re < RE_CRIT:
        r_t = 32.0 * MU_AIR / d ** 2  # laminar, eq. 3-22
    else:
        r_t = 0.1582 * MU_AIR * re ** 0.75 / d ** 2  # Blasius, eq. 3-23
    c = math.sqrt(GAMMA * R_GAS * p["T"])
    return math.exp(-(r_t * R_GAS * p["T"] / (2.0 * p_ch)) * (p["tube_l"] / c))


def command(t: float, p: Mapping[str, Any]) -> int:
    """Controller command u(t) (§3): 1 (UP) while (t mod 1/f) < duty/f, else 0."""
    period = 1.0 / p["frequency"]
    phase = t - math.floor(t / period) * period
    return 1 if phase < p["duty"] * period else 0


class SpoolSchedule:
    """Closed-form spool position x(t) over [0, t_end] (§3 eq. 3-9/3-10, §8 dead time).

    The command changes at s_k (UP at k/f, DOWN at (k + duty)/f). Each change starts a
    motion at s_k + valve_dead_time from rest, at the position x_k reached then, with
    constant acceleration a_s = 2·travel/spool_time² toward its target (travel for
    UP, 0 for DOWN): x = clip(x_k ± a_s (t - t_k)²/2, 0, travel). A later motion that
    starts mid-travel restarts the law from the position reached (from rest).
    """

    def __init__(self, p: Mapping[str, Any], t_end: float) -> None:
        self.travel = float(p["spool_travel"])
        self.a_s = 2.0 * self.travel / float(p["spool_time"]) ** 2  # m/s^2, eq. 3-9
        period = 1.0 / float(p["frequency"])
        d = float(p["valve_dead_time"])
        self.edges: list[float] = []  # command changes (s)
        self.starts: list[float] = []  # motion starts (s)
        self.x0: list[float] = []  # position at each motion start (m)
        self.sign: list[int] = []  # +1 UP, -1 DOWN
        k = 0
        while True:
            up, down = k * period, (k + float(p["duty"])) * period
            if up > t_end:
                break
            for s, sg in ((up, 1), (down, -1)):
                if s > t_end:
                    break
                start = s + d
                self.edges.append(s)
                x_start = self.position(start) if self.starts else 0.0
                self.starts.append(start)
                self.x0.append(x_start)
                self.sign.append(sg)
            k += 1

    def _motion(self, i: int, t: float) -> float:
        dx = 0.5 * self.a_s * (t - self.starts[i]) ** 2
        if self.sign[i] > 0:
            return min(self.x0[i] + dx, self.travel)
        return max(self.x0[i] - dx, 0.0)

    def position(self, t: float) -> float:
        """Spool position x(t), m (0 before the first motion starts)."""
        i = bisect.bisect_right(self.starts, t) - 1
        return 0.0 if i < 0 else self._motion(i, t)

    def kinks(self, p: Mapping[str, Any]) -> list[float]:
        """Instants where the valve law of time is not smooth, sorted.

        Command edges, motion starts, arrivals at the ends, and the instants the spool
        crosses a Table 3-2 breakpoint or an x where the uncovered area hits one of
        its own kinks (A_seg = A_t, where the tube cap engages, and h = 2Rh).
        """
        xs = sorted(set(TABLE_BREAKS) | set(_area_kink_positions(p)))
        out = set(self.edges) | set(self.starts)
        for i, (t0, x0, sg) in enumerate(zip(self.starts, self.x0, self.sign)):
            t_next = self.starts[i + 1] if i + 1 < len(self.starts) else math.inf
            target = self.travel if sg > 0 else 0.0
            t_arr = math.inf
            if target != x0:
                t_arr = t0 + math.sqrt(2.0 * abs(target - x0) / self.a_s)
                if t_arr < t_next:
                    out.add(t_arr)
            for xb in xs:
                if (sg > 0 and x0 < xb < target) or (sg < 0 and target < xb < x0):
                    tb = t0 + math.sqrt(2.0 * abs(xb - x0) / self.a_s)
                    if tb < t_next:
                        out.add(tb)
        return sorted(out)

    def openings(self) -> dict[float, int]:
        """The instants the spool crosses a position where a passage opens or closes
        (``_open_positions``), with the side on which it is open: +1 after the instant,
        -1 before; the same arithmetic as ``kinks``, so the instants are among those."""
        out = {}
        xs = _open_positions(self.travel)
        for i, (t0, x0, sg) in enumerate(zip(self.starts, self.x0, self.sign)):
            t_next = self.starts[i + 1] if i + 1 < len(self.starts) else math.inf
            target = self.travel if sg > 0 else 0.0
            if target == x0:
                continue
            t_arr = t0 + math.sqrt(2.0 * abs(target - x0) / self.a_s)
            for xb, above in xs:
                if (sg > 0 and x0 < xb < target) or (sg < 0 and target < xb < x0):
                    tb = t0 + math.sqrt(2.0 * abs(xb - x0) / self.a_s)
                    if tb < t_next and tb < t_arr:
                        out[tb] = 1 if (sg > 0) == above else -1
        return out


def _open_positions(travel: float) -> list[tuple[float, bool]]:
    """Spool positions in (0, travel) where a passage opens or closes (its xe = 0 at a
    row's end), and whether it is open above the position."""
    out = set()
    for lo, hi, lm, (la, lb), rm, (ra, rb) in _ROWS:
        for mode, a, b in ((lm, la, lb), (rm, ra, rb)):
            if mode == "closed" or b == 0.0:
                continue
            for x in (lo, hi):
                if a + b * x == 0.0 and 0.0 < x < travel:
                    out.add((x, b > 0.0))
    return sorted(out)


def _area_kink_positions(p: Mapping[str, Any]) -> list[float]:
    """Spool positions where A_v(x) = min(A_seg(xe(x)), A_t) has a kink inside a row."""
    rh = float(p["valve_rh"])
    a_t = math.pi * float(p["tube_d"]) ** 2 / 4
    hs = [2.0 * rh]
    if a_t < math.pi * rh * rh:
        hs.append(brentq(lambda h: segment_area(h, rh) - a_t, 0.0, 2.0 * rh,
                         xtol=1e-15, rtol=1e-15))
    out = []
    for lo, hi, lm, (la, lb), rm, (ra, rb) in _ROWS:
        hi = min(hi, float(p["spool_travel"]))
        for mode, a, b in ((lm, la, lb), (rm, ra, rb)):
            if mode == "closed" or b == 0.0:
                continue
            for h in hs:
                x = (h - a) / b
                if lo < x < hi:
                    out.append(x)
    return out


def spool_position(t: float, p: Mapping[str, Any]) -> float:
    """Spool position x(t), m (builds a SpoolSchedule; use the class for many calls)."""
    return SpoolSchedule(p, t).position(t)


# --------------------------------------------------------------------------- model
class _Model:
    """Per-parameter-set constants and the fast scalar right-hand side (§5-§8)."""

    def __init__(self, p: Mapping[str, Any], t_end: float) -> None:
        self.p = dict(p)
        g = lambda k: float(p[k])  # noqa: E731
        self.T = g("T")
        self.RT = R_GAS * self.T
        self.sqrtT = math.sqrt(self.T)
        self.p_atm = g("p_atm")
        self.p_sup = self.p_atm + g("p_feed")
        self.A_L = math.pi * g("bore") ** 2 / 4
        self.A_r = int(p["n_rods"]) * math.pi * g("rod_d") ** 2 / 4
        self.A_U = self.A_L - self.A_r
        self.A_t = math.pi * g("tube_d") ** 2 / 4
        self.M = g("m_piston") + g("m_load")
        self.stroke = g("stroke")
        v_tube = self.A_t * (g("tube_l") + g("lv"))  # eq. 3-1 virtual tube
        self.VL0 = self.A_L * g("z0_lower") + v_tube  # V_L = VL0 + A_L z
        # V_U = VU0 - A_U z
        self.VU0 = self.A_U * (g("z0_upper") + self.stroke) + v_tube
        self.cf = g("cf")
        self.k_in, self.k_out, self.k_vol = g("k_in"), g("k_out"), g("k_vol")
        self.law = str(p["flow_law"])
        if self.law not in ("nozzle", "iso6358"):
            raise ValueError(f"flow_law={self.law!r}")
        self.iso_b = g("iso_b")
        self.crit = OMEGA if self.law == "nozzle" else self.iso_b
        self.r_lin = g("r_lin")
        self.psi_lin = (_psi_mid(self.r_lin, self.law, self.iso_b) if self.r_lin < 1
                        else 0.0)
        self.stop_k, self.stop_c = g("stop_k"), g("stop_c")
        self.v_eps = g("v_eps")
        self.beta, self.alpha = g("fric_beta"), g("fric_alpha")
        self.fc = g("coulomb_force")
        self.a_cross, self.a_rod = g("leak_cross_area"), g("leak_rod_area")
        self.droop = g("supply_volume") > 0 and g("supply_area") > 0
        self.V_s, self.a_sup = g("supply_volume"), g("supply_area")
        self.delay = bool(p["tube_delay"])
        c = math.sqrt(GAMMA * self.RT)
        self.tau = g("tube_l") / c  # s, sound-speed transit
        d = g("tube_d")
        self.re_k = 4.0 / (math.pi * d * MU_AIR)
        self.rt_lam = 32.0 * MU_AIR / d ** 2
        self.rt_turb = 0.1582 * MU_AIR / d ** 2
        self.phi_k = self.RT / 2.0 * self.tau  # φ = exp(-R_t·phi_k/p_ch)
        self.sched = SpoolSchedule(p, t_end)
        self.n = 5 if self.droop else 4
        # §9 air consumption: with quad on, one more state, the mass drawn from the feed
        self.quad = False
        # path area memo: A_path depends on time only through x
        self._x_memo = math.nan
        self._a_memo = (None, 0.0, None, 0.0)
        # delay history (set by the driver): G_v(s) for s < 0 is 0
        self.history: Callable[[float], tuple[float, float]] | None = None
        self.hist_on = False
        # end-stop side used by f (None: from the sign of z); the driver fixes it per
        # solver call and ends the call with an event when z crosses 0 or stroke
        self.contact: tuple[bool | None, bool | None] = (None, None)

    # -- flow (§4)
    def psi(self, r: float) -> float:
        if r <= self.crit:
            return C1
        if r > self.r_lin:
            return self.psi_lin * (1.0 - r) / (1.0 - self.r_lin)
        if self.law == "nozzle":
            root = math.sqrt(1.0 - r ** ((GAMMA - 1.0) / GAMMA))
            return C2 * r ** (1.0 / GAMMA) * root
        s = (r - self.iso_b) / (1.0 - self.iso_b)
        return C1 * math.sqrt(1.0 - s * s)

    def G(self, p1: float, p2: float, cfa: float) -> float:
        if p1 > p2:
            return cfa * self.psi(p2 / p1) * p1 / self.sqrtT
        if p2 > p1:
            return -cfa * self.psi(p1 / p2) * p2 / self.sqrtT
        return 0.0

    # -- valve (§3, §5)
    def areas(self, x: float) -> tuple[str, float, str, float]:
        if x != self._x_memo:
            lm, xel, rm, xeu = passages(x)
            self._a_memo = (lm, path_area(lm, xel, self.p, "lower"),
                            rm, path_area(rm, xeu, self.p, "upper"))
            self._x_memo = x
        return self._a_memo

    def valve_flows(self, t: float, p_l: float, p_u: float, p_s: float
                    ) -> tuple[float, float, float]:
        """(G_vL, G_vU, Σ G_v over inflow passages), kg/s, positive into the chamber."""
        lm, al, rm, au = self.areas(self.sched.position(t))
        out = []
        g_in = 0.0
        for mode, a, p_ch in ((lm, al, p_l), (rm, au, p_u)):
            if a == 0.0:
                out.append(0.0)
            elif mode == "in":
                g = self.G(p_s, p_ch, self.cf * a)
                g_in += g
                out.append(g)
            else:
                out.append(-self.G(p_ch, self.p_atm, self.cf * a))
        return out[0], out[1], g_in

    def phi(self, g_v: float, p_ch: float) -> float:
        re = self.re_k * abs(g_v)
        r_t = self.rt_lam if re < RE_CRIT else self.rt_turb * re ** 0.75
        return math.exp(-r_t * self.phi_k / p_ch)

    # -- piston (§7)
    def accel(self, z: float, v: float, p_l: float, p_u: float,
              lower: bool | None = None, upper: bool | None = None) -> float:
        """a = F/M (§7). ``lower``/``upper`` force the end-stop law's side (the
        solver's contact mode); by default the side is the sign of z (resp. z - stroke).
        """
        f_f = (self.beta * (abs(v) ** self.alpha) + self.fc) * math.tanh(v / self.v_eps)
        if lower is None:
            lower, upper = z < 0.0, z > self.stroke
        f_stop = 0.0
        if lower:
            f_stop = max(0.0, -self.stop_k * z - self.stop_c * v)
        elif upper:
            f_stop = min(0.0, -self.stop_k * (z - self.stroke) - self.stop_c * v)
        f = (p_l * self.A_L - p_u * self.A_U - self.p_atm * self.A_r - self.M * G_ACC
             - f_f + f_stop)
        return f / self.M

    # -- right-hand side (§6-§8)
    def net_inflows(self, p_l: float, p_u: float, dl: float, du: float
                    ) -> tuple[float, float]:
        """Net mass flow into each chamber (kg/s, §6): the valve flows that reach the
        tubes (dl, du; delayed with §8 tube_delay) after attenuation, plus leaks."""
        g_l = self.phi(dl, p_l) * dl  # eq. 3-20..23 (delayed with §8 tube_delay)
        g_u = self.phi(du, p_u) * du
        if self.a_cross > 0.0:  # §8 cross_leakage
            g_x = self.G(p_l, p_u, self.a_cross)
            g_l -= g_x
            g_u += g_x
        if self.a_rod > 0.0:  # §8 rod_leakage
            g_u -= self.G(p_u, self.p_atm, self.a_rod)
        return g_l, g_u

    def switches(self, t: float, y: Sequence[float],
                 gv_delayed: tuple[float, float] | None = None) -> tuple[float, ...]:
        """The state-dependent switches of the RHS at (t, y), in ``SWITCHES`` order.

        Where one changes sign the RHS or its slope jumps (a fixed RK4 step across it
        loses its order; ``rk4_kink_solve`` cuts the step there). Per chamber: the
        tube's Re − 2300 of the flow entering it (§5; the delayed one with §8
        tube_delay), the net inflow (§6 G⁺/G⁻, where k_in ≠ k_out), the valve pressure
        ratio r − r_lin (the linear tail, where the passage is open and r_lin < 1) and
        r − b (choking, b = Ω or ``iso_b``, where open) and p_ch − p_far (the valve
        flow's reversal, where open: a step can hold the whole linear tail, r − r_lin
        then has one sign at both ends); the end stop's release
        (§7): −k z − c v below 0, k (z − stroke) + c v above stroke, −1 off the stops;
        and v, where the friction reverses, with a Coulomb force or fric_alpha ≠ 1
        (tanh(v/v_eps) turns inside |v| ~ v_eps); then, where the §8 leaks are on, their
        own reversal, r − r_lin and r − b (cross leakage: p_L − p_U, r = min/max of the
        chamber pressures; rod leakage: p_U − p_atm). A switch that cannot change sign is
        +1.
        """
        z, v, p_l, p_u = y[0], y[1], y[2], y[3]
        p_s = y[4] if self.droop else self.p_sup
        g_vl, g_vu, _ = self.valve_flows(t, p_l, p_u, p_s)
        dl, du = gv_delayed if self.delay else (g_vl, g_vu)
        g_l, g_u = self.net_inflows(p_l, p_u, dl, du)
        lm, al, rm, au = self.areas(self.sched.position(t))
        sw = [self.re_k * abs(dl) - RE_CRIT, self.re_k * abs(du) - RE_CRIT]
        sw += [g_l, g_u] if self.k_in != self.k_out else [1.0, 1.0]
        ratios, diffs = [], []
        for mode, a, p_ch in ((lm, al, p_l), (rm, au, p_u)):
            far = p_s if mode == "in" else self.p_atm
            ratios.append(min(p_ch, far) / max(p_ch, far) if a > 0.0 else None)
            diffs.append(p_ch - far if a > 0.0 else None)
        sw += [r - self.r_lin if r is not None and self.r_lin < 1.0 else 1.0
               for r in ratios]
        sw += [r - self.crit if r is not None else 1.0 for r in ratios]
        sw += [d if d is not None else 1.0 for d in diffs]
        if z < 0.0:
            sw.append(-self.stop_k * z - self.stop_c * v)
        elif z > self.stroke:
            sw.append(self.stop_k * (z - self.stroke) + self.stop_c * v)
        else:
            sw.append(-1.0)
        sw.append(v if self.fc > 0.0 or self.alpha != 1.0 else 1.0)
        for a, p1, p2 in ((self.a_cross, p_l, p_u), (self.a_rod, p_u, self.p_atm)):
            r = min(p1, p2) / max(p1, p2)
            sw += [p1 - p2, r - self.r_lin if self.r_lin < 1.0 else 1.0, r - self.crit] \
                if a > 0.0 else [1.0, 1.0, 1.0]
        return tuple(sw)

    def f(self, t: float, y: Sequence[float],
          gv_delayed: tuple[float, float] | None = None) -> list[float]:
        z, v, p_l, p_u = y[0], y[1], y[2], y[3]
        p_s = y[4] if self.droop else self.p_sup
        g_vl, g_vu, g_in = self.valve_flows(t, p_l, p_u, p_s)
        if self.delay:
            if gv_delayed is None:
                gv_delayed = self.history(t - self.tau) if self.hist_on else (0.0, 0.0)
            dl, du = gv_delayed
        else:
            dl, du = g_vl, g_vu
        g_l, g_u = self.net_inflows(p_l, p_u, dl, du)
        v_l = self.VL0 + self.A_L * z
        v_u = self.VU0 - self.A_U * z
        k_in, k_out = self.k_in, self.k_out
        dp_l = (self.RT / v_l * (k_in * max(g_l, 0.0) - k_out * max(-g_l, 0.0))
                - self.k_vol * p_l / v_l * (self.A_L * v))
        dp_u = (self.RT / v_u * (k_in * max(g_u, 0.0) - k_out * max(-g_u, 0.0))
                + self.k_vol * p_u / v_u * (self.A_U * v))
        out = [v, self.accel(z, v, p_l, p_u, *self.contact), dp_l, dp_u]
        if self.droop:  # §8 supply_droop
            g_refill = self.G(self.p_sup, p_s, self.a_sup)
            out.append(self.RT / self.V_s * (g_refill - g_in))
        if self.quad:  # §9: the feed delivers the inflow G_v, or refills the supply
            out.append(g_refill if self.droop else g_in)
        return out

    def y0(self) -> list[float]:
        """Initial state (§7): z = v = 0, p_L = p_U = p_atm (p_s = p_atm + p_feed)."""
        y = [0.0, 0.0, self.p_atm, self.p_atm]
        if self.droop:
            y.append(self.p_sup)
        return y


def derived(p: Mapping[str, Any]) -> dict[str, float]:
    """Derived quantities of §1/§2/§5: areas (m²), mass (kg), dead volumes (m³), etc."""
    m = _Model(p, 0.0)
    return dict(A_L=m.A_L, A_r=m.A_r, A_U=m.A_U, A_t=m.A_t, A_eq=port_area(p), A_eq_U=port_area(p, "upper"), M=m.M,
                V_L_dead=m.VL0, V_U_top=m.VU0, tau=m.tau, a_s=m.sched.a_s,
                c=math.sqrt(GAMMA * m.RT))


def rhs(t: float, y: Sequence[float], p: Mapping[str, Any],
        gv_delayed: tuple[float, float] | None = None) -> np.ndarray:
    """dy/dt of the model (MODEL.md §3-§8) for y = (z, v, p_L, p_U[, p_s]).

    With ``tube_delay`` on, ``gv_delayed`` = (G_vL, G_vU) at t - tube_l/c must be given
    for t ≥ tube_l/c (the model is a delay equation); before that it is (0, 0).
    Slow (rebuilds the parameter set on each call): for tests and spot checks.
    """
    m = _Model(p, t)
    if m.delay and gv_delayed is None:
        if t >= m.tau:
            raise ValueError("tube_delay: pass gv_delayed = G_v(t - tau)")
        gv_delayed = (0.0, 0.0)
    return np.array(m.f(t, y, gv_delayed))


def acceleration(y: Sequence[float], p: Mapping[str, Any]) -> float:
    """Total piston acceleration a (m/s², §7, stop force included) in state y."""
    return _Model(p, 0.0).accel(y[0], y[1], y[2], y[3])


# --------------------------------------------------------------------------- solve
class _History:
    """Dense state history (piecewise polynomials from solve_ivp) -> delayed G_v."""

    def __init__(self, model: _Model) -> None:
        self.m = model
        self.t0: list[float] = []
        self.interp: list[Callable[[float], np.ndarray]] = []

    def add(self, sol: Any) -> None:
        ts = sol.ts
        for i, ip in enumerate(sol.interpolants):
            self.t0.append(float(min(ts[i], ts[i + 1])))
            self.interp.append(ip)

    def __call__(self, s: float) -> tuple[float, float]:
        if s < 0.0:
            return 0.0, 0.0
        i = max(bisect.bisect_right(self.t0, s) - 1, 0)
        y = self.interp[i](s)
        m = self.m
        p_s = y[4] if m.droop else m.p_sup
        g_l, g_u, _ = m.valve_flows(s, y[2], y[3], p_s)
        return g_l, g_u


def _grid(t_end: float, dt: float) -> np.ndarray:
    n = round(t_end / dt)
    if abs(n * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"t_end={t_end!r} is not a whole multiple of {dt!r}")
    return np.arange(n + 1) * dt


def _pack(m: _Model, t: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    a = np.array([m.accel(*y[:4, k]) for k in range(t.size)])
    extra = {"m_supply": y[-1].copy()} if m.quad else {}
    return dict(**extra,
        t=t, z=y[0].copy(), v=y[1].copy(), a=a,
        p_lower=y[2].copy(), p_upper=y[3].copy(),
        spool=np.array([m.sched.position(tk) for tk in t]),
        command=np.array([float(command(tk, m.p)) for tk in t]),
        p_supply=y[4].copy() if m.droop else None,
    )


def _initial_contact(m: _Model, y: np.ndarray) -> tuple[bool, bool]:
    """Which side of each end-stop law the state starts on (z on the boundary: the side
    the motion goes to, by v, else by the free acceleration)."""
    z, v = y[0], y[1]
    a_free = m.accel(z, v, y[2], y[3], False, False)
    lower = z < 0.0 or (z == 0.0 and (v < 0.0 or (v == 0.0 and a_free < 0.0)))
    zu = z - m.stroke
    upper = zu > 0.0 or (zu == 0.0 and (v > 0.0 or (v == 0.0 and a_free > 0.0)))
    return lower, upper


def solve(p: Mapping[str, Any], t_end: float, sample_dt: float = 1e-3,
          rtol: float = 1e-10, atol: float | Sequence[float] | None = None,
          y0: Sequence[float] | None = None, method: str = "DOP853",
          supply_mass: bool = False) -> dict[str, Any]:
    """High-accuracy trajectory of the model (MODEL.md §7, §9) with ``solve_ivp``.

    The integration is split at every instant where the right-hand side is not smooth
    in time (``SpoolSchedule.kinks``: command edges, dead-time-shifted spool starts,
    spool arrivals, Table 3-2 breakpoints and tube-cap crossings during spool motion),
    so the solver never steps across a kink of the valve law. The one large
    state-dependent jump, the end-stop force (it jumps by stop_c·|v| when z crosses 0
    or stroke), is located by terminal events: each solver call keeps one side of the
    stop law and ends at the crossing. The small state-dependent kinks and jumps left
    (Re = 2300 in φ, r = r_lin, sign of the net flow, |v|) are resolved by the
    adaptive error control (step rejection); the result changes by < 1e-7 m and
    < 1 Pa when rtol goes from 1e-10 to 1e-12 or the method to LSODA/Radau.

    Method: DOP853 by default. The system is only mildly stiff (fastest modes ~ 3e3
    1/s: end-stop contact ω ≈ √(stop_k/M) ≈ 1e3 rad/s, Coulomb smoothing
    coulomb_force/(v_eps·M), the linearised flow tail) while the accuracy asked for
    already limits steps to ≲ 1e-4 s, so an explicit 8th-order pair is the cheapest
    way to reach rtol 1e-10, and it needs no Jacobian of this non-smooth RHS (Radau
    would difference it; LSODA's stiffness switching is not needed).

    Tube delay (§8) is a delay equation G_ch(t) = φ(p_ch(t), G_v(t - τ))·G_v(t - τ),
    τ = tube_l/c, G_v = 0 for t < 0. It is solved by the method of steps: segments
    are at most τ long, so every delayed time lies in already-computed history, which
    is the solver's dense (7th-order) output; G_v(t - τ) is recomputed from the
    delayed state. The jump of G_ch at t = τ and the kinks shifted by τ and 2τ are
    segment boundaries too.

    Parameters
    ----------
    p : mapping of MODEL.md §2 field names (SI), e.g. ``default_params()``.
    t_end : s, a whole multiple of ``sample_dt``.
    sample_dt : s, output spacing; samples at k·sample_dt,
        k = 0..round(t_end/sample_dt).
    rtol, atol : solver tolerances; atol per state defaults to (1e-12 m, 1e-10 m/s,
        1e-6 Pa, 1e-6 Pa[, 1e-6 Pa]).
    y0 : initial state (default §7: at rest on the bottom stop, atmospheric chambers).
    supply_mass : also integrate the mass drawn from the feed (§9 air consumption) as
        one more state, returned as ``m_supply`` (kg, cumulative).

    Returns
    -------
    dict of arrays ``t, z, v, a, p_lower, p_upper, spool, command`` and ``p_supply``
    (None without supply droop); command is 1.0 for UP, 0.0 for DOWN; ``stop_events``,
    a list of (t, |v|, kind) at every entry into ("bottom", "top") and exit from
    ("bottom exit", "top exit") an end stop, located by the solver's events.
    """
    m = _Model(p, t_end)
    t_s = _grid(t_end, sample_dt)
    if atol is None:
        atol = [1e-12, 1e-10] + [1e-6] * (m.n - 2) + ([1e-13] if supply_mass else [])
    y = np.array(m.y0() if y0 is None else y0, dtype=float)
    if supply_mass:
        m.quad = True
        m.n += 1
        if y0 is None:
            y = np.append(y, 0.0)
    if y.size != m.n:
        raise ValueError(f"y0 must have {m.n} components")
    cuts = set(k for k in m.sched.kinks(p) if 0.0 < k < t_end)
    hist = None
    if m.delay:
        shifted = [0.0, *sorted(cuts)]
        for k in shifted:
            for j in (1, 2):
                if 0.0 < k + j * m.tau < t_end:
                    cuts.add(k + j * m.tau)
    bounds = [0.0, *sorted(cuts), t_end]
    if m.delay:  # method of steps: no segment longer than τ
        fine = [0.0]
        for a, b in itertools.pairwise(bounds):
            n = max(1, math.ceil((b - a) / m.tau * (1 + 1e-12)))
            fine.extend(a + (b - a) * np.arange(1, n + 1) / n)
        bounds = fine
        hist = _History(m)
        m.history = hist
    out = np.empty((m.n, t_s.size))
    j = 0
    lower, upper = _initial_contact(m, y)
    events: list[tuple[float, float, str]] = []

    def ev_lower(t: float, yy: np.ndarray) -> float:
        return yy[0]

    def ev_upper(t: float, yy: np.ndarray) -> float:
        return yy[0] - m.stroke

    ev_lower.terminal = ev_upper.terminal = True  # type: ignore[attr-defined]
    for a, b in itertools.pairwise(bounds):
        if b - a <= 1e-15:
            continue
        m.hist_on = m.delay and a >= m.tau * (1 - 1e-12)
        t = a
        for _ in range(100_000):
            # the end-stop force jumps by stop_c·|v| when z crosses 0 (or stroke): fix
            # the side for this call and stop at the crossing, watching only the exit
            # direction, so that no step straddles that jump either
            m.contact = (lower, upper)
            ev_lower.direction = 1.0 if lower else -1.0  # type: ignore[attr-defined]
            ev_upper.direction = -1.0 if upper else 1.0  # type: ignore[attr-defined]
            sol = solve_ivp(lambda tt, yy: m.f(tt, yy), (t, b), y, method=method,
                            rtol=rtol, atol=atol, dense_output=True,
                            events=[ev_lower, ev_upper])
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp failed on [{t}, {b}]: {sol.message}")
            t_stop = float(sol.t[-1])
            last = sol.status == 0 and b == bounds[-1]
            k = j
            while k < t_s.size and (t_s[k] < t_stop or (last and t_s[k] <= b + 1e-12)):
                k += 1
            if k > j:
                out[:, j:k] = sol.sol(np.clip(t_s[j:k], t, t_stop))
                j = k
            if hist is not None:
                hist.add(sol.sol)
            y = sol.y[:, -1]
            if sol.status == 0:
                break
            if sol.t_events[0].size:
                events.append((t_stop, abs(float(y[1])),
                               "bottom exit" if lower else "bottom"))
                lower = not lower
            if sol.t_events[1].size:
                events.append((t_stop, abs(float(y[1])), "top exit" if upper else "top"))
                upper = not upper
            t = t_stop
        else:  # pragma: no cover
            raise RuntimeError(f"end-stop chatter: too many contact events near t={t}")
    m.contact = (None, None)
    res = _pack(m, t_s, out)
    res["stop_events"] = events
    return res


def _step_history(hl: list[float], hu: list[float], dt: float
                  ) -> Callable[..., tuple[float, float]]:
    """G_v(s) of the lower and upper path from values stored at step starts (lists the
    caller appends to), 0 before t = 0 (the kernel's convention for the tube delay):
    between steps the cubic through the stored steps i − 1 … i + 2, linear next to
    s = 0 and where i + 2 is not stored yet. G_v(s) jumps at s = 0 (from 0 to the flow
    of t = 0): there ``left=True`` gives the limit from before, 0."""

    def delayed(s: float, left: bool = False) -> tuple[float, float]:
        if s < 0.0 or (left and s == 0.0):
            return 0.0, 0.0
        u = s / dt
        i = min(int(u), len(hl) - 1)
        w = u - i
        if w == 0.0:
            return hl[i], hu[i]
        if i == 0 or i + 2 >= len(hl):
            if i + 1 < len(hl):
                return hl[i] * (1.0 - w) + hl[i + 1] * w, hu[i] * (1.0 - w) + hu[i + 1] * w
            return hl[i], hu[i]
        wm, wp, w2 = w - 1.0, w + 1.0, w - 2.0
        c = (-w * wm * w2 / 6.0, wp * wm * w2 / 2.0, -wp * w * w2 / 2.0, wp * w * wm / 6.0)
        return (sum(ci * hl[i - 1 + k] for k, ci in enumerate(c)),
                sum(ci * hu[i - 1 + k] for k, ci in enumerate(c)))

    return delayed


def rk4_solve(p: Mapping[str, Any], t_end: float, dt: float = 2e-5,
              sample_dt: float = 1e-3) -> dict[str, Any]:
    """Fixed-step classical RK4 of *this* reference RHS (a diagnostic, not the kernel).

    It shows the size of the discretisation error that the kernel's scheme (RK4 at dt,
    MODEL.md §7) must have on this model, which is what the agreement tolerances of
    ``test_independent.py`` are derived from. Tube delay uses G_v stored at each step
    start and linearly interpolated (the kernel's documented convention). Like the
    kernel, a step in which z enters an end stop is split at the crossing (linear
    interpolation of z), free before and in contact after it. Slow: about
    4·t_end/dt pure-Python RHS calls.
    """
    m = _Model(p, t_end)
    n = round(t_end / dt)
    stride = round(sample_dt / dt)
    if abs(stride * dt - sample_dt) > 1e-12 or n % stride:
        raise ValueError("sample_dt must be a multiple of dt and divide t_end")
    y = np.array(m.y0())
    out = np.empty((m.n, n // stride + 1))
    out[:, 0] = y
    hl: list[float] = []
    hu: list[float] = []
    delayed = _step_history(hl, hu, dt)

    for i in range(n):
        t = i * dt
        if m.delay:
            p_s = y[4] if m.droop else m.p_sup
            g_l, g_u, _ = m.valve_flows(t, y[2], y[3], p_s)
            hl.append(g_l)
            hu.append(g_u)

        def f(tt: float, yy: np.ndarray) -> np.ndarray:
            gd = delayed(tt - m.tau) if m.delay else None
            return np.array(m.f(tt, yy, gd))

        def step(t0: float, h: float, yy: np.ndarray, t_end: float) -> np.ndarray:
            k1 = f(t0, yy)
            k2 = f(t0 + h / 2, yy + h / 2 * k1)
            k3 = f(t0 + h / 2, yy + h / 2 * k2)
            k4 = f(t_end, yy + h * k3)
            return yy + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

        m.contact = (None, None)
        y_new = step(t, dt, y, (i + 1) * dt)
        # the kernel's scheme at an end-stop entry (where the stop force jumps): split
        # the step at the crossing, located by linear interpolation of z; free before
        # it, in contact after it
        bottom = y[0] >= 0.0 and y_new[0] < 0.0
        top = y[0] <= m.stroke and y_new[0] > m.stroke
        if bottom or top:
            theta = y[0] / (y[0] - y_new[0]) if bottom else (m.stroke - y[0]) / (y_new[0] - y[0])
            h1 = min(max(theta, 0.0), 1.0) * dt
            m.contact = (False, False)
            y_mid = step(t, h1, y, t + h1)
            m.contact = (True, False) if bottom else (False, True)
            y_new = step(t + h1, dt - h1, y_mid, (i + 1) * dt)
            m.contact = (None, None)
        y = y_new
        if (i + 1) % stride == 0:
            out[:, (i + 1) // stride] = y
    return _pack(m, np.arange(out.shape[1]) * sample_dt, out)


def _hermite_crossing(z0: float, z1: float, d0: float, d1: float, c: float) -> float:
    """Where the cubic Hermite interpolant of z over a step (ends z0, z1, slopes·h d0,
    d1) crosses the level c, as a fraction of the step (brentq on the cubic)."""
    def f(s: float) -> float:
        s2, s3 = s * s, s * s * s
        return ((2 * s3 - 3 * s2 + 1) * z0 + (s3 - 2 * s2 + s) * d0
                + (3 * s2 - 2 * s3) * z1 + (s3 - s2) * d1 - c)
    if f(0.0) * f(1.0) > 0.0:
        return min(max((z0 - c) / (z0 - z1), 0.0), 1.0)
    return float(brentq(f, 0.0, 1.0, xtol=1e-16, rtol=1e-15))


def rk4_kink_solve(p: Mapping[str, Any], t_end: float, dt: float = 5e-5,
                   sample_dt: float = 1e-3) -> dict[str, Any]:
    """Fixed-step RK4 of this reference RHS in the kernel's step plan (a diagnostic).

    The plan of the kernel (branch engine2; MODEL.md §7 allows sub-steps that land on
    instants known in advance and a split at a stop entry), written again here on this
    file's RHS so that ``test_independent.test_same_scheme`` can compare the two to
    round-off plus the flow table of §4.3:

    * Landing instants (``SpoolSchedule.kinks(p)`` less the command edges that start
      no motion): every spool start and stop, every Table 3-2 breakpoint and
      tube-cap crossing; with the tube delay also τ and all of those instants τ later (where G_v(t - τ) has them). A grid step holding any
      (more than 1e-6·dt from its ends) is taken as RK4 sub-steps landing on each,
      each sub-step split or cut as a grid step is (below). Where a passage opens at
      such an instant (``SpoolSchedule.openings``), three more sub-step ends follow it
      at ``OPEN_CUTS`` of the way to the next end; where one closes, three precede it
      at ``OPEN_CUTS_BEFORE`` of the way from the end before.
    * Stop entry: a (sub-)step in which z enters an end stop is redone as two
      sub-steps, free before and in contact after the instant where the cubic Hermite
      interpolant of z crosses the stop. The interpolant is taken on a free-flight
      step over the whole (sub-)step (the step that found the entry felt the stop
      force in its later stages), or on that step if the free one does not cross.
    * Switches: a grid step or sub-step without stop entry across which one of
      the switches of the RHS (``_Model.switches``: Re − 2300, net inflow, r − r_lin,
      r − b, p_ch − p_far per chamber, the stop's release, the leaks', and with the tube
      delay the delayed valve flow's p_ch − p_far, r − r_lin, r − b of t − τ) changes sign
      between the step's start
      and end is redone as two sub-steps cut at the smallest linear root
      θ = s0/(s0 - s1) over the switches that changed, clamped to [1e-6, 1 - 1e-6].
      When that switch is a Re one (φ jumps there), θ is refined by 3 Illinois
      (regula falsi) iterations on the switch at the end of a sub-step of length θ·h;
      when it is the friction's reversal or a valve flow's or a leak's, the step is cut
      into eight sub-steps graded by halves toward θ from both sides (``VEL_CUTS``),
      and such a reversal is taken before any other switch that changed.
    * Equal sub-steps: a grid step that starts on an end stop or whose plain RK4 step
      ends on one, unless the piston rests there (on the same stop at both ends, with
      √(v² + (a/ω)²) < REST_SPEED at the start, a = dv/dt and ω = √(stop_k/M), and
      |v| < REST_SPEED at the end; then the step is plain), is taken as
      m = max(ceil(dt·(√(k/M) + c/2M)/CONTACT_THETA),
      CONTACT_MIN_SUBSTEPS) equal sub-steps (m ≤ 64) on the grid t + i·dt/m; one where the friction turns (a
      Coulomb force or fric_alpha ≠ 1, and min(|v| at the start, |v| at the plain end)
      < TURN_VEPS·v_eps) as at least TURN_SUBSTEPS. The landing instants of that step
      fall between them: a sub-step ends at the next instant or the next grid point
      of dt/m, whichever comes first. Each sub-step is split or cut as above.
    * Tube delay: the valve flow G_v(t − τ) from the chamber and supply pressures of
      t − τ and the valve law at t − τ. The pressures are stored at grid step starts
      and interpolated by the cubic through the four nearest (linear next to t = 0
      and at the newest step). At t = τ exactly (where the delayed flow jumps from 0)
      the last stage of a step and the Illinois evaluation take it from the left (0),
      every other stage from the right.

    Returns the dict of :func:`solve` (no ``stop_events``) with ``step_plan`` =
    {"kink_substeps", "contact_splits", "switch_splits", "fine_steps"}, counted as the
    kernel's ``Trajectory.step_plan`` counts them. Slow: about 4·t_end/dt pure-Python RHS calls.
    """
    m = _Model(p, t_end)
    n = round(t_end / dt)
    stride = round(sample_dt / dt)
    if abs(stride * dt - sample_dt) > 1e-12 or n % stride:
        raise ValueError("sample_dt must be a multiple of dt and divide t_end")
    starts, edges = set(m.sched.starts), set(m.sched.edges)
    motion = [k for k in m.sched.kinks(p) if not (k in edges and k not in starts)]
    instants = set(motion)
    if m.delay:
        instants |= {k + m.tau for k in motion} | {m.tau}
    kinks = sorted(k for k in instants if 0.0 <= k <= t_end + dt)
    opened = m.sched.openings()  # instant -> side where a passage opens (+1) or closes (-1)
    if m.delay:
        opened |= {k + m.tau: side for k, side in opened.items()}
    y = np.array(m.y0())
    out = np.empty((m.n, n // stride + 1))
    out[:, 0] = y
    hp: list[tuple[float, float, float]] = []  # (p_L, p_U, p_s) at step starts
    plan = dict(kink_substeps=0, contact_splits=0, switch_splits=0, fine_steps=0)

    def gd(tt: float, left: bool) -> tuple[float, float] | None:
        if not m.delay:
            return None
        s = tt - m.tau
        if s < 0.0 or (left and s == 0.0):
            return 0.0, 0.0
        g_l, g_u, _ = m.valve_flows(s, *_cubic_history(hp, s / dt))
        return g_l, g_u

    def f(tt: float, yy: np.ndarray, left: bool = False) -> np.ndarray:
        return np.array(m.f(tt, yy, gd(tt, left)))

    def switches(tt: float, yy: np.ndarray, left: bool = False) -> tuple[float, ...]:
        # then the delayed valve flow's own reversal, r − r_lin and r − b per chamber,
        # from the pressures and the valve of t − τ (the chambers see its kinks τ later)
        extra = [1.0] * 6
        s = tt - m.tau
        if m.delay and s >= 0.0 and not (left and s == 0.0):
            pd = _cubic_history(hp, s / dt)
            lm, al, rm, au = m.areas(m.sched.position(s))
            rs, ds = [], []
            for mode, a, p_ch in ((lm, al, pd[0]), (rm, au, pd[1])):
                far = pd[2] if mode == "in" else m.p_atm
                rs.append(min(p_ch, far) / max(p_ch, far) if a > 0.0 else None)
                ds.append(p_ch - far if a > 0.0 else None)
            extra = [d if d is not None else 1.0 for d in ds]
            extra += [r - m.r_lin if r is not None and m.r_lin < 1.0 else 1.0 for r in rs]
            extra += [r - m.crit if r is not None else 1.0 for r in rs]
        return m.switches(tt, yy, gd(tt, left)) + tuple(extra)

    def step(t0: float, h: float, yy: np.ndarray, t1: float) -> np.ndarray:
        k1 = f(t0, yy)
        k2 = f(t0 + h / 2, yy + h / 2 * k1)
        k3 = f(t0 + h / 2, yy + h / 2 * k2)
        k4 = f(t1, yy + h * k3, left=True)
        return yy + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def split(t0: float, t1: float, y0: np.ndarray) -> tuple[np.ndarray, bool]:
        """One RK4 step, split at a stop entry; and whether it was."""
        h = t1 - t0
        m.contact = (None, None)
        y1 = step(t0, h, y0, t1)
        bottom = y0[0] >= 0.0 and y1[0] < 0.0
        top = y0[0] <= m.stroke and y1[0] > m.stroke
        if not (bottom or top):
            return y1, False
        plan["contact_splits"] += 1
        level = 0.0 if bottom else m.stroke
        m.contact = (False, False)
        yf = step(t0, h, y0, t1)
        ye = yf if (y0[0] - level) * (yf[0] - level) <= 0.0 else y1
        h1 = _hermite_crossing(y0[0], ye[0], y0[1] * h, ye[1] * h, level) * h
        y_mid = step(t0, h1, y0, t0 + h1)
        m.contact = (True, False) if bottom else (False, True)
        y1 = step(t0 + h1, h - h1, y_mid, t1)
        m.contact = (None, None)
        return y1, True

    def cut(t0: float, t1: float, y0: np.ndarray, s0: Sequence[float],
            s1: Sequence[float]) -> np.ndarray:
        """The step redone as two sub-steps cut where its first switch changes sign."""
        plan["switch_splits"] += 1
        h = t1 - t0
        which, th = _first_root(s0, s1, m.r_lin < 1.0)
        if SWITCHES[which].startswith("re_"):
            th = _illinois(th, s0[which], s1[which], lambda u: switches(
                t0 + u * h, step(t0, u * h, y0, t0 + u * h), left=True)[which])
        if _graded(which):
            # graded by halves toward the reversal
            ends = [th * c if c <= 1.0 else th + (1.0 - th) * (c - 1.0) for c in VEL_CUTS]
        else:
            ends = [th, 1.0]
        ta, yy = t0, y0
        for k, e in enumerate(ends):
            tb = t1 if k + 1 == len(ends) else t0 + e * h
            yy = step(ta, tb - ta, yy, tb)
            ta = tb
        return yy

    j = 0
    eps = 1e-6 * dt
    s_start = switches(0.0, y)
    rate = math.sqrt(m.stop_k / m.M) + 0.5 * m.stop_c / m.M
    contact_m = int(min(max(math.ceil(dt * rate / CONTACT_THETA - 1e-9),
                            CONTACT_MIN_SUBSTEPS), 64))
    turns = m.fc > 0.0 or m.alpha != 1.0
    omega = math.sqrt(m.stop_k / m.M)  # the contact's undamped rate, rad/s
    for i in range(n):
        t, tn = i * dt, (i + 1) * dt
        if m.delay:
            hp.append((y[2], y[3], y[4] if m.droop else m.p_sup))
        while j < len(kinks) and kinks[j] <= t + eps:
            j += 1
        k = j
        while k < len(kinks) and kinks[k] < tn - eps:
            k += 1
        # equal sub-steps: on a stop at the start or at the plain step's end, and where
        # the friction turns
        m.contact = (None, None)
        y_plain = step(t, dt, y, tn)
        on_stop = any(not 0.0 <= zz <= m.stroke for zz in (y[0], y_plain[0]))
        same_stop = (y[0] < 0.0 and y_plain[0] < 0.0) or (y[0] > m.stroke and y_plain[0] > m.stroke)
        rest = False
        if same_stop and abs(y_plain[1]) < REST_SPEED:  # the RHS only where it can matter
            a0 = f(t, y)[1] / omega
            rest = y[1] ** 2 + a0 ** 2 < REST_SPEED ** 2
        fine = contact_m if on_stop and not rest and contact_m > 1 else 1
        if turns and min(abs(y[1]), abs(y_plain[1])) / m.v_eps < TURN_VEPS:
            fine = max(fine, TURN_SUBSTEPS)
        if fine > 1:
            plan["fine_steps"] += 1
        if k > j or fine > 1:
            # sub-steps landing on each instant and on the grid of dt/fine, each cut at
            # a switch as a step is
            ends, t0, hf = [], t, dt / fine
            while t0 < tn:
                tf = tn
                if fine > 1:
                    tf = t + (math.floor((t0 - t) / hf + 1e-6) + 1.0) * hf
                    if tf > tn - eps:
                        tf = tn
                if j < len(kinks) and kinks[j] < tn - eps and kinks[j] <= tf + eps:
                    t0 = kinks[j]
                    j += 1
                else:
                    t0 = tf
                ends.append(t0)
            # where a passage opens (closes) at an instant landed on, three more ends
            # graded by halves from it toward the next end (toward it from the one before)
            graded = []
            for q, e in enumerate(ends):
                side = opened.get(e, 0)
                if side < 0:
                    prev = ends[q - 1] if q else t
                    graded += [prev + (e - prev) * c for c in OPEN_CUTS_BEFORE]
                elif side > 0:
                    nxt = ends[q + 1] if q + 1 < len(ends) else tn
                    graded += [e + (nxt - e) * c for c in OPEN_CUTS]
            ends = sorted(set(ends) | set(graded))
            t0 = t
            for tc in ends:
                y_new, entered = split(t0, tc, y)
                s_end = switches(tc, y_new)
                if not entered and _changed(s_start, s_end, m.r_lin < 1.0):
                    y_new = cut(t0, tc, y, s_start, s_end)
                    s_end = switches(tc, y_new)
                y, s_start, t0 = y_new, s_end, tc
            plan["kink_substeps"] += len(ends)
        else:
            y_new, entered = split(t, tn, y)
            s_end = switches(tn, y_new)
            if not entered and _changed(s_start, s_end, m.r_lin < 1.0):
                y_new = cut(t, tn, y, s_start, s_end)
                s_end = switches(tn, y_new)
            y, s_start = y_new, s_end
        if (i + 1) % stride == 0:
            out[:, (i + 1) // stride] = y
    res = _pack(m, np.arange(out.shape[1]) * sample_dt, out)
    res["step_plan"] = plan
    return res


def _cubic_history(h: Sequence[tuple[float, ...]], u: float) -> tuple[float, ...]:
    """The values stored at steps 0, 1, … (h) at the fractional step u ≥ 0: the cubic
    through the steps i − 1 … i + 2, linear next to u = 0 and where i + 2 is not stored
    yet."""
    i = min(int(u), len(h) - 1)
    w = u - i
    if w == 0.0:
        return h[i]
    if i == 0 or i + 2 >= len(h):
        if i + 1 < len(h):
            return tuple(a * (1.0 - w) + b * w for a, b in zip(h[i], h[i + 1]))
        return h[i]
    wm, wp, w2 = w - 1.0, w + 1.0, w - 2.0
    c = (-w * wm * w2 / 6.0, wp * wm * w2 / 2.0, -wp * w * w2 / 2.0, wp * w * wm / 6.0)
    return tuple(sum(ci * h[i - 1 + k][q] for k, ci in enumerate(c)) for q in range(len(h[i])))


def _changed(s0: Sequence[float], s1: Sequence[float], tail: bool) -> list[int]:
    """The switches that count as changed across a step (SWITCHES order): those whose
    sign differs at its ends; the valve's (r − r_lin, r − b, p_ch − p_far) only with
    the passage open at both ends (r − b < 1: a passage opens or closes at an instant
    known in advance, not at a switch); a valve flow's reversal only if, with a linear
    tail (``tail``), not both ends are inside it (r > r_lin: the flow is linear in
    p_ch − p_far there, smooth through its reversal). Where a reversal counts, the
    same side's r − r_lin does not. The net inflow's sign (k_in ↔ k_out) counts only
    where it is nonzero at both ends (it is exactly 0 while the passage is closed and
    no leak flows; a passage opens at an instant landed on, and which side of it that
    instant falls on is rounding)."""
    out = []
    for i, (a, b) in enumerate(zip(s0, s1)):
        if (a > 0.0) == (b > 0.0):
            continue
        kind, _, side = SWITCHES[i].rpartition("_")
        if kind in ("inflow", "lin", "choke", "reversal"):
            lin, choke = SWITCHES.index("lin_" + side), SWITCHES.index("choke_" + side)
            rev = SWITCHES.index("reversal_" + side)
            open0, open1 = s0[choke] < 1.0, s1[choke] < 1.0
            if kind == "inflow":
                if a != 0.0 and b != 0.0:
                    out.append(i)
                continue
            if not (open0 and open1):
                continue
            in_tail = tail and s0[lin] > 0.0 and s1[lin] > 0.0
            reversal = (s0[rev] > 0.0) != (s1[rev] > 0.0) and not in_tail
            if (kind == "reversal" and not reversal) or (kind == "lin" and reversal):
                continue
        out.append(i)
    return out


def _graded(i: int) -> bool:
    """Whether a cut at switch i is graded (VEL_CUTS): the friction's and the flows'
    reversals."""
    return SWITCHES[i] == "velocity" or SWITCHES[i].startswith("reversal_")


def _first_root(s0: Sequence[float], s1: Sequence[float], tail: bool) -> tuple[int, float]:
    """The switch that changes sign first along a step (linear in between; _changed),
    a reversal (graded) before any other wherever it lies, and its root as a fraction
    of the step, clamped to [1e-6, 1 - 1e-6]."""
    changed = _changed(s0, s1, tail)
    graded = [i for i in changed if _graded(i)]
    roots = [(s0[i] / (s0[i] - s1[i]), i) for i in (graded or changed)]
    frac, which = min(roots)
    return which, min(max(frac, 1e-6), 1.0 - 1e-6)


def _illinois(th: float, s_lo: float, s_hi: float, g: Callable[[float], float],
              iterations: int = 3) -> float:
    """Refine a root θ in (0, 1) of g (g(0) = s_lo, g(1) = s_hi of opposite signs) by
    Illinois regula falsi, starting from θ."""
    lo, hi, side = 0.0, 1.0, 0
    for _ in range(iterations):
        s = g(th)
        if s == 0.0:
            return th
        if (s > 0.0) == (s_lo > 0.0):
            lo, s_lo = th, s
            if side == -1:
                s_hi *= 0.5  # the end kept twice is halved
            side = -1
        else:
            hi, s_hi = th, s
            if side == 1:
                s_lo *= 0.5
            side = 1
        th = min(max(lo + (hi - lo) * s_lo / (s_lo - s_hi), lo), hi)
    return th
