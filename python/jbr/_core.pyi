"""Type stub of jbr's compiled kernel (private; use the jbr package)."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str
PARAM_NAMES: tuple[str, ...]
EFFECT_FIELDS: tuple[str, ...]
N_LANES: int
N_WIDE_LANES: int
N_SMALL_LANES: int
N_PAIR_LANES: int
N_SINGLE_LANE: int
C1: float
C2: float
OMEGA: float

def run_batch(
    params: npt.ArrayLike, dt: float, sample_every: int, n_samples: npt.ArrayLike,
    threads: int = 0, y0: npt.ArrayLike | None = None,
) -> dict[str, Any]: ...
def valve_kink_times(params: npt.ArrayLike, t_end: float) -> np.ndarray: ...
def rhs(
    params: npt.ArrayLike, y: list[float], x: float, gv_lower_delayed: float = 0.0,
    gv_upper_delayed: float = 0.0,
) -> np.ndarray: ...
def block_plan(n: int, threads: int) -> list[int]: ...
def exp_lanes(x: npt.ArrayLike, width: int) -> np.ndarray: ...
def first_order_filter(
    x: npt.ArrayLike, b0: float, b1: float, a1: float, z0: float,
) -> np.ndarray: ...
def rhs_chain_seconds(
    params: npt.ArrayLike, y0: list[float], x: float, n: int, width: int,
) -> float: ...
def rhs_lanes(
    params: npt.ArrayLike, y: npt.ArrayLike, x: npt.ArrayLike, gd: npt.ArrayLike, width: int,
) -> np.ndarray: ...
def psi_exact(r: npt.ArrayLike, flow_law: str, r_lin: float, iso_b: float) -> np.ndarray: ...
def psi_table(r: npt.ArrayLike, flow_law: str, r_lin: float, iso_b: float) -> np.ndarray: ...
def mass_flow(
    p1: npt.ArrayLike, p2: npt.ArrayLike, cf_area: float, T: float, flow_law: str,
    r_lin: float, iso_b: float,
) -> np.ndarray: ...
def segment_area(h: npt.ArrayLike, rh: float) -> np.ndarray: ...
def passages(x: float) -> tuple[int, float, int, float]: ...
def valve_areas(
    x: npt.ArrayLike, rh: float, a_tube: float, a_eq_lower: float, a_eq_upper: float,
    cf: float,
) -> np.ndarray: ...
def port_equivalent_area(a_port: float, a_tube: float, a_piston: float) -> float: ...
def spool_position(
    t: npt.ArrayLike, frequency: float, duty: float, dead_time: float, travel: float,
    spool_time: float,
) -> np.ndarray: ...
